"""Steady-state (periodic) response of the rig: shooting on the period map of an FMU.

A steady state is a fixed point z* = P(z*) of the period map P (pyfmu_wrapper.analysis.
period_map: the state at t = 0 -> the state at t = T = 60 / s, evaluated with the FMU
itself, so any FMU with the CoupledRig interface works, whatever extra states it has — the
states are read from the model description's derivatives). One entry point,
:func:`steady_state`, picks the model, builds the period map, the start and the scales and
calls a solver from :data:`METHODS`; :class:`SteadyStateOptions` and :class:`CosimOptions`
hold the tolerances and the co-simulation settings.

Method ``"newton"`` (default): start from the linear (d = 0) steady state (the analytic
complex 2x2 solve, :func:`linear_steady_state`; with the dry friction replaced by its
describing-function damping by default), then quasi-Newton iterations on F(z) = P(z) - z:
the Jacobian dP/dz at the start, improved by Broyden rank-1 updates after each iteration
(free), and recomputed when an iteration fails to halve the residual. The Jacobian is the
monodromy of the FMU's variational equations where the period map has them and no state is
inactive or more than VARIATIONAL_BREAK_EVEN are active (one period, about three plain
periods of cost), else forward differences (one extra period per active state). (Where
dry friction makes the linear start poor, e.g. sticking phases at 150 rpm, the start
Jacobian alone converges only linearly.) When Newton
does not converge, time-stepping continues from its last iterate ("newton->time-stepping").

Method ``"time-stepping"``: integrate period after period.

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

The amplitude is half the peak-to-peak x over one period of the converged orbit. FMUs with
state_max / state_min outputs track the extrema of every state in their solver
(solver_extrema: the cubic Hermite interpolant of (x, x') over each solver step, a few
hundred per period, error ~ (h w)^4 / 384 < 1e-9 relative), so one doStep per period gives
them; other maps (the co-simulated pair) are sampled at ``samples_per_period``
communication points with the extrema refined by the cubic Hermite interpolant of (x, v)
(error ~ (2 pi / n)^4 / 384, 1e-6 relative at n = 48). Dry friction
is odd and the forcing is harmonic, so the orbit is half-wave symmetric and this equals
max |x| (both are returned). Newton iterates are integrated with one doStep per period;
only the iterate predicted to be the last (reached by a step < LAZY_SAMPLING * rtol) is
sampled (or has its extrema read), and the returned orbit is in any case. The inertance
and damping of the setting are the FMU's own outputs (``inertance``, ``damping``; TMDCVT's
on the co-simulated path).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from .. import fmus, limits
from ..relations import forcing_frequency, linear_steady_state
from .period_map import (
    CORE_STATES,
    CosimPeriodMap,
    Extrema,
    FmuPeriodMap,
    OrbitRecord,
    PeriodMap,
    setting_inputs,
    state_names,
)

DEFAULT_RTOL = 1e-6
# sample the orbit (for the amplitude) only at iterates predicted to be the last: those
# reached by a step below LAZY_SAMPLING * rtol (superlinear convergence)
LAZY_SAMPLING = 1e3
COSIM_RTOL = 1e-4
PathName = Literal["coupled", "cosim"]
MethodName = Literal["newton", "time-stepping"]
PATHS = ("coupled", "cosim")


@dataclass(frozen=True)
class SteadyStateOptions:
    """Tolerance and effort of the shooting solvers (module docstring).

    rtol: bound on the scaled distance to the periodic orbit; None = DEFAULT_RTOL (1e-6)
        for an FMU, COSIM_RTOL (1e-4) for the co-simulated pair, whose period map is only
        piecewise smooth (friction reversals fall between macro steps) and has a noise floor
        of ~1e-5..1e-4 near some settings (e.g. 175 rpm, I = 7.2 kg).
    samples_per_period: communication points of the sampled orbit (amplitude) [-].
    max_newton: Newton iterations before the time-stepping fallback [-].
    max_periods: periods of time-stepping (method or fallback; 0: none) [-].
    window: periods per window of the time-stepping contraction estimate [-].
    fd_step: forward-difference step of the Jacobian, relative to each state's scale [-].
    describing_function: start Newton from the linear steady state with the dry friction
        replaced by its describing-function damping instead of friction 0.
    variational: Newton's Jacobian from the FMU's variational equations where the period
        map has them and no state is inactive or more than VARIATIONAL_BREAK_EVEN are
        (else forward differences).
    max_state: Newton stops, not converged, before it evaluates an iterate farther than
        this from zero in the scaled norm (states over their linear amplitudes) [-]. A
        Newton step near a fold can throw the iterate to states no orbit has (a hardening
        spring at a thousand times its amplitude), where one period costs 100-700 ms
        instead of 0.5 ms; inf: no limit.
    """

    rtol: float | None = None
    samples_per_period: int = 48
    max_newton: int = 12
    max_periods: int = 3000
    window: int = 10
    fd_step: float = 1e-5
    describing_function: bool = True
    variational: bool = True
    max_state: float = math.inf

    def __post_init__(self) -> None:
        if self.rtol is not None and not self.rtol > 0:
            raise ValueError(f"rtol = {self.rtol!r} must be > 0")
        for name, low in (("samples_per_period", 1), ("max_newton", 0), ("max_periods", 0),
                          ("window", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < low:
                raise ValueError(f"{name} = {value!r} must be an integer >= {low}")
        if not self.fd_step > 0:
            raise ValueError(f"fd_step = {self.fd_step!r} must be > 0")
        if not self.max_state > 0:
            raise ValueError(f"max_state = {self.max_state!r} must be > 0")


@dataclass(frozen=True)
class CosimOptions:
    """The co-simulated path (pyfmu_wrapper.master).

    h: macro step [s], adjusted to a whole number of steps per period. The default
        Gauss-Seidel at 1e-3 s is measured within 1e-4 of CoupledRig at 150-250 rpm,
        I = 2.4-12 kg, ~4 ms per period.
    scheme: the master's coupling scheme; None = the master's default.
    warm_start: start Newton from the CoupledRig orbit with its period-map Jacobian (the
        co-simulation's own map then only corrects the coupling error: 2-3 co-simulated
        periods instead of ~8); the criterion is checked on the co-simulated map itself.
        Only without an ``initial_state`` and with method "newton".
    jacobian: where the continuation's Newton Jacobian and Floquet multipliers come from.
        "coupled": the monolithic CoupledRig's variational flow (one period) at the same
        states and parameter, the residual from the co-simulated map (its orbits are the
        co-simulation's; the multipliers those of the rig's equations linearised on it).
        "differences": forward differences of the co-simulated map itself (n + 1 periods;
        its discrete map's own multipliers, which its piecewise smoothness disturbs near
        a switch).
    """

    h: float = 1e-3
    scheme: str | None = "gauss_seidel"
    warm_start: bool = True
    jacobian: str = "coupled"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.h) and self.h > 0):
            raise ValueError(f"h = {self.h!r} must be a finite macro step > 0 [s]")
        if self.jacobian not in ("coupled", "differences"):
            raise ValueError(f"jacobian = {self.jacobian!r} must be 'coupled' or "
                             "'differences'")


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
    error_estimate: the criterion's estimated scaled distance to the orbit [-].
    max_abs_m: max |x| over the orbit [m].
    floquet_max: largest |eigenvalue| of the period-map Jacobian (variational or forward
        differences) [-].
    monodromy: the final period-map Jacobian estimate dP/dz (Newton only).
    initial_state: the orbit's states at t = 0, by name.
    inertance_kg, damping_Ns_m: the FMU's ``inertance`` [kg] and ``damping`` [N s/m]
        outputs at this setting (TMDCVT's on the co-simulated path; nan without TMD).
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
    inertance_kg: float = math.nan
    damping_Ns_m: float = math.nan


@dataclass(frozen=True)
class SolverResult:
    """What a solver of METHODS returns: the orbit's start z, its samples (t, Z) over one
    period or the extrema of the period (PeriodMap.orbit), the criterion (converged,
    residual, error_estimate; module docstring), and for Newton the largest |Floquet
    multiplier| and the final Jacobian estimate."""

    z: np.ndarray
    samples: OrbitRecord
    converged: bool
    residual: float
    error_estimate: float
    floquet_max: float = math.nan
    jacobian: np.ndarray | None = None


def validate_point(speed_rpm: float, cvt_ratio: float | None,
                   params: Mapping[str, float]) -> None:
    """Raise ValueError naming the bad field: speed_rpm must be finite, > 0 and within
    limits.SPEED_RPM, crank_amplitude (if given) within limits.AMPLITUDE_M, cvt_ratio
    within [cvt_ratio_min, cvt_ratio_max]."""
    if not (isinstance(speed_rpm, int | float | np.floating | np.integer)
            and math.isfinite(speed_rpm) and speed_rpm > 0):
        raise ValueError(f"speed_rpm = {speed_rpm!r} must be a finite number > 0 [rpm]")
    if not limits.SPEED_RPM.contains(float(speed_rpm)):
        raise ValueError(f"speed_rpm = {float(speed_rpm):g} is outside the valid range "
                         f"{limits.SPEED_RPM.text()}")
    amp = params.get("crank_amplitude")
    if amp is not None and not limits.AMPLITUDE_M.contains(float(amp)):
        raise ValueError(f"crank_amplitude = {float(amp):g} is outside the valid range "
                         f"{limits.AMPLITUDE_M.text()}")
    if cvt_ratio is not None:
        lo, hi = params["cvt_ratio_min"], params["cvt_ratio_max"]
        if not (math.isfinite(cvt_ratio) and lo - 1e-12 <= cvt_ratio <= hi + 1e-12):
            raise ValueError(f"cvt_ratio = {cvt_ratio!r} is outside [cvt_ratio_min, "
                             f"cvt_ratio_max] = [{lo}, {hi}]")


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


def half_peak_to_peak(t: np.ndarray, x: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """(half peak-to-peak, max |x|) of the Hermite interpolant of x(t) with slopes v."""
    lo, hi = hermite_extrema(t, x, v)
    return 0.5 * (hi - lo), max(abs(lo), abs(hi))


# -- solvers ---------------------------------------------------------------------------

def _scaled_norm(v: np.ndarray, scale: np.ndarray) -> float:
    return float(np.max(np.abs(v / scale)))


#: with states known inactive, the variational flow is used only for more active states
#: than this: a flow costs 2.8 (CoupledRig) to 3.2-3.9 (RigEffects, nominal to backlash)
#: plain periods at 200 rpm, forward differences one period per active state
VARIATIONAL_BREAK_EVEN = 4


def _newton(pmap: PeriodMap, z: np.ndarray, scale: np.ndarray, opts: SteadyStateOptions, *,
            jacobian: np.ndarray | None = None, inactive: np.ndarray | None = None
            ) -> SolverResult:
    """Quasi-Newton on P(z) - z (module docstring). jacobian: an estimate to start with
    instead of forward differences; inactive: boolean mask of states whose Jacobian column
    is known to vanish (not perturbed)."""
    n, rtol = len(z), opts.rtol
    eye = np.eye(n)
    skip = np.zeros(n, bool) if inactive is None else inactive

    # an FMU with variational equations gives the monodromy from one period (2.8-3.9 plain
    # periods of cost) instead of one period per active state
    variational = (opts.variational and isinstance(pmap, FmuPeriodMap)
                   and pmap.has_sensitivities
                   and (not skip.any() or int(np.sum(~skip)) > VARIATIONAL_BREAK_EVEN))

    def forward_differences(z0: np.ndarray, p0: np.ndarray) -> np.ndarray:
        if variational:
            return pmap.flow(z0).monodromy
        J = np.zeros((n, n))
        for j in np.flatnonzero(~skip):
            dz = np.zeros(n)
            dz[j] = opts.fd_step * scale[j]
            J[:, j] = (pmap(z0 + dz) - p0) / dz[j]
        return J

    def floquet(J: np.ndarray) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(J))))

    samples = None                  # sampling costs ~1 doStep per sample: only when needed
    if jacobian is None and variational:
        fl = pmap.flow(z)
        p, J = fl.z_end, fl.monodromy
    else:
        p = pmap(z)
        J = forward_differences(z, p) if jacobian is None else np.array(jacobian,
                                                                        dtype=float)
    F = p - z
    A, mu = J - eye, floquet(J)
    res = _scaled_norm(F, scale)
    done = False
    for _ in range(opts.max_newton):
        try:
            step = -np.linalg.solve(A, F)
        except np.linalg.LinAlgError:
            break
        est = _scaled_norm(step, scale)
        if est < rtol:
            done = True
            break
        z_new = z + step
        if not _scaled_norm(z_new, scale) <= opts.max_state:
            break
        samples_new = None
        if est < LAZY_SAMPLING * rtol:
            p_new, samples_new = pmap.orbit(z_new, opts.samples_per_period)
        else:
            p_new = pmap(z_new)
        F_new = p_new - z_new
        res_new = _scaled_norm(F_new, scale)
        if not np.all(np.isfinite(F_new)):
            break
        if res_new > 0.5 * res:                       # slow: refresh the Jacobian
            J = forward_differences(z_new, p_new)
            A, mu = J - eye, floquet(J)
        else:                                         # Broyden rank-1 update, no cost
            A = A + np.outer(F_new - F - A @ step, step) / float(step @ step)
        z, samples, F, res = z_new, samples_new, F_new, res_new
    if not done:                                      # the estimate at the last iterate
        try:
            est = _scaled_norm(np.linalg.solve(A, F), scale)
        except np.linalg.LinAlgError:
            est = math.inf
    if samples is None:
        samples = pmap.orbit(z, opts.samples_per_period)[1]
    return SolverResult(z, samples, est < rtol, res, est, mu, A + eye)


def _time_stepping(pmap: PeriodMap, z: np.ndarray, scale: np.ndarray,
                   opts: SteadyStateOptions, *, jacobian: np.ndarray | None = None,
                   inactive: np.ndarray | None = None) -> SolverResult:
    """Period after period until the windowed contraction estimate (module docstring)
    bounds the distance to the orbit by rtol (jacobian, inactive: not used)."""
    deltas: list[float] = []
    est = math.inf
    converged = False
    window = opts.window
    for _ in range(opts.max_periods):
        z_new = pmap(z)
        deltas.append(_scaled_norm(z_new - z, scale))
        z = z_new
        if len(deltas) >= 2 * window:
            d_now = max(deltas[-window:])
            d_prev = max(deltas[-2 * window:-window])
            rho = (d_now / d_prev) ** (1.0 / window) if d_prev > 0 else 0.0
            est = d_now * rho / (1.0 - rho) if rho < 1.0 else math.inf
            if est < opts.rtol:
                converged = True
                break
    z_end, record = pmap.orbit(z, opts.samples_per_period)
    return SolverResult(z, record, converged, _scaled_norm(z_end - z, scale), est)


Solver = Callable[..., SolverResult]
#: solver(period map, start z, scales, options with rtol set, *, jacobian, inactive)
METHODS: dict[str, Solver] = {"newton": _newton, "time-stepping": _time_stepping}


def _solve(pmap: PeriodMap, method: str, z0: np.ndarray, scale: np.ndarray,
           opts: SteadyStateOptions, jacobian: np.ndarray | None, inactive: np.ndarray
           ) -> tuple[SolverResult, str]:
    """METHODS[method], then time-stepping from Newton's last iterate if Newton failed."""
    res = METHODS[method](pmap, z0, scale, opts, jacobian=jacobian, inactive=inactive)
    if method == "newton" and not res.converged:
        marched = _time_stepping(pmap, res.z, scale, opts)
        return replace(marched, floquet_max=res.floquet_max, jacobian=res.jacobian), \
            "newton->time-stepping"
    return res, method


