"""Closed-form harmonic steady state of the linear rig (no dry friction, no effects).

Main oscillator alone:  (7K - M w^2 + i w C) X = K A.
With the TMD, in absolute coordinates x, y and the inerter on u = y - x:
    [7K + k - (M + I) w^2 + i w (C + c)]  X + [-k + I w^2 - i w c] Y = K A
    [-k + I w^2 - i w c]                  X + [k - (m + I) w^2 + i w c] Y = 0
with I = (I1 + r^2 I2)/d_p^2 and c = c_const + c_I I (the damping split used by the emulator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import RigParams


@dataclass(frozen=True)
class LinearResponse:
    amplitude_m: float  # |X|
    tmd_amplitude_m: float  # |Y - X| (nan without TMD)


def linear_response(p: RigParams, config: str, r_set: float | None, speed_rpm: float
                    ) -> LinearResponse:
    w = speed_rpm * math.pi / 30.0
    if config == "no_tmd":
        X = p.K * p.A / (7.0 * p.K - p.M * w * w + 1j * w * p.C)
        return LinearResponse(abs(X), float("nan"))
    r = p.actual_ratio(float(r_set))
    I = p.inertance(r)
    c = p.c_const + p.c_I * I
    a = np.array([
        [7 * p.K + p.k - (p.M + I) * w * w + 1j * w * (p.C + c), -p.k + I * w * w - 1j * w * c],
        [-p.k + I * w * w - 1j * w * c, p.k - (p.m + I) * w * w + 1j * w * c],
    ])
    X, Y = np.linalg.solve(a, np.array([p.K * p.A, 0.0]))
    return LinearResponse(float(abs(X)), float(abs(Y - X)))
