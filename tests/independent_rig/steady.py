"""Periodic steady states: Newton shooting, stability check, time-marching fallback, sweeps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .native import Native
from .params import RigParams


@dataclass(frozen=True)
class SolverSettings:
    rtol: float = 1e-6  # integrator relative tolerance
    tol: float = 1e-5  # shooting residual (relative, per state component)
    maxit: int = 8
    pre_periods: int = 6  # periods marched before each shooting attempt
    attempts: int = 4  # shooting attempts, each after marching march_chunk more periods
    march_chunk: int = 30
    measure_periods: int = 8  # periods measured when no stable period-1 orbit is found


@dataclass(frozen=True)
class SteadyState:
    speed_rpm: float
    amplitude_m: float  # main mass, half peak-to-peak
    tmd_amplitude_m: float  # relative TMD displacement y - x, half peak-to-peak (nan: no TMD)
    periodic: bool  # a stable period-1 orbit was found
    method: str  # "shooting" or "march"
    steps: int


def omega_of(speed_rpm: float) -> float:
    return speed_rpm * math.pi / 30.0


def _stable(mono: np.ndarray) -> bool:
    if not np.all(np.isfinite(mono)):
        return False
    return float(np.max(np.abs(np.linalg.eigvals(mono)))) < 1.0 + 1e-6


class Branch:
    """Steady states of one configuration, each speed started from the previous orbit."""

    def __init__(self, params: RigParams, config: str, ratio: float | None,
                 settings: SolverSettings | None = None) -> None:
        self.config = config
        self.native = Native(params.vector(config, ratio))
        self.settings = settings or SolverSettings()
        self.z = np.zeros(self.native.nz)

    def _measure(self, omega: float, z: np.ndarray) -> tuple[np.ndarray, int]:
        s = self.settings
        lo = np.array([np.inf, np.inf])
        hi = -lo
        steps = 0
        for _ in range(s.measure_periods):
            rc, ext, _, stats = self.native.march(omega, z, 1, s.rtol)
            if rc != 0:
                raise RuntimeError(f"integration failed (code {rc}) at omega={omega:.4f}")
            steps += int(stats[0])
            lo = np.minimum(lo, ext[[0, 2]])
            hi = np.maximum(hi, ext[[1, 3]])
        return np.array([lo[0], hi[0], lo[1], hi[1]]), steps

    def solve(self, speed_rpm: float) -> SteadyState:
        s = self.settings
        omega = omega_of(speed_rpm)
        z = self.z.copy()
        steps = 0
        ext = np.zeros(4)
        periodic = False
        for attempt in range(s.attempts):
            n_march = s.pre_periods if attempt == 0 else s.march_chunk
            rcm, _, _, stats = self.native.march(omega, z, n_march, s.rtol)
            steps += int(stats[0])
            if rcm != 0:
                raise RuntimeError(f"integration failed (code {rcm}) at {speed_rpm} rpm")
            zt = z.copy()
            rc, ext, mono, info = self.native.shoot(omega, zt, s.rtol, s.tol, s.maxit)
            steps += int(info[2])
            if rc == 0 and _stable(mono):
                z, periodic = zt, True
                break
        method = "shooting"
        if not periodic:
            ext, st = self._measure(omega, z)
            steps += st
            method = "march"
        self.z = z.copy()
        amp = 0.5 * (ext[1] - ext[0])
        tamp = 0.5 * (ext[3] - ext[2]) if self.config == "tmd" else float("nan")
        return SteadyState(float(speed_rpm), float(amp), float(tamp), periodic, method, steps)


def sweep(params: RigParams, config: str, ratio: float | None, speeds: list[float],
          settings: SolverSettings | None = None) -> list[SteadyState]:
    """Steady states along speeds in the given order (the sweep direction)."""
    br = Branch(params, config, ratio, settings)
    return [br.solve(sp) for sp in speeds]