# -- model, parameters, period map, start ----------------------------------------------

def _model(identifier: str | None, cvt_ratio: float | None, path: str) -> str:
    """The FMU whose parameters define the point (and, except for the co-simulated pair,
    whose period map is solved): identifier None means CoupledRig with a TMD and
    MainStructure without; the co-simulated pair uses CoupledRig's parameters."""
    if cvt_ratio is None:
        if identifier is None:
            return "MainStructure"
        if "tmd_force" not in fmus.info(identifier).variables:
            raise ValueError(f"identifier = {identifier!r} has no tmd_force input, so it "
                             "cannot run without TMD (cvt_ratio None): give identifier None "
                             "or 'MainStructure'")
        return identifier
    if path == "cosim":
        if identifier is not None:
            raise ValueError(f"identifier = {identifier!r}: the co-simulated path always "
                             "couples MainStructure and TMDCVT (give identifier None)")
        return "CoupledRig"
    ident = identifier or "CoupledRig"
    if "cvt_ratio" not in fmus.info(ident).variables:
        raise ValueError(f"identifier = {ident!r} has no cvt_ratio input, so it has no TMD: "
                         "give cvt_ratio None for the structure alone")
    return ident


def _parameters(ident: str, cvt_ratio: float | None, params: Mapping[str, float] | None
                ) -> tuple[dict[str, float], dict[str, float]]:
    """(the caller's parameters that apply, all parameters with the FMU's defaults);
    without TMD the TMD's parameters do not apply and are left out."""
    p = dict(fmus.info(ident).parameters())
    if cvt_ratio is None:
        pool = {k: v for k, v in (params or {}).items() if k in p}
    else:
        pool = dict(params or {})
    unknown = set(pool) - set(p)
    if unknown:
        raise KeyError(f"{ident} has no parameter(s) {sorted(unknown)}")
    p.update(pool)
    return pool, p


