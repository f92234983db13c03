"""Independent test oracle: the paper's equations written directly in Python.

Deliberately shares no code with fmu_src/ (or pyfmu_wrapper/): eqs 12-13 are integrated in
absolute coordinates (x, y) with the 2x2 mass matrix as printed, and the linear (d = 0)
steady state is the complex 2x2 solve. Only tests and benchmarks import this module.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

PAPER = dict(M=102.66, K=8181.0, C=20.0, A=0.02955, m=11.26, k=10448.0, c_m=15.2,
             c_1=0.00439, c_2=0.00375, d=11.0, sigma=1e5, d_p=0.06, I_1=0.00572,
             I_2=0.01046, c_const=16.15, c_I=0.3583)


def inertance(r: float, p: dict = PAPER) -> float:
    return (p["I_1"] + r * r * p["I_2"]) / p["d_p"] ** 2                     # eq 10


def ratio_for(I: float, p: dict = PAPER) -> float:
    return math.sqrt((I * p["d_p"] ** 2 - p["I_1"]) / p["I_2"])


def damping(r: float, p: dict = PAPER, detailed: bool = False) -> float:
    if detailed:
        return p["c_m"] + (p["c_1"] + r * r * p["c_2"]) / p["d_p"] ** 2       # eq 11 left
    return p["c_const"] + p["c_I"] * inertance(r, p)                         # eq 11 right


def omega(s_rpm: float) -> float:
    return s_rpm * math.pi / 30.0


def rig_rhs(s_rpm: float, r: float, p: dict = PAPER, d: float | None = None,
            detailed: bool = False):
    """Eqs 12-13, state z = (x, x', y, y')."""
    M, K, C, A, m, k = p["M"], p["K"], p["C"], p["A"], p["m"], p["k"]
    I, c = inertance(r, p), damping(r, p, detailed)
    d = p["d"] if d is None else d
    sigma, w = p["sigma"], omega(s_rpm)
    mass = np.array([[M + I, -I], [-I, m + I]])
    minv = np.linalg.inv(mass)

    def f(t, z):
        x, vx, y, vy = z
        coupling = k * (x - y) + c * (vx - vy) + d * (2 / math.pi) * math.atan(sigma * (vx - vy))
        rhs1 = K * A * math.cos(w * t) - 7 * K * x - C * vx - coupling
        rhs2 = coupling
        ax = minv[0, 0] * rhs1 + minv[0, 1] * rhs2
        ay = minv[1, 0] * rhs1 + minv[1, 1] * rhs2
        return [vx, ax, vy, ay]

    def jac(t, z):
        x, vx, y, vy = z
        dv = vx - vy
        cf = c + d * (2 / math.pi) * sigma / (1 + (sigma * dv) ** 2)
        # d(rhs1, rhs2)/d(x, vx, y, vy)
        d1 = np.array([-7 * K - k, -C - cf, k, cf])
        d2 = np.array([k, cf, -k, -cf])
        J = np.zeros((4, 4))
        J[0, 1] = J[2, 3] = 1.0
        J[1] = minv[0, 0] * d1 + minv[0, 1] * d2
        J[3] = minv[1, 0] * d1 + minv[1, 1] * d2
        return J

    return f, jac


def simulate_rig(s_rpm: float, r: float, t_end: float, t_eval, z0=(0, 0, 0, 0),
                 p: dict = PAPER, d: float | None = None, rtol: float = 1e-10,
                 atol: float = 1e-13, detailed: bool = False):
    f, jac = rig_rhs(s_rpm, r, p, d, detailed)
    sol = solve_ivp(f, (0.0, t_end), list(z0), method="Radau", t_eval=t_eval, rtol=rtol,
                    atol=atol, jac=jac)
    assert sol.success, sol.message
    return sol


def linear_response(s_rpm: float, r: float | None, p: dict = PAPER, detailed: bool = False):
    """Complex amplitudes (X, Y) of the d = 0 steady state, excitation K A e^{i w t}.
    r=None: no TMD (eq 14)."""
    M, K, C, A, m, k = p["M"], p["K"], p["C"], p["A"], p["m"], p["k"]
    w = omega(s_rpm)
    if r is None:
        X = K * A / (7 * K - M * w * w + 1j * C * w)
        return X, None
    I, c = inertance(r, p), damping(r, p, detailed)
    Z = np.array([
        [7 * K + k - (M + I) * w * w + 1j * (C + c) * w, -(k - I * w * w + 1j * c * w)],
        [-(k - I * w * w + 1j * c * w), k - (m + I) * w * w + 1j * c * w],
    ])
    X, Y = np.linalg.solve(Z, [K * A, 0.0])
    return X, Y
