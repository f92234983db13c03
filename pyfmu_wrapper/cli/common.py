"""Argument helpers shared by several verbs; the valid ranges are in pyfmu_wrapper.limits."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import limits


def add_speed_grid(p: argparse.ArgumentParser) -> None:
    """``--speeds FIRST LAST STEP`` [rpm], default 150 250 1."""
    p.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                   metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")


def add_overwrite(p: argparse.ArgumentParser) -> None:
    """``--overwrite``: replace the outputs of an earlier run in the output folder."""
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing outputs (default: refuse a non-empty output folder)")


def add_steady_outputs(p: argparse.ArgumentParser, default_out: str) -> None:
    """The options of the steady-state verbs after their settings: ``--crank-amplitude``,
    ``--path``, ``--out`` and ``--overwrite``."""
    p.add_argument("--crank-amplitude", type=float, default=None,
                   help="crank amplitude A [m] (default: the FMU's, 0.02955)")
    p.add_argument("--path", choices=("coupled", "cosim"), default="coupled",
                   help="CoupledRig or the co-simulated MainStructure + TMDCVT pair")
    p.add_argument("--out", type=Path, default=Path(default_out), help="output folder")
    add_overwrite(p)


def speed_grid(speeds: tuple[float, float, float]) -> np.ndarray:
    """FIRST, FIRST + STEP, ... up to LAST [rpm]; ValueError naming --speeds if a value lies
    outside limits.SPEED_RPM, STEP <= 0 or the grid exceeds limits.MAX_GRID_POINTS."""
    return limits.speed_grid(*speeds)


def excitation_params(crank_amplitude: float | None) -> dict[str, float]:
    """FMU parameters from ``--crank-amplitude`` (empty: the FMU's default); ValueError
    outside limits.AMPLITUDE_M."""
    if crank_amplitude is None:
        return {}
    return {"crank_amplitude": limits.check("--crank-amplitude", crank_amplitude,
                                            limits.AMPLITUDE_M)}