def _period_map(path: str, ident: str, speed_rpm: float, cvt_ratio: float | None,
                pool: Mapping[str, float], cosim: CosimOptions,
                instance: fmus.Instance | None) -> PeriodMap:
    if cvt_ratio is not None and path == "cosim":
        return CosimPeriodMap(speed_rpm, float(cvt_ratio), pool, cosim.h, cosim.scheme)
    own = instance is None
    if own:
        instance = fmus.Instance(ident)
    elif instance.info.md.modelName != fmus.info(ident).md.modelName:
        raise ValueError(f"instance is a {instance.info.md.modelName}, not {ident}")
    fixed = setting_inputs(pool, cvt_ratio)
    try:
        return FmuPeriodMap(instance, speed_rpm, fixed, state_names(ident),
                            owns_instance=own)
    except Exception:
        if own:
            instance.free()
        raise


def linear_scales(speed_rpm: float, lin: Mapping[str, Any]) -> dict[str, float]:
    """Amplitudes of the core states in the linear steady state ``lin``
    (:func:`linear_steady_state` at ``speed_rpm``): |X|, w |X|, |U|, w |U|."""
    w = forcing_frequency(speed_rpm)
    X, U = abs(lin["X"]), abs(lin["U"])
    return {"x": X, "v": w * X, "relative_displacement": U, "relative_velocity": w * U}


