"""Measurement designs: which (config, ratio, speed, direction) points a dataset contains."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ratio_for_inertance

PAPER_INERTANCES = (2.4, 4.2, 5.2, 7.2, 9.3, 12.0)
# no-TMD speeds of a paper-like run: 150-250 rpm without 221-230 rpm, denser near resonance
_PAPER_NO_TMD = (150, 160, 170, 180, 188, 195, 200, 204, 207, 210, 212, 214, 216, 217, 218, 219,
                 220, 231, 232, 233, 235, 237, 240, 243, 246, 250)


@dataclass(frozen=True)
class Sweep:
    config: str  # "no_tmd" or "tmd"
    ratio: float | None  # set CVT ratio
    speeds: tuple[float, ...]  # in measuring order
    direction: str  # "up" or "down"


@dataclass(frozen=True)
class Design:
    kind: str  # "paper" or "dense"
    sweeps: tuple[Sweep, ...]
    with_tmd_amplitude: bool

    @property
    def n_points(self) -> int:
        return sum(len(s.speeds) for s in self.sweeps)


def _no_tmd_ok(s: float) -> bool:
    return s <= 220 or s >= 231


def paper_design(rng: np.random.Generator, n_settings: int | None = None) -> Design:
    """26 no-TMD speeds and 3-4 of the paper's six inertance settings with 12-20 speeds each."""
    no_tmd: list[int] = []
    for s in _PAPER_NO_TMD:  # +-1 rpm jitter where it keeps the speeds distinct and allowed
        j = int(s + rng.integers(-1, 2))
        no_tmd.append(j if 150 <= j <= 250 and _no_tmd_ok(j) and j not in no_tmd
                      and j not in _PAPER_NO_TMD else s)
    no_tmd = sorted(no_tmd)
    sweeps = [Sweep("no_tmd", None, tuple(float(s) for s in no_tmd), "up")]
    k = int(n_settings if n_settings is not None else rng.integers(3, 5))
    chosen = sorted(rng.choice(len(PAPER_INERTANCES), size=k, replace=False))
    for i in chosen:
        n = int(rng.integers(12, 21))
        speeds = np.sort(rng.choice(np.arange(150, 251), size=n, replace=False))
        sweeps.append(Sweep("tmd", ratio_for_inertance(PAPER_INERTANCES[i]),
                            tuple(float(s) for s in speeds), "up"))
    return Design("paper", tuple(sweeps), with_tmd_amplitude=False)


def dense_design(rng: np.random.Generator) -> Design:
    """Denser: 30 no-TMD speeds, 3 settings with 24-28 speeds, one setting swept up and down."""
    grid = [s for s in range(150, 251, 3) if _no_tmd_ok(s)]
    sweeps = [Sweep("no_tmd", None, tuple(float(s) for s in grid[:30]), "up")]
    chosen = sorted(rng.choice(len(PAPER_INERTANCES), size=3, replace=False))
    for n_i, i in enumerate(chosen):
        n = int(rng.integers(24, 29))
        speeds = tuple(float(s) for s in np.round(np.linspace(150, 250, n)))
        r = ratio_for_inertance(PAPER_INERTANCES[i])
        sweeps.append(Sweep("tmd", r, speeds, "up"))
        if n_i == 0:
            sweeps.append(Sweep("tmd", r, speeds[::-1], "down"))
    return Design("dense", tuple(sweeps), with_tmd_amplitude=True)


def mini_design(rng: np.random.Generator) -> Design:
    """A few points only (tests, smoke runs): 4 no-TMD speeds and one setting at 5 speeds."""
    shift = float(rng.integers(0, 3))
    no_tmd = tuple(s + shift for s in (196.0, 212.0, 236.0, 244.0))
    tmd = tuple(s + shift for s in (178.0, 198.0, 214.0, 228.0, 244.0))
    return Design("mini", (Sweep("no_tmd", None, no_tmd, "up"),
                           Sweep("tmd", ratio_for_inertance(7.2), tmd, "up")),
                  with_tmd_amplitude=True)
