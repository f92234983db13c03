"""Periodic steady states: Newton shooting, stability check, time-marching fallback, sweeps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .native import Native
from .params import RigParams


@dataclass(frozen=True)
class SolverSettings:
    rtol: float = 3e-6  # integrator relative tolerance
    tol: float = 5e-5  # shooting residual (relative, per state component)
    maxit: int = 12
    pre_periods: int = 2  # periods marched before each shooting attempt
    attempts: int = 3  # shooting attempts, each after marching march_chunk more periods
    march_chunk: int = 25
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
        self.z: np.ndarray | None = None  # last orbit's state at t=0
        self.z_lin_prev = np.zeros(self.native.nz)

    def _measure(self, omega: float, z: np.ndarray, rtol: float) -> tuple[np.ndarray, int]:
        s = self.settings
        lo = np.array([np.inf, np.inf])
        hi = -lo
        steps = 0
        for _ in range(s.measure_periods):
            rc, ext, _, stats = self.native.march(omega, z, 1, rtol)
            if rc != 0:
                raise RuntimeError(f"integration failed (code {rc}) at omega={omega:.4f}")
            steps += int(stats[0])
            lo = np.minimum(lo, ext[[0, 2]])
            hi = np.maximum(hi, ext[[1, 3]])
        return np.array([lo[0], hi[0], lo[1], hi[1]]), steps

    def solve(self, speed_rpm: float) -> SteadyState:
        """Steady state at one speed; an integration failure retries from the linear guess with
        a tighter tolerance, and a second failure gives amplitude nan (method "failed")."""
        omega = omega_of(speed_rpm)
        # predictor: linear-surrogate harmonic state plus the previous orbit's nonlinear part
        z_lin = self.native.linear_state(omega)
        z = z_lin.copy() if self.z is None else z_lin + (self.z - self.z_lin_prev)
        for rtol_factor, z0 in ((1.0, z), (0.1, z_lin)):
            try:
                res, z_end = self._solve(speed_rpm, omega, z0.copy(), rtol_factor)
            except RuntimeError:
                continue
            self.z, self.z_lin_prev = z_end, z_lin
            return res
        self.z = None
        return SteadyState(float(speed_rpm), float("nan"), float("nan"), False, "failed", 0)

    def _solve(self, speed_rpm: float, omega: float, z: np.ndarray, rtol_factor: float
               ) -> tuple[SteadyState, np.ndarray]:
        s = self.settings
        rtol = s.rtol * rtol_factor
        steps = 0
        ext = np.zeros(4)
        periodic = False
        for attempt in range(s.attempts):
            n_march = s.pre_periods if attempt == 0 else s.march_chunk
            rcm, _, _, stats = self.native.march(omega, z, n_march, rtol)
            steps += int(stats[0])
            if rcm != 0 or not np.all(np.isfinite(z)):
                raise RuntimeError(f"integration failed (code {rcm}) at {speed_rpm} rpm")
            zt = z.copy()
            rc, ext, mono, info = self.native.shoot(omega, zt, rtol, s.tol, s.maxit)
            steps += int(info[2])
            if rc == 0 and _stable(mono):
                z, periodic = zt, True
                break
        method = "shooting"
        if not periodic:
            ext, st = self._measure(omega, z, rtol)
            steps += st
            method = "march"
        amp = 0.5 * (ext[1] - ext[0])
        tamp = 0.5 * (ext[3] - ext[2]) if self.config == "tmd" else float("nan")
        if not math.isfinite(amp) or amp <= 0.0:
            raise RuntimeError(f"no finite amplitude at {speed_rpm} rpm")
        return SteadyState(float(speed_rpm), float(amp), float(tamp), periodic, method,
                           steps), z.copy()


def sweep(params: RigParams, config: str, ratio: float | None, speeds: list[float],
          settings: SolverSettings | None = None) -> list[SteadyState]:
    """Steady states along speeds in the given order (the sweep direction)."""
    br = Branch(params, config, ratio, settings)
    return [br.solve(sp) for sp in speeds]