def _start(pmap: PeriodMap, ident: str, speed_rpm: float, cvt_ratio: float | None,
           p: Mapping[str, float], initial_state: Mapping[str, float] | None,
           describing_function: bool) -> tuple[np.ndarray, np.ndarray]:
    """Start z0 (initial_state, else the linear steady state, else the FMU's start values)
    and the scales (the linear amplitudes; extra states from one period of the map)."""
    lin = linear_steady_state(speed_rpm, cvt_ratio, p)
    nominal = linear_scales(speed_rpm, lin)          # the scales stay the linear ones
    X = nominal["x"]
    if describing_function and cvt_ratio is not None:
        lin = linear_steady_state(speed_rpm, cvt_ratio, p, describing_function=True)
    start_values = fmus.info(ident).variables
    z0 = np.empty(len(pmap.states))
    scale = np.empty(len(pmap.states))
    for i, name in enumerate(pmap.states):
        if initial_state is not None and name in initial_state:
            z0[i] = float(initial_state[name])
        elif name in lin:
            z0[i] = lin[name]
        else:
            var = start_values.get(name)
            z0[i] = float(var.start) if var is not None and var.start is not None else 0.0
        scale[i] = nominal.get(name, 0.0)
    if np.any(scale <= 0):                        # extra states: scale from one period
        z1 = pmap(z0)
        floor = 1e-6 * max(X, 1e-12)
        scale = np.where(scale > 0, scale, np.maximum(np.maximum(np.abs(z1), np.abs(z0)),
                                                      floor))
    return z0, scale


