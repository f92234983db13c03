"""Argument helpers shared by several verbs."""

from __future__ import annotations

import argparse

import numpy as np


def add_speed_grid(p: argparse.ArgumentParser) -> None:
    """``--speeds FIRST LAST STEP`` [rpm], default 150 250 1."""
    p.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                   metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")


def speed_grid(speeds: tuple[float, float, float]) -> np.ndarray:
    """FIRST, FIRST + STEP, ... up to LAST [rpm]; ValueError naming --speeds if STEP <= 0."""
    first, last, step = speeds
    if step <= 0:
        raise ValueError(f"--speeds STEP {step} must be > 0")
    return np.arange(first, last + 1e-9 * abs(step), step)


def excitation_params(crank_amplitude: float | None) -> dict[str, float]:
    """FMU parameters from ``--crank-amplitude`` (empty: the FMU's default)."""
    return {} if crank_amplitude is None else {"crank_amplitude": crank_amplitude}
