"""Steady-state (periodic) response of the rig: shooting on the period map of an FMU.

The forcing K A cos(s pi t / 30) has period T = 60 / s seconds and its phase is fixed by the
absolute time, so a steady state is a fixed point z* = P(z*) of the *period map* P: the state
vector at t = 0 -> the state at t = T. P is evaluated with the FMU itself (Co-Simulation:
fmi2Reset, initial states as start values, init, doStep over one period; a few microseconds
of overhead), so any FMU with the CoupledRig interface works, whatever extra states it has —
the states are read from the model description's derivatives.

Method ``"newton"`` (default): start from the linear (d = 0) steady state (the analytic
complex 2x2 solve, :func:`linear_steady_state`), then quasi-Newton iterations on
F(z) = P(z) - z: the Jacobian dP/dz from forward differences (one extra period per state) at
the start, improved by Broyden rank-1 updates after each iteration (free), and recomputed
when an iteration fails to halve the residual. (Where dry friction makes the linear start
poor, e.g. sticking phases at 150 rpm, the start Jacobian alone converges only linearly.)

Method ``"time-stepping"``: integrate period after period (the fallback when Newton fails).

Convergence criterion (documented here and tested in tests/test_steady_state.py). All state
components are scaled by their linear steady-state amplitudes (x by |X|, v by w|X|, ...) and
``rtol`` bounds the scaled infinity norm of the *estimated distance to the periodic orbit*:

- Newton: the estimate is the next Newton step, ||(I - P')^{-1} F(z)||. It includes the
  amplification 1 / (1 - mu) of a slowly decaying mode (Floquet multiplier mu ~ 0.94 near
  some settings, i.e. a factor ~17), so a small residual alone never stops the iteration.
- Time-stepping: with delta_n = ||z_{n+1} - z_n||, the contraction per period is estimated
  from the maxima of delta over two consecutive windows of ``window`` periods,
  rho = (D_now / D_prev)^(1 / window); the remaining distance is bounded by the geometric tail
  D_now rho / (1 - rho). Windows (not single periods) keep the beating of complex multiplier
  pairs from faking a fast decay; rho >= 1 never stops.

The amplitude is half the peak-to-peak x over one period of the converged orbit, sampled at
``samples_per_period`` communication points with the extrema refined by the cubic Hermite
interpolant of (x, v) (error ~ (2 pi / n)^4 / 384, 1e-6 relative at n = 48). Dry friction
is odd and the forcing is harmonic, so the orbit is half-wave symmetric and this equals
max |x| (both are returned). Newton iterates are integrated with one doStep per period; only
the iterate predicted to be the last (reached by a step < LAZY_SAMPLING * rtol) is sampled,
and the returned orbit is sampled in any case.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from .. import fmus
from ..relations import forcing_frequency, forcing_period, linear_steady_state

CORE_STATES = ("x", "v", "relative_displacement", "relative_velocity")
DEFAULT_RTOL = 1e-6
# sample the orbit (for the amplitude) only at iterates predicted to be the last: those
# reached by a step below LAZY_SAMPLING * rtol (superlinear convergence)
LAZY_SAMPLING = 1e3
COSIM_RTOL = 1e-4
STRUCTURE_STATES = ("x", "v")


class SteadyStateError(RuntimeError):
    """The periodic orbit could not be computed (the message says why)."""


@dataclass
class SteadyState:
    """Periodic response at one speed and CVT setting.

    amplitude_m: main-mass amplitude, half peak-to-peak x over one period [m].
    tmd_relative_amplitude_m: half peak-to-peak of u = y - x [m] (nan without TMD).
    periods: forcing periods integrated in total (Newton: including the Jacobian; the
        co-simulated path: including the CoupledRig warm start) [-].
    converged: the convergence criterion (module docstring) was met.
    method: "newton", "time-stepping" or "newton->time-stepping" (fallback).
    residual: scaled infinity norm of P(z) - z at the returned orbit [-].
    floquet_max: largest |eigenvalue| of the forward-difference period-map Jacobian [-].
    monodromy: the final period-map Jacobian estimate dP/dz (Newton only).
    """

    amplitude_m: float
    tmd_relative_amplitude_m: float
    periods: float
    converged: bool
    method: str
    residual: float
    error_estimate: float = math.nan
    max_abs_m: float = math.nan
    floquet_max: float = math.nan
    monodromy: np.ndarray | None = field(default=None, repr=False)
    speed_rpm: float = math.nan
    cvt_ratio: float | None = None
    initial_state: dict[str, float] = field(default_factory=dict)


# -- parameters and the linear guess -----------------------------------------------------

def _defaults(identifier: str) -> dict[str, float]:
    return dict(fmus.info(identifier).parameters())


def validate_point(speed_rpm: float, cvt_ratio: float | None,
                   params: Mapping[str, float]) -> None:
    """Raise ValueError naming the bad field: speed_rpm must be finite and > 0, cvt_ratio
    within [cvt_ratio_min, cvt_ratio_max]."""
    if not (isinstance(speed_rpm, int | float | np.floating | np.integer)
            and math.isfinite(speed_rpm) and speed_rpm > 0):
        raise ValueError(f"speed_rpm = {speed_rpm!r} must be a finite number > 0 [rpm]")
    if cvt_ratio is not None:
        lo, hi = params["cvt_ratio_min"], params["cvt_ratio_max"]
        if not (math.isfinite(cvt_ratio) and lo - 1e-12 <= cvt_ratio <= hi + 1e-12):
            raise ValueError(f"cvt_ratio = {cvt_ratio!r} is outside [cvt_ratio_min, "
                             f"cvt_ratio_max] = [{lo}, {hi}]")


# -- period maps -----------------------------------------------------------------------

class FmuPeriodMap:
    """Period map of one Co-Simulation FMU instance with a periodic forcing.

    ``fixed`` holds parameters and (constant) inputs applied at every restart; ``states``
    are the FMU's continuous states, set as start values before initialization."""

    def __init__(self, instance: fmus.Instance, speed_rpm: float,
                 fixed: Mapping[str, float], states: Sequence[str]) -> None:
        self.instance = instance
        self.T = forcing_period(speed_rpm)
        self.states = list(states)
        variables = instance.info.variables
        groups: dict[str, tuple[list[int], list]] = {"Real": ([], []), "Integer": ([], []),
                                                     "Boolean": ([], [])}
        for name, value in {**fixed, "speed_rpm": speed_rpm}.items():
            var = variables.get(name)
            if var is None:
                raise KeyError(f"{instance.info.md.modelName} has no variable {name!r}")
            vrs, vals = groups[var.type]
            vrs.append(var.valueReference)
            vals.append(float(value) if var.type == "Real" else
                        (bool(value) if var.type == "Boolean" else int(value)))
        self._groups = groups
        self._state_vrs = [instance.vr(n) for n in self.states]
        self.evaluations = 0

    def _restart(self, z: np.ndarray) -> None:
        fmu = self.instance.fmu
        fmu.reset()
        fmu.setupExperiment(startTime=0.0)
        real, integer, boolean = (self._groups[k] for k in ("Real", "Integer", "Boolean"))
        if real[0]:
            fmu.setReal(real[0], real[1])
        if integer[0]:
            fmu.setInteger(integer[0], integer[1])
        if boolean[0]:
            fmu.setBoolean(boolean[0], boolean[1])
        fmu.setReal(self._state_vrs, [float(v) for v in z])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        self.evaluations += 1

    def __call__(self, z: np.ndarray) -> np.ndarray:
        self._restart(z)
        self.instance.fmu.doStep(0.0, self.T)
        return np.array(self.instance.fmu.getReal(self._state_vrs))

    def sample(self, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Times (n + 1,) [s] and states (n + 1, n_states) over one period from z."""
        self._restart(z)
        fmu = self.instance.fmu
        t = self.T * np.arange(n + 1) / n          # communication points t0 + i h
        out = np.empty((n + 1, len(self.states)))
        out[0] = z
        for i in range(n):
            fmu.doStep(t[i], t[i + 1] - t[i])
            out[i + 1] = fmu.getReal(self._state_vrs)
        return t, out


class CosimPeriodMap:
    """Period map of the co-simulated pair (pyfmu_wrapper.master.CoSimPair)."""

    def __init__(self, speed_rpm: float, cvt_ratio: float, params: Mapping[str, float],
                 h: float, scheme: str | None) -> None:
        from .. import master

        self.T = forcing_period(speed_rpm)
        self.steps = max(1, round(self.T / h))      # whole number of macro steps per period
        self.h = self.T / self.steps
        structure = set(fmus.info("MainStructure").parameters())
        tmd = set(fmus.info("TMDCVT").parameters())
        sp = {k: v for k, v in params.items() if k in structure}
        tp = {k: v for k, v in params.items() if k in tmd}
        unknown = set(params) - structure - tmd
        if unknown:
            raise KeyError(f"co-simulation: unknown parameter(s) {sorted(unknown)}")
        self.pair = master.CoSimPair(master.scheme_options(scheme, h=self.h),
                                     structure_params=sp, tmd_params=tp)
        self.speed_rpm, self.cvt_ratio = speed_rpm, cvt_ratio
        self.states = list(CORE_STATES)
        self.evaluations = 0

    def _run(self, z: np.ndarray, record_every: int) -> dict:
        self.pair.reset(self.speed_rpm, self.cvt_ratio,
                        initial_state=dict(zip(self.states, map(float, z), strict=True)))
        self.evaluations += 1
        return self.pair.run(self.T, record_every=record_every)

    def __call__(self, z: np.ndarray) -> np.ndarray:
        rec = self._run(z, self.steps)
        return np.array([rec[n][-1] for n in self.states])

    def sample(self, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        every = max(1, self.steps // max(n, 1))
        while self.steps % every:
            every -= 1
        rec = self._run(z, every)
        return np.asarray(rec["time"]), np.column_stack([rec[s] for s in self.states])

    def free(self) -> None:
        self.pair.free()


# -- amplitude from samples --------------------------------------------------------------

def hermite_extrema(t: np.ndarray, x: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """(min, max) of the piecewise cubic Hermite interpolant of samples x(t) with slopes v."""
    h = np.diff(t)
    x0, x1, v0, v1 = x[:-1], x[1:], v[:-1] * h, v[1:] * h
    # p(s) = h00 x0 + h10 v0 + h01 x1 + h11 v1 on s in [0, 1]; p'(s) = a s^2 + b s + c
    a = 6 * x0 + 3 * v0 - 6 * x1 + 3 * v1
    b = -6 * x0 - 4 * v0 + 6 * x1 - 2 * v1
    c = v0
    lo, hi = float(np.min(x)), float(np.max(x))
    disc = b * b - 4 * a * c
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = [np.where(np.abs(a) > 1e-300, (-b + sg * sq) / (2 * a),
                          np.where(np.abs(b) > 1e-300, -c / b, -1.0)) for sg in (1.0, -1.0)]
    for s in roots:
        sel = ok & (s > 0) & (s < 1)
        if np.any(sel):
            ss, a0, a1, b0, b1 = s[sel], x0[sel], x1[sel], v0[sel], v1[sel]
            p = ((2 * ss ** 3 - 3 * ss ** 2 + 1) * a0 + (ss ** 3 - 2 * ss ** 2 + ss) * b0
                 + (-2 * ss ** 3 + 3 * ss ** 2) * a1 + (ss ** 3 - ss ** 2) * b1)
            lo, hi = min(lo, float(p.min())), max(hi, float(p.max()))
    return lo, hi


def _half_p2p(t: np.ndarray, x: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    lo, hi = hermite_extrema(t, x, v)
    return 0.5 * (hi - lo), max(abs(lo), abs(hi))


# -- solvers ---------------------------------------------------------------------------

def _newton(pmap: Callable[[np.ndarray], np.ndarray], sample: Callable, z: np.ndarray,
            scale: np.ndarray, rtol: float, max_iter: int, n_samples: int, fd_step: float,
            J0: np.ndarray | None = None, inactive: np.ndarray | None = None
            ) -> tuple[np.ndarray, tuple, bool, float, float, float, np.ndarray]:
    """Quasi-Newton on P(z) - z (module docstring); J0: a Jacobian estimate to start with
    instead of forward differences; inactive: boolean mask of states whose Jacobian column
    is known to vanish (not perturbed). Returns (z, samples at z, converged, residual, error
    estimate, max |Floquet multiplier|, final Jacobian estimate)."""
    n = len(z)
    eye = np.eye(n)
    skip = np.zeros(n, bool) if inactive is None else inactive

    def jacobian(z0: np.ndarray, p0: np.ndarray) -> np.ndarray:
        J = np.zeros((n, n))
        for j in range(n):
            if skip[j]:
                continue
            dz = np.zeros(n)
            dz[j] = fd_step * scale[j]
            J[:, j] = (pmap(z0 + dz) - p0) / dz[j]
        return J

    def evaluate(z0: np.ndarray, with_samples: bool) -> tuple[np.ndarray | None, np.ndarray]:
        # sampling costs ~1 doStep per sample; only the returned iterate needs it
        if with_samples:
            return sample(z0, n_samples)
        return None, np.vstack([z0, pmap(z0)])

    t, Z = evaluate(z, False)
    F = Z[-1] - z
    J = jacobian(z, Z[-1]) if J0 is None else np.array(J0, dtype=float)
    A = J - eye
    floquet = float(np.max(np.abs(np.linalg.eigvals(J))))
    res = float(np.max(np.abs(F / scale)))
    for _ in range(max_iter):
        try:
            step = -np.linalg.solve(A, F)
        except np.linalg.LinAlgError:
            break
        est = float(np.max(np.abs(step / scale)))
        if est < rtol:
            if t is None:
                t, Z = sample(z, n_samples)
            return z, (t, Z), True, res, est, floquet, A + eye
        z_new = z + step
        t_new, Z_new = evaluate(z_new, est < LAZY_SAMPLING * rtol)
        F_new = Z_new[-1] - z_new
        res_new = float(np.max(np.abs(F_new / scale)))
        if not np.all(np.isfinite(F_new)):
            break
        if res_new > 0.5 * res:                       # slow: refresh the Jacobian
            J = jacobian(z_new, Z_new[-1])
            A = J - eye
            floquet = float(np.max(np.abs(np.linalg.eigvals(J))))
        else:                                         # Broyden rank-1 update, no cost
            dF = F_new - F
            A = A + np.outer(dF - A @ step, step) / float(step @ step)
        z, t, Z, F, res = z_new, t_new, Z_new, F_new, res_new
    try:
        est = float(np.max(np.abs(np.linalg.solve(A, F) / scale)))
    except np.linalg.LinAlgError:
        est = math.inf
    if t is None:
        t, Z = sample(z, n_samples)
    return z, (t, Z), est < rtol, res, est, floquet, A + eye


def _time_stepping(pmap: Callable[[np.ndarray], np.ndarray], sample: Callable,
                   z: np.ndarray, scale: np.ndarray, rtol: float, max_periods: int,
                   n_samples: int, window: int) -> tuple[np.ndarray, tuple, bool, float,
                                                         float, int]:
    """Period after period until the windowed contraction estimate (module docstring)
    bounds the distance to the orbit by rtol. Returns (z, samples, converged, residual,
    error estimate, periods)."""
    deltas: list[float] = []
    est = math.inf
    converged = False
    for _ in range(max_periods):
        z_new = pmap(z)
        deltas.append(float(np.max(np.abs((z_new - z) / scale))))
        z = z_new
        if len(deltas) >= 2 * window:
            d_now = max(deltas[-window:])
            d_prev = max(deltas[-2 * window:-window])
            rho = (d_now / d_prev) ** (1.0 / window) if d_prev > 0 else 0.0
            est = d_now * rho / (1.0 - rho) if rho < 1.0 else math.inf
            if est < rtol:
                converged = True
                break
    t, Z = sample(z, n_samples)
    res = float(np.max(np.abs((Z[-1] - z) / scale)))
    return z, (t, Z), converged, res, est, len(deltas) + 1


# -- public API ------------------------------------------------------------------------

def state_names(identifier: str) -> list[str]:
    """Continuous states of an FMU, from its model description's derivatives."""
    md = fmus.info(identifier).md
    return [d.variable.derivative.name for d in md.derivatives]


def steady_state(speed_rpm: float, cvt_ratio: float | None,
                 params: Mapping[str, float] | None = None, *,
                 identifier: str = "CoupledRig",
                 path: Literal["coupled", "cosim"] = "coupled",
                 rtol: float | None = None, instance: fmus.Instance | None = None,
                 method: Literal["newton", "time-stepping"] = "newton",
                 initial_state: Mapping[str, float] | None = None,
                 samples_per_period: int = 48, max_newton: int = 12,
                 max_periods: int = 3000, window: int = 10, fd_step: float = 1e-5,
                 cosim_h: float = 1e-3, cosim_scheme: str | None = "gauss_seidel",
                 describing_function: bool = True,
                 cosim_warm_start: bool = True,
                 start_jacobian: np.ndarray | None = None,
                 inactive_states: Sequence[str] = ()) -> SteadyState:
    """Periodic steady state of the main mass at servo speed ``speed_rpm`` [rpm] and CVT
    ratio ``cvt_ratio`` [-] (None: no TMD — MainStructure with tmd_force = 0, eq 14).

    params: FMU parameter values [SI] overriding the defaults (e.g. crank_amplitude [m],
    friction_force [N]). path "coupled" integrates ``identifier`` (CoupledRig or an FMU with
    its interface); "cosim" the co-simulated MainStructure + TMDCVT pair (pyfmu_wrapper.
    master, macro step ``cosim_h`` [s], adjusted to a whole number of steps per period;
    scheme ``cosim_scheme``, None = the master's default. Default Gauss-Seidel at 1e-3 s:
    measured within 1e-4 of CoupledRig at 150-250 rpm, I = 2.4-12 kg, ~4 ms per period).
    rtol: bound on the scaled distance to the periodic orbit (module docstring); default
    DEFAULT_RTOL = 1e-6 for an FMU, COSIM_RTOL = 1e-4 for the co-simulated pair, whose
    period map is only piecewise smooth (friction reversals fall between macro steps) and
    has a noise floor of ~1e-5..1e-4 near some settings (e.g. 175 rpm, I = 7.2 kg).
    describing_function: start from the linear steady state with the dry friction replaced
    by its describing-function damping (default) instead of friction 0.
    cosim_warm_start: on the co-simulated path, start Newton from the CoupledRig orbit with
    its period-map Jacobian (the co-simulation's own map then only corrects the coupling
    error: 2-3 co-simulated periods instead of ~8); the criterion is checked on the
    co-simulated map itself.
    start_jacobian: a period-map Jacobian estimate (e.g. ``monodromy`` of a neighbouring
    speed) used instead of the forward differences at the start (saves one period per
    state; recomputed anyway if the iteration stalls).
    inactive_states: states known not to act on the period map (a switched-off degree of
    freedom that relaxes to zero within a period, e.g. RigEffects' inerter_* / flywheel_*
    when their effect is off): their Jacobian columns are zero and not perturbed (one
    period saved per state). A name that is not a state raises KeyError.
    instance: a CS instance of the FMU to reuse (it is reset; not freed)."""
    if path not in ("coupled", "cosim"):
        raise ValueError(f"path = {path!r} must be 'coupled' or 'cosim'")
    if method not in ("newton", "time-stepping"):
        raise ValueError(f"method = {method!r} must be 'newton' or 'time-stepping'")
    if rtol is None:
        rtol = COSIM_RTOL if path == "cosim" and cvt_ratio is not None else DEFAULT_RTOL
    if not (rtol > 0):
        raise ValueError(f"rtol = {rtol!r} must be > 0")
    if cvt_ratio is None:
        identifier = "MainStructure"
    ident = identifier
    p = _defaults(ident)
    if cvt_ratio is None:
        pool = {k: v for k, v in (params or {}).items() if k in p}   # TMD keys do not apply
    else:
        pool = dict(params or {})
    unknown = set(pool) - set(p)
    if unknown:
        raise KeyError(f"{ident} has no parameter(s) {sorted(unknown)}")
    p.update(pool)
    validate_point(speed_rpm, cvt_ratio, p)
    speed_rpm = float(speed_rpm)

    lin = linear_steady_state(speed_rpm, cvt_ratio, p)
    w = forcing_frequency(speed_rpm)
    X, U = abs(lin["X"]), abs(lin["U"])            # the scales stay the linear ones
    if describing_function and cvt_ratio is not None:
        lin = linear_steady_state(speed_rpm, cvt_ratio, p, describing_function=True)

    own = None
    J0 = start_jacobian
    jac = None
    warm_periods = 0.0
    if cvt_ratio is not None and path == "cosim":
        if cosim_warm_start and initial_state is None and method == "newton":
            # the monolithic CoupledRig (same physics, no coupling error) gives the start
            # orbit and the start Jacobian; the fixed point solved is the co-simulation's
            warm = steady_state(speed_rpm, cvt_ratio, pool, fd_step=fd_step,
                                samples_per_period=samples_per_period,
                                describing_function=describing_function)
            initial_state = {k: warm.initial_state[k] for k in CORE_STATES}
            J0 = warm.monodromy
            warm_periods = warm.periods
        pm = CosimPeriodMap(speed_rpm, float(cvt_ratio), pool, cosim_h, cosim_scheme)
        states = pm.states
    else:
        states = state_names(ident)
        if instance is None:
            instance = own = fmus.Instance(ident)
        elif instance.info.md.modelName != fmus.info(ident).md.modelName:
            raise ValueError(f"instance is a {instance.info.md.modelName}, not {ident}")
        fixed = dict(pool)
        if cvt_ratio is None:
            fixed["tmd_force"] = 0.0
        else:
            fixed["cvt_ratio"] = float(cvt_ratio)
        pm = FmuPeriodMap(instance, speed_rpm, fixed, states)
    try:
        start_values = fmus.info(ident).variables if path == "coupled" or cvt_ratio is None \
            else {}
        z0 = np.empty(len(states))
        scale = np.empty(len(states))
        nominal = {"x": X, "v": w * X, "relative_displacement": U,
                   "relative_velocity": w * U}
        for i, name in enumerate(states):
            if initial_state is not None and name in initial_state:
                z0[i] = float(initial_state[name])
            elif name in lin:
                z0[i] = lin[name]
            else:
                var = start_values.get(name)
                z0[i] = float(var.start) if var is not None and var.start is not None else 0.0
            scale[i] = nominal.get(name, 0.0)
        if np.any(scale <= 0):                        # extra states: scale from one period
            z1 = pm(z0)
            floor = 1e-6 * max(X, 1e-12)
            scale = np.where(scale > 0, scale, np.maximum(np.maximum(np.abs(z1), np.abs(z0)),
                                                          floor))
        floquet = math.nan
        bad = set(inactive_states) - set(states)
        if bad:
            raise KeyError(f"inactive_states: {sorted(bad)} are not states of {ident}")
        inactive = np.array([name in inactive_states for name in states])
        if method == "newton":
            z, (t, Z), ok, res, est, floquet, jac = _newton(
                pm, pm.sample, z0, scale, rtol, max_newton, samples_per_period, fd_step, J0,
                inactive)
            used = "newton"
            if not ok:
                z, (t, Z), ok, res, est, _ = _time_stepping(
                    pm, pm.sample, z, scale, rtol, max_periods, samples_per_period, window)
                used = "newton->time-stepping"
        else:
            z, (t, Z), ok, res, est, _ = _time_stepping(pm, pm.sample, z0, scale, rtol,
                                                        max_periods, samples_per_period,
                                                        window)
            used = "time-stepping"
        periods = float(pm.evaluations) + warm_periods
    finally:
        if own is not None:
            own.free()
        if isinstance(pm, CosimPeriodMap):
            pm.free()
    ix, iv = states.index("x"), states.index("v")
    amp, max_abs = _half_p2p(t, Z[:, ix], Z[:, iv])
    if cvt_ratio is not None:
        iu, iw = states.index("relative_displacement"), states.index("relative_velocity")
        tmd_amp, _ = _half_p2p(t, Z[:, iu], Z[:, iw])
    else:
        tmd_amp = math.nan
    return SteadyState(amplitude_m=amp, tmd_relative_amplitude_m=tmd_amp, periods=periods,
                       converged=bool(ok), method=used, residual=res, error_estimate=est,
                       max_abs_m=max_abs, floquet_max=floquet, monodromy=jac,
                       speed_rpm=speed_rpm,
                       cvt_ratio=None if cvt_ratio is None else float(cvt_ratio),
                       initial_state=dict(zip(states, map(float, z), strict=True)))