def _inactive_mask(states: Sequence[str], inactive_states: Sequence[str], ident: str
                   ) -> np.ndarray:
    bad = set(inactive_states) - set(states)
    if bad:
        raise KeyError(f"inactive_states: {sorted(bad)} are not states of {ident}")
    return np.array([name in inactive_states for name in states])


def _amplitudes(states: Sequence[str], samples: OrbitRecord,
                with_tmd: bool) -> tuple[float, float, float]:
    """(main-mass amplitude, max |x|, TMD relative amplitude or nan) [m] of a sampled orbit
    or of the extrema of its period."""
    if isinstance(samples, Extrema):
        ix = states.index("x")
        lo, hi = float(samples.lo[ix]), float(samples.hi[ix])
        amp, max_abs = 0.5 * (hi - lo), max(abs(lo), abs(hi))
        if not with_tmd:
            return amp, max_abs, math.nan
        iu = states.index("relative_displacement")
        return amp, max_abs, 0.5 * float(samples.hi[iu] - samples.lo[iu])
    t, Z = samples
    ix, iv = states.index("x"), states.index("v")
    amp, max_abs = half_peak_to_peak(t, Z[:, ix], Z[:, iv])
    if not with_tmd:
        return amp, max_abs, math.nan
    iu, iw = states.index("relative_displacement"), states.index("relative_velocity")
    return amp, max_abs, half_peak_to_peak(t, Z[:, iu], Z[:, iw])[0]


# -- public API ------------------------------------------------------------------------

def steady_state(speed_rpm: float, cvt_ratio: float | None,
                 params: Mapping[str, float] | None = None, *,
                 identifier: str | None = None,
                 path: PathName = "coupled", method: MethodName = "newton",
                 options: SteadyStateOptions | None = None,
                 cosim: CosimOptions | None = None,
                 instance: fmus.Instance | None = None,
                 initial_state: Mapping[str, float] | None = None,
                 start_jacobian: np.ndarray | None = None,
                 inactive_states: Sequence[str] = ()) -> SteadyState:
    """Periodic steady state of the main mass at servo speed ``speed_rpm`` [rpm] and CVT
    ratio ``cvt_ratio`` [-] (None: no TMD — MainStructure with tmd_force = 0, eq 14).

    params: FMU parameter values [SI] overriding the defaults (e.g. crank_amplitude [m],
    friction_force [N]); without TMD the TMD's parameters are left out.
    identifier: the FMU integrated on path "coupled" (an FMU with the CoupledRig
    interface); None = CoupledRig with a TMD, MainStructure without. One that cannot be
    used as asked (e.g. a TMD model with cvt_ratio None) raises ValueError naming it.
    path: "coupled" (one FMU) or "cosim" (the co-simulated MainStructure + TMDCVT pair,
    settings ``cosim``; without TMD both paths integrate MainStructure).
    method: a key of METHODS; options: SteadyStateOptions (tolerance and effort).
    instance: a CS instance of the FMU to reuse (it is reset; not freed).
    initial_state: start states by name (the others: the linear steady state).
    start_jacobian: a period-map Jacobian estimate (e.g. ``monodromy`` of a neighbouring
    speed) used instead of the forward differences at the start (saves one period per
    state; recomputed anyway if the iteration stalls).
    inactive_states: states known not to act on the period map (a switched-off degree of
    freedom that relaxes to zero within a period, e.g. RigEffects' inerter_* / flywheel_*
    when their effect is off): their Jacobian columns are zero and not perturbed (one
    period saved per state). A name that is not a state raises KeyError."""
    if path not in PATHS:
        raise ValueError(f"path = {path!r} must be 'coupled' or 'cosim'")
    if method not in METHODS:
        raise ValueError(f"method = {method!r} must be one of {', '.join(METHODS)}")
    opts = options or SteadyStateOptions()
    cosim = cosim or CosimOptions()
    paired = path == "cosim" and cvt_ratio is not None
    if opts.rtol is None:
        opts = replace(opts, rtol=COSIM_RTOL if paired else DEFAULT_RTOL)
    ident = _model(identifier, cvt_ratio, path)
    pool, p = _parameters(ident, cvt_ratio, params)
    validate_point(speed_rpm, cvt_ratio, p)
    speed_rpm = float(speed_rpm)
    warm_periods = 0.0
    if paired and cosim.warm_start and initial_state is None and method == "newton":
        # the monolithic CoupledRig (same physics, no coupling error) gives the start
        # orbit and the start Jacobian; the fixed point solved is the co-simulation's
        warm = steady_state(speed_rpm, cvt_ratio, pool, options=SteadyStateOptions(
            fd_step=opts.fd_step, samples_per_period=opts.samples_per_period,
            describing_function=opts.describing_function))
        initial_state = {k: warm.initial_state[k] for k in CORE_STATES}
        start_jacobian, warm_periods = warm.monodromy, warm.periods
    pm = _period_map(path, ident, speed_rpm, cvt_ratio, pool, cosim, instance)
    try:
        inactive = _inactive_mask(pm.states, inactive_states, ident)
        z0, scale = _start(pm, ident, speed_rpm, cvt_ratio, p, initial_state,
                           opts.describing_function)
        res, used = _solve(pm, method, z0, scale, opts, start_jacobian, inactive)
        inertance, damping = pm.tmd_setting()
        periods = float(pm.evaluations) + warm_periods
    finally:
        pm.free()
    amp, max_abs, tmd_amp = _amplitudes(pm.states, res.samples, cvt_ratio is not None)
    return SteadyState(amplitude_m=amp, tmd_relative_amplitude_m=tmd_amp, periods=periods,
                       converged=bool(res.converged), method=used, residual=res.residual,
                       error_estimate=res.error_estimate, max_abs_m=max_abs,
                       floquet_max=res.floquet_max, monodromy=res.jacobian,
                       speed_rpm=speed_rpm,
                       cvt_ratio=None if cvt_ratio is None else float(cvt_ratio),
                       initial_state=dict(zip(pm.states, map(float, res.z), strict=True)),
                       inertance_kg=inertance, damping_Ns_m=damping)
