"""Pseudo-arclength continuation of the rig's periodic orbit, with stability and folds.

A periodic orbit is a fixed point z = P(z; p) of the period map (pyfmu_wrapper.analysis.
period_map) at a scalar parameter p: the servo speed ``speed_rpm`` (the period T = 60 / s
changes with it), the ``cvt_ratio``, the inertance ``inertance_kg`` (set through the CVT
ratio, eq 10 inverted) or any Real parameter of the FMU (e.g. RigEffects'
``tmd_spring_hardening``, ``backlash_half_gap``). The branch y(s) = (z(s), p(s)) is followed
in its arclength s (docs/continuation.md):

- predictor: y + ds t, t the unit tangent of the branch (the null vector of the bordered
  Jacobian [M - I, dP/dp], oriented along the secant from the previous point); all components scaled
  (z by the linear steady-state amplitudes, p by ``parameter_scale``);
- corrector: Newton on G(y) = [P(z; p) - z, t . (y - y_pred)] (the pseudo-arclength
  condition), with the bordered Jacobian of the last point (chord) and Broyden rank-1 updates
  of its top rows, until the estimated error of the iterate is below ``tol``; the period
  from it is then integrated once more as the variational flow (at requested values sampled
  for the amplitude), whose Newton step with the fresh Jacobian must be below
  ``accept_tol``; at a requested parameter value the last row is e_p . (y - y_pred) = 0
  instead (correction at fixed p), so the requested values are hit exactly; the predictor
  there is the cubic Hermite interpolant through the last two points and their tangents;
- step control: the step grows by ``grow`` after a correction in <= ``fast_iterations``
  iterations, shrinks by ``shrink`` after a slow one, halves on failure, within
  [ds_min, ds_max];
- at every point (``refresh_every``) the monodromy M and dP/dp come from ``flow``: the
  FMU's variational equations (FmuPeriodMap.flow, one period) where the FMU has them,
  else forward differences (one period per state plus one for the parameter).
  The Floquet multipliers are the eigenvalues of M; the point is ``stable`` when every
  |mu| < 1 - STABILITY_TOL
  (marginal points count as unstable);
- test functions: the parameter component of the tangent (a fold, saddle-node: a real
  multiplier crosses +1 and p turns), det(M - I) without a turn of p (a branch point, e.g.
  the symmetry-breaking pitchfork of a half-wave symmetric orbit) and det(M + I) (period
  doubling: a real multiplier crosses -1). A sign change between consecutive points is
  located by the secant method on the test function over the arclength step, each trial
  point corrected on the branch, until the parameter is known to ``locate_tol`` (0.01 rpm
  by default).

Results are dataclasses: :class:`BranchPoint` (one orbit), :class:`Bifurcation` (a located
fold or period doubling) and :class:`ContinuationResult` (the branch, the points at the
requested parameter values, the bifurcations and the cost in period integrations).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from .. import fmus, relations
from .period_map import (
    CORE_STATES,
    CosimPeriodMap,
    Extrema,
    Flow,
    FmuPeriodMap,
    OrbitRecord,
    PeriodMap,
    fmu_tmd_setting,
    setting_inputs,
    state_names,
)
from .steady_state import (
    CosimOptions,
    PathName,
    SteadyStateOptions,
    _amplitudes,
    _parameters,
    _start,
    linear_scales,
    steady_state,
    validate_point,
)

#: a point is stable when every Floquet multiplier has |mu| < 1 - STABILITY_TOL; the FMUs'
#: variational monodromy is accurate to ~1e-6, the forward-difference one to ~1e-5, so
#: points within 1e-4 of neutral stability are reported unstable rather than guessed
STABILITY_TOL = 1e-4
BifurcationKind = Literal["fold", "branch-point", "period-doubling"]


@dataclass(frozen=True)
class ContinuationOptions:
    """Tolerances and step control (module docstring). Steps are in the scaled
    coordinates (z / linear amplitudes, p / parameter_scale).

    ds, ds_min, ds_max: first, smallest and largest arclength step [-].
    grow, shrink: step factors after a fast / slow correction [-].
    fast_iterations, slow_iterations: what counts as fast / slow [-].
    tol: bound on the estimated error of the chord iterate that ends a correction [-].
    accept_tol: bound on the scaled Newton step at the orbit integrated once more after
        the correction (the reported orbit, its samples and its monodromy) [-].
    refresh_every: at requested values, the monodromy is refreshed by a variational flow
        at least every this many points (else the last one's multipliers are reported) [-].
    refresh_margin: ... and at every point whose predecessor had a multiplier with
        |mu| > 1 - refresh_margin [-].
    max_iterations: corrector iterations before the step is halved [-].
    max_points: branch points before the continuation stops [-].
    parameter_scale: unit of p in the scaled coordinates (None: 1 rpm for speed_rpm, 1 %
        of the start value, at least 1e-3, otherwise).
    fd_step: forward-difference step of the fallback flow, relative to the scales [-].
    locate_tol: a fold or period doubling is located to this accuracy in p [p's unit].
    samples_per_period: samples of the orbit for its amplitude (as steady_state) [-].
    range_margin: a branch that leaves the requested range [lo, hi] is followed up to this
        fraction of hi - lo beyond it before the continuation stops (it may turn back
        through a fold there and re-enter the range) [-].
    monodromy_tol: at a requested value, the reported monodromy (multipliers) is one
        integrated at a point within this (relative) distance of the orbit [-].
    sample_branch: sample every branch point (amplitude along the whole branch), not only
        the requested ones and the bifurcations.
    """

    ds: float = 0.5
    ds_min: float = 1e-4
    ds_max: float = 50.0
    grow: float = 1.6
    shrink: float = 0.6
    fast_iterations: int = 6
    slow_iterations: int = 9
    tol: float = 1e-8
    accept_tol: float = 1e-7
    refresh_every: int = 1
    refresh_margin: float = 0.05
    max_iterations: int = 12
    max_points: int = 4000
    parameter_scale: float | None = None
    fd_step: float = 1e-6
    locate_tol: float = 0.01
    samples_per_period: int = 48
    sample_branch: bool = False
    monodromy_tol: float = 1e-4
    range_margin: float = 0.1

    def __post_init__(self) -> None:
        for name in ("ds", "ds_min", "ds_max", "tol", "accept_tol", "fd_step",
                     "locate_tol", "refresh_margin", "monodromy_tol", "range_margin"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} must be a finite number > 0")
        if not self.ds_min <= self.ds <= self.ds_max:
            raise ValueError(f"ds = {self.ds!r} must lie in [ds_min, ds_max] = "
                             f"[{self.ds_min}, {self.ds_max}]")
        if not self.grow >= 1.0:
            raise ValueError(f"grow = {self.grow!r} must be >= 1")
        if not 0.0 < self.shrink <= 1.0:
            raise ValueError(f"shrink = {self.shrink!r} must be in (0, 1]")
        for name, low in (("fast_iterations", 1), ("slow_iterations", 1),
                          ("max_iterations", 1), ("max_points", 1), ("refresh_every", 1),
                          ("samples_per_period", 2)):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value < low:
                raise ValueError(f"{name} = {value!r} must be an integer >= {low}")
        if self.parameter_scale is not None and not self.parameter_scale > 0:
            raise ValueError(f"parameter_scale = {self.parameter_scale!r} must be > 0")


@dataclass(frozen=True)
class BranchPoint:
    """One periodic orbit on the branch.

    parameter: value of the continued parameter [its unit]; speed_rpm [rpm] and cvt_ratio
    [-] of the orbit; state: z at t = 0 by name; amplitude_m: half the peak-to-peak x over
    the period (nan where the orbit was not sampled); max_abs_m: max |x|;
    tmd_relative_amplitude_m: half peak-to-peak u; multipliers: Floquet multipliers sorted
    by decreasing modulus; stable: every |mu| < 1 - STABILITY_TOL; requested: the point is
    at a requested parameter value; arclength: s along the branch (scaled) [-];
    tangent_parameter: the parameter component of the unit tangent (its sign tells the
    direction of p along the branch); iterations: corrector iterations it took."""

    parameter: float
    speed_rpm: float
    cvt_ratio: float | None
    state: dict[str, float]
    amplitude_m: float
    max_abs_m: float
    tmd_relative_amplitude_m: float
    multipliers: np.ndarray = field(repr=False)
    stable: bool
    requested: bool
    arclength: float
    tangent_parameter: float
    iterations: int

    @property
    def floquet_max(self) -> float:
        """Largest |Floquet multiplier|."""
        return float(np.max(np.abs(self.multipliers)))


@dataclass(frozen=True)
class Bifurcation:
    """A located fold (saddle-node, p turns along the branch), branch point (a real
    multiplier crosses +1, p goes on) or period doubling (a multiplier crosses -1): its
    parameter value, the orbit there, and the bracket [lo, hi] of p it was narrowed to."""

    kind: BifurcationKind
    parameter: float
    point: BranchPoint
    bracket: tuple[float, float]


@dataclass
class ContinuationResult:
    """A continued branch.

    parameter: name of the continued parameter; requested: the requested parameter values
    (sorted); points: the orbits at the requested values, in branch order (a value the
    branch crosses several times, e.g. inside an S-curve, has several); branch: every
    point of the branch in arclength order (the requested points among them); bifurcations:
    the located folds and period doublings; evaluations: period integrations (incl. those
    of the flows); complete: the branch reached both ends of the requested range."""

    parameter: str
    requested: np.ndarray
    points: list[BranchPoint]
    branch: list[BranchPoint]
    bifurcations: list[Bifurcation]
    evaluations: int
    complete: bool
    inertance_kg: float = math.nan
    damping_Ns_m: float = math.nan

    def at(self, value: float) -> list[BranchPoint]:
        """The orbits at the requested value ``value`` (branch order)."""
        return [p for p in self.points if p.parameter == float(value)]

    def first(self) -> list[BranchPoint]:
        """One orbit per requested value: the first the branch reaches (continuing from
        the lowest value, this is the up-sweep's orbit where several coexist)."""
        out: dict[float, BranchPoint] = {}
        for p in self.points:
            out.setdefault(p.parameter, p)
        return [out[float(v)] for v in self.requested if float(v) in out]

    @property
    def amplitude_m(self) -> np.ndarray:
        """Amplitude [m] at every requested value (the first orbit, see :meth:`first`;
        nan where the branch did not reach it)."""
        got = {p.parameter: p.amplitude_m for p in self.first()}
        return np.array([got.get(float(v), math.nan) for v in self.requested])

    @property
    def stable(self) -> np.ndarray:
        """Stability of the orbit :attr:`amplitude_m` reports, per requested value."""
        got = {p.parameter: p.stable for p in self.first()}
        return np.array([got.get(float(v), False) for v in self.requested])

    def folds(self) -> list[Bifurcation]:
        return [b for b in self.bifurcations if b.kind == "fold"]

    def period_doublings(self) -> list[Bifurcation]:
        return [b for b in self.bifurcations if b.kind == "period-doubling"]

    def stable_branches(self) -> list[list[BranchPoint]]:
        """The branch cut into maximal runs of stable points (each a list in arclength
        order): what a diagnosis compares with measured data, e.g. choosing, at a speed,
        the stable orbit nearest the measurement."""
        runs: list[list[BranchPoint]] = []
        prev_stable = False
        for p in self.branch:
            if p.stable:
                if prev_stable:
                    runs[-1].append(p)
                else:
                    runs.append([p])
            prev_stable = p.stable
        return runs


#: corrector iterations after which a piecewise-smooth map's corrector may give up when its
#: steps stop halving (_Continuer.stalled)
STALL_ITERATIONS = 4
#: corrector failures in a row after which a piecewise-smooth map's continuation hops
HOP_AFTER = 3


# -- the parametrised period map --------------------------------------------------------

class Family:
    """P(z; p): period maps of one model at values of the parameter ``name``.

    ``make(p)`` returns the PeriodMap at p; the FMU instance (if any) is shared and owned by
    the family (:meth:`free`). ``fixed`` are the other parameters and inputs."""

    def __init__(self, name: str, make: Callable[[float], PeriodMap], states: Sequence[str],
                 release: Callable[[], None] = lambda: None,
                 move: Callable[[PeriodMap, float], None] | None = None) -> None:
        self.name = name
        self._make = make
        self.states = list(states)
        self._release = release
        self._move = move            # moves a map to another p in place (no new map)
        self._cache: tuple[float, PeriodMap] | None = None
        self.evaluations = 0
        #: a family of a smooth model of the same states whose flow gives the Jacobian
        #: (CosimOptions.jacobian = "coupled"), else None
        self.surrogate: Family | None = None

    def at(self, p: float) -> PeriodMap:
        if self._cache is not None and self._cache[0] != p and self._move is not None:
            self._move(self._cache[1], p)
            self._cache = (p, self._cache[1])
        if self._cache is None or self._cache[0] != p:
            if self._cache is not None:
                self.evaluations += self._cache[1].evaluations
                self._cache[1].free()
            self._cache = (p, self._make(p))
        return self._cache[1]

    def current(self) -> PeriodMap | None:
        """The period map last used (None before the first)."""
        return self._cache[1] if self._cache is not None else None

    def total_evaluations(self) -> int:
        own = self.evaluations + (self._cache[1].evaluations if self._cache else 0)
        return own + (self.surrogate.total_evaluations() if self.surrogate else 0)

    def __call__(self, z: np.ndarray, p: float) -> np.ndarray:
        return self.at(p)(z)

    def free(self) -> None:
        if self._cache is not None:
            self.evaluations += self._cache[1].evaluations
            self._cache[1].free()
            self._cache = None
        if self.surrogate is not None:
            self.surrogate.free()
        self._release()


def fmu_family(name: str, identifier: str, speed_rpm: float, cvt_ratio: float | None,
               pool: Mapping[str, float], instance: fmus.Instance | None = None,
               params: Mapping[str, float] | None = None, *,
               owns_instance: bool = False) -> Family:
    """Family of :class:`FmuPeriodMap` of ``identifier`` (one instance, reset per period)
    in the parameter ``name`` (speed_rpm, cvt_ratio, inertance_kg or an FMU parameter),
    the others fixed at speed_rpm, cvt_ratio (None: no TMD, tmd_force 0) and ``pool``.
    The family frees the instance if it made it or ``owns_instance``."""
    own = instance is None or owns_instance
    inst = fmus.Instance(identifier) if instance is None else instance
    variables = inst.info.variables
    if name not in ("speed_rpm", "cvt_ratio", "inertance_kg") and name not in variables:
        if own:
            inst.free()
        raise KeyError(f"parameter: {identifier} has no variable {name!r}")
    base = setting_inputs(pool, cvt_ratio)
    states = state_names(identifier)

    def make(p: float) -> PeriodMap:
        fixed, speed = dict(base), speed_rpm
        if name == "speed_rpm":
            speed = p
        elif name == "inertance_kg":
            fixed["cvt_ratio"] = relations.ratio_for_inertance(p, params)
        else:
            fixed[name] = p
        return FmuPeriodMap(inst, speed, fixed, states)

    real = name in ("speed_rpm", "cvt_ratio", "inertance_kg") or variables[name].type == "Real"
    return Family(name, make, states, inst.free if own else (lambda: None),
                  _mover(name, params) if real else None)


def _mover(name: str, params: Mapping[str, float] | None
           ) -> Callable[[PeriodMap, float], None]:
    """Family.move for maps with ``set_value`` (FmuPeriodMap, CosimPeriodMap): p of the
    parameter ``name``, an inertance through the CVT ratio that gives it."""

    def move(pm: PeriodMap, p: float) -> None:
        assert isinstance(pm, FmuPeriodMap | CosimPeriodMap)
        if name == "inertance_kg":
            pm.set_value("cvt_ratio", relations.ratio_for_inertance(p, params))
        else:
            pm.set_value(name, p)

    return move


def cosim_family(name: str, speed_rpm: float, cvt_ratio: float, pool: Mapping[str, float],
                 cosim: CosimOptions) -> Family:
    """Family of :class:`CosimPeriodMap` (the co-simulated pair) in speed_rpm, cvt_ratio,
    inertance_kg or a MainStructure / TMDCVT parameter."""

    def make(p: float) -> PeriodMap:
        speed, ratio, params = speed_rpm, cvt_ratio, dict(pool)
        if name == "speed_rpm":
            speed = p
        elif name == "cvt_ratio":
            ratio = p
        elif name == "inertance_kg":
            ratio = relations.ratio_for_inertance(p, pool)
        else:
            params[name] = p
        return CosimPeriodMap(speed, ratio, params, cosim.h, cosim.scheme)

    fam = Family(name, make, list(CORE_STATES), move=_mover(name, pool))
    if cosim.jacobian == "coupled" and name != "inertance_kg":
        # CoupledRig: the same equations unsplit, the same states in the same order
        fam.surrogate = fmu_family(name, "CoupledRig", speed_rpm, cvt_ratio, pool)
        if fam.surrogate.states != fam.states:
            raise RuntimeError(f"CoupledRig states {fam.surrogate.states} are not the "
                               f"co-simulated pair's {fam.states}")
    return fam


def fd_flow(family: Family, z: np.ndarray, p: float, scale: np.ndarray, p_scale: float,
            fd_step: float, inactive: np.ndarray | None = None,
            z_end: np.ndarray | None = None) -> Flow:
    """Flow by forward differences: one period per active state and one for the parameter
    (plus one for z(T) unless ``z_end`` is given).

    A piecewise-smooth map (PeriodMap.switching not None: a fixed-step co-simulation) is
    differentiated on the branch of z: a difference whose period took another branch (it
    straddles a switch, where the map jumps by the co-simulation's error and the quotient
    would be that jump over the step) is taken backwards instead, one period more."""
    n = len(z)
    used = 0
    if z_end is None:
        z_end = family(z, p)
        used += 1
    sig = family.at(p).switching(z)
    M = np.zeros((n, n))
    skip = np.zeros(n, bool) if inactive is None else inactive

    def one_sided(moved: Callable[[float], np.ndarray], signature: Callable[[float], int | None],
                  h: float) -> np.ndarray:
        nonlocal used
        col = (moved(h) - z_end) / h
        used += 1
        if sig is not None and signature(h) != sig:
            col = (moved(-h) - z_end) / -h
            used += 1
        return col

    for j in np.flatnonzero(~skip):
        e = np.zeros(n)
        e[j] = 1.0
        M[:, j] = one_sided(lambda h, e=e: family(z + h * e, p),
                            lambda h, e=e: family.at(p).switching(z + h * e),
                            fd_step * scale[j])
    d_par = one_sided(lambda h: family(z, p + h), lambda h: family.at(p + h).switching(z),
                      fd_step * p_scale)
    return Flow(np.asarray(z_end, float), M, d_par, family.name, used)


def flow(family: Family, z: np.ndarray, p: float, scale: np.ndarray, p_scale: float,
         opts: ContinuationOptions, inactive: np.ndarray | None = None,
         z_end: np.ndarray | None = None) -> Flow:
    """The flow at (z, p): the FMU's variational equations (FmuPeriodMap.flow, one period)
    where the FMU has them and p is one of its parameters, else :func:`fd_flow` (z_end:
    P(z) if known, saves a period)."""
    pm = family.at(p)
    if isinstance(pm, FmuPeriodMap) and getattr(pm, "_sens", None) is not None \
            and family.name != "inertance_kg":
        return pm.flow(z, parameter=family.name)
    if family.surrogate is not None:
        # P(z) from this map, its derivatives from the surrogate's variational flow
        used = 0
        if z_end is None:
            z_end = family(z, p)
            used = 1
        sur = flow(family.surrogate, z, p, scale, p_scale, opts, inactive)
        return Flow(np.asarray(z_end, float), sur.monodromy, sur.d_parameter, family.name,
                    used + sur.evaluations)
    return fd_flow(family, z, p, scale, p_scale, opts.fd_step, inactive, z_end)


# -- the continuation -------------------------------------------------------------------

@dataclass
class _Point:
    y: np.ndarray            # scaled (z, p)
    jac: np.ndarray          # scaled [M - I, dP/dp] for the next chord corrector
    tangent: np.ndarray
    iterations: int
    s: float
    requested: bool
    pd_test: float
    bp_test: float
    mult: np.ndarray
    fresh: bool              # multipliers from a flow at this orbit (else the last one's)
    samples: OrbitRecord | None = None


@dataclass
class _Corrected:
    """A corrected orbit: y (scaled), the iterations, the Jacobian rows for the next chord
    correction, the flow at y (when refreshed there) and the samples of its period."""

    y: np.ndarray
    iterations: int
    jac: np.ndarray
    fl: Flow | None
    samples: OrbitRecord | None


class _Continuer:
    def __init__(self, family: Family, z0: np.ndarray, p0: float, scale: np.ndarray,
                 p_scale: float, opts: ContinuationOptions, inactive: np.ndarray | None,
                 sample: Callable[..., BranchPoint]) -> None:
        self.f, self.opts, self.inactive = family, opts, inactive
        self.w = np.append(scale, p_scale)          # y = (z, p) / w
        # scaled [M - I, dP/dp] = (([M, dP/dp] - [I, 0]) * W): W_ij = w_j / w_i
        self._W = self.w[None, :] / self.w[:-1][:, None]
        self._kappa_seen: list[float] = []   # Newton constants of verified landings
        self._skipped = 0                    # landings in a row that ended on a flow
        self._I = np.eye(len(scale), len(scale) + 1)
        self.n = len(z0)
        self.sample = sample
        self.y0 = np.append(z0, p0) / self.w
        #: the map is only piecewise smooth (PeriodMap.switching): a corrector whose steps
        #: stop contracting (iterates on both sides of a switch, no orbit between) gives up
        #: after STALL_ITERATIONS instead of max_iterations
        self.piecewise = family.at(p0).switching(np.asarray(z0, float)) is not None

    def stalled(self, it: int, norm: float, prev: float) -> bool:
        """A piecewise-smooth map's corrector that has stopped contracting."""
        return self.piecewise and it >= STALL_ITERATIONS and norm > 0.5 * prev

    def unscale(self, y: np.ndarray) -> tuple[np.ndarray, float]:
        v = y * self.w
        return v[:-1], float(v[-1])

    def residual(self, y: np.ndarray) -> np.ndarray:
        z, p = self.unscale(y)
        return (self.f(z, p) - z) / self.w[:-1]

    def jacobian(self, fl: Flow) -> np.ndarray:
        """Scaled [M - I, dP/dp] (n x n+1)."""
        A = np.column_stack([fl.monodromy, fl.d_parameter])
        A -= self._I
        A *= self._W
        return A

    def tangent(self, A: np.ndarray, prev: np.ndarray) -> np.ndarray:
        B = np.vstack([A, prev])
        rhs = np.zeros(self.n + 1)
        rhs[-1] = 1.0
        try:
            t = np.linalg.solve(B, rhs)
        except np.linalg.LinAlgError:
            t = np.linalg.svd(A)[2][-1]
        t /= np.linalg.norm(t)
        return t if t @ prev >= 0 else -t

    def _flow(self, y: np.ndarray, sampled: bool) -> Flow:
        z, p = self.unscale(y)
        n = self.opts.samples_per_period if sampled else 0
        pm = self.f.at(p)
        if isinstance(pm, FmuPeriodMap) and getattr(pm, "_sens", None) is not None \
                and self.f.name != "inertance_kg":
            return pm.flow(z, parameter=self.f.name, samples=n)
        if not n:
            return flow(self.f, z, p, self.w[:-1], self.w[-1], self.opts, self.inactive)
        # the recorded period first (the forward differences move the family to p + dp);
        # it gives P(z)
        z_end, got = pm.orbit(z, n)
        fl = flow(self.f, z, p, self.w[:-1], self.w[-1], self.opts, self.inactive, z_end)
        return replace(fl, samples=got, evaluations=fl.evaluations + 1)

    def correct(self, y_pred: np.ndarray, row: np.ndarray, A: np.ndarray, *,
                fresh: bool = True, sampled: bool = False) -> _Corrected | None:
        """Newton (chord + Broyden) on [F(y); row . (y - y_pred)] from y_pred, with the
        Jacobian rows A. When the estimated error of y + step (the step times the observed
        contraction) or the step itself is below tol, the period from y + step is
        integrated once more: a variational flow (``fresh``; sampled with ``sampled``) or
        a sampled plain period; its residual gives the Newton step there (with the fresh
        Jacobian, else the Broyden one), and the orbit is accepted when that step is below
        accept_tol, else the iteration goes on from there. None on failure."""
        y = y_pred.copy()
        B = np.vstack([A, row])
        z, p = self.unscale(y)
        try:
            F = (self.f(z, p) - z) / self.w[:-1]
        except Exception:          # the FMU refuses the point (e.g. a speed out of range)
            return None
        prev = math.inf
        verified = False
        fl: Flow | None = None
        samples: OrbitRecord | None = None
        for it in range(1, self.opts.max_iterations + 1):
            G = np.append(F, row @ (y - y_pred))
            if not np.all(np.isfinite(G)):
                return None
            try:
                step = -np.linalg.solve(B, G)
            except np.linalg.LinAlgError:
                return None
            norm = float(np.max(np.abs(step)))
            if self.stalled(it, norm, prev):
                return None
            if verified and norm < self.opts.accept_tol:
                # y + step: the orbit (one more Newton step); its samples and monodromy
                # are those of y, within accept_tol of it
                return _Corrected(y + step, it, B[:-1].copy(), fl, samples)
            if not verified and (norm < self.opts.tol or (
                    norm < prev < math.inf and norm * norm / prev < self.opts.tol)):
                verified = True
            prev = norm
            y = y + step
            if self._diverged(y, y_pred):
                return None
            z, p = self.unscale(y)
            try:
                if verified:
                    if fresh:
                        fl = self._flow(y, sampled)
                        z_end, samples = fl.z_end, fl.samples
                    elif sampled:
                        z_end, samples = self.f.at(p).orbit(z, self.opts.samples_per_period)
                    else:
                        z_end = self.f(z, p)
                    F_new = (np.asarray(z_end, float) - z) / self.w[:-1]
                else:
                    F_new = (self.f(z, p) - z) / self.w[:-1]
            except Exception:
                return None
            if verified and fresh:
                assert fl is not None
                B[:-1] = self.jacobian(fl)
            else:
                B[:-1] += np.outer(F_new - F - B[:-1] @ step, step) / float(step @ step)
            F = F_new
        return None

    def _amplitudes(self, record: OrbitRecord | None, size: float) -> np.ndarray:
        """Scaled half peak-to-peak of every state over the recorded period (at least
        1e-3 of the largest), else ``size`` for all: what the steps are measured against."""
        if isinstance(record, Extrema):
            amp = 0.5 * (record.hi - record.lo) / self.w[:-1]
        elif record is not None:
            Z = np.asarray(record[1])
            amp = 0.5 * (Z.max(axis=0) - Z.min(axis=0)) / self.w[:-1]
        else:
            return np.full(self.n, size)
        return np.maximum(amp, 1e-3 * max(float(np.max(amp)), 1e-12))

    @staticmethod
    def _diverged(y: np.ndarray, y_pred: np.ndarray) -> bool:
        """The iterate ran away from the predictor (more than 10 times its size)."""
        return float(np.max(np.abs(y - y_pred))) > 10.0 * max(1.0, float(np.max(
            np.abs(y_pred[:-1]))))

    def _may_skip(self, rel: float, record: OrbitRecord | None) -> bool:
        """Whether a landing may end on the Newton step from a fresh flow without
        integrating the period once more: the flow has extremum sensitivities, the step is
        within monodromy_tol, the quadratic error bound kappa rel^2 (kappa: the largest
        Newton constant seen at the last verified landings) is below accept_tol / 10, and
        the last two landings did not skip (every third one is verified)."""
        if not (isinstance(record, Extrema) and record.d_lo is not None):
            return False
        if len(self._kappa_seen) < 2 or self._skipped >= 2:
            return False
        kappa = max(self._kappa_seen[-8:])
        return rel <= self.opts.monodromy_tol and kappa * rel * rel < 0.1 * self.opts.accept_tol

    def land(self, y_pred: np.ndarray) -> _Corrected | None:
        """Newton at fixed p from y_pred (a requested value): the variational flow at y_pred
        gives the residual and the exact bordered Jacobian; each further iterate is
        integrated once more (with its extrema), as a variational flow while the last step
        was larger than ``monodromy_tol`` times the orbit's size (so the reported monodromy
        is one integrated within that distance of the orbit), else as a plain period with a
        chord step (Broyden-updated Jacobian). Accepted when every state's step is below
        accept_tol times that state's half peak-to-peak over the iterate's period; the
        reported orbit is the iterate plus that step, its amplitudes those of the iterate's
        period (so they are within accept_tol, relative, of the orbit's). None on
        failure."""
        opts, n = self.opts, self.n
        e_p = np.zeros(n + 1)
        e_p[-1] = 1.0
        y = y_pred.copy()
        size = max(float(np.max(np.abs(y[:-1]))), 1e-3)
        try:
            fl = self._flow(y, True)
        except Exception:          # the FMU refuses the point (e.g. a speed out of range)
            return None
        z, _ = self.unscale(y)
        F = (np.asarray(fl.z_end, float) - z) / self.w[:-1]
        B = np.vstack([self.jacobian(fl), e_p])
        kept, record = fl, fl.samples
        fresh_step = 0.0           # relative size of the last step from a fresh Jacobian
        prev = math.inf
        for it in range(1, opts.max_iterations + 1):
            if not np.all(np.isfinite(F)):
                return None
            try:
                step = -np.linalg.solve(B, np.append(F, 0.0))
            except np.linalg.LinAlgError:
                return None
            norm = float(np.max(np.abs(step)))
            if self.stalled(it, norm, prev):
                return None
            prev = norm
            rel = float(np.max(np.abs(step[:-1]) / self._amplitudes(record, size)))
            if rel < opts.accept_tol:
                if fresh_step > 0.0 and record is not kept.samples:
                    # a chord step after a fresh one: Newton's quadratic constant
                    self._kappa_seen.append(rel / fresh_step**2)
                self._skipped = 0
                return _Corrected(y + step, it, B[:-1].copy(), kept, record)
            fresh = record is kept.samples
            if fresh and self._may_skip(rel, record):
                # Newton from the flow at y: y + step is within kappa rel^2 of the orbit;
                # its extrema follow to first order from the flow's extremum sensitivities
                assert isinstance(record, Extrema)
                self._skipped += 1
                return _Corrected(y + step, it, B[:-1].copy(), kept,
                                  record.moved(step[:-1] * self.w[:-1]))
            fresh_step = rel if fresh else 0.0
            y = y + step
            if self._diverged(y, y_pred):
                return None
            z, p = self.unscale(y)
            try:
                if norm > opts.monodromy_tol * size:
                    kept = self._flow(y, True)
                    z_end, record = kept.z_end, kept.samples
                    B[:-1] = self.jacobian(kept)
                    F = (np.asarray(z_end, float) - z) / self.w[:-1]
                    continue
                z_end, record = self.f.at(p).orbit(z, opts.samples_per_period)
            except Exception:
                return None
            F_new = (np.asarray(z_end, float) - z) / self.w[:-1]
            B[:-1] += np.outer(F_new - F - B[:-1] @ step, step) / float(step @ step)
            F = F_new
        return None

    def point(self, res: _Corrected, prev_t: np.ndarray, s: float, requested: bool,
              last: _Point | None = None) -> _Point:
        """The branch point of a corrected orbit: tangent from its Jacobian rows; the
        multipliers from its flow, else (not refreshed) those of ``last``."""
        t = self.tangent(res.jac, prev_t)
        if res.fl is not None:
            mult = np.linalg.eigvals(res.fl.monodromy)
            mult = mult[np.argsort(-np.abs(mult))]
        else:
            assert last is not None
            mult = last.mult
        pd = float(np.real(np.prod(mult + 1.0)))
        bp = float(np.real(np.prod(mult - 1.0)))
        return _Point(res.y, res.jac, t, res.iterations, s, requested, pd, bp, mult,
                      res.fl is not None, res.samples)

    def branch_point(self, pt: _Point, sampled: bool) -> BranchPoint:
        z, p = self.unscale(pt.y)
        bp = self.sample(z, p, pt.samples) if sampled else None
        stable = bool(np.max(np.abs(pt.mult)) < 1.0 - STABILITY_TOL)
        return BranchPoint(
            parameter=p, speed_rpm=bp.speed_rpm if bp else math.nan,
            cvt_ratio=bp.cvt_ratio if bp else None,
            state=dict(zip(self.f.states, map(float, z), strict=True)),
            amplitude_m=bp.amplitude_m if bp else math.nan,
            max_abs_m=bp.max_abs_m if bp else math.nan,
            tmd_relative_amplitude_m=bp.tmd_relative_amplitude_m if bp else math.nan,
            multipliers=pt.mult, stable=stable, requested=pt.requested, arclength=pt.s,
            tangent_parameter=float(pt.tangent[-1]), iterations=pt.iterations)


def _locate(c: _Continuer, a: _Point, b: _Point, test: Callable[[_Point], float],
            tol_p: float) -> tuple[_Point, tuple[float, float]]:
    """Secant (regula falsi with the Illinois modification) on the arclength from point a
    for the zero of ``test`` between a and b, each trial point corrected on the branch
    (on the hyperplane t_a . (y - y_a - ds t_a) = 0); ends when the parameter values of the
    two bracketing points differ by less than tol_p (at a fold p is extremal, so it
    changes only quadratically with the arclength error)."""
    A = a.jac
    lo = (0.0, test(a), a)
    hi = (float((b.y - a.y) @ a.tangent), test(b), b)
    side = 0
    best = b if abs(hi[1]) < abs(lo[1]) else a
    for _ in range(40):
        p_lo, p_hi = c.unscale(lo[2].y)[1], c.unscale(hi[2].y)[1]
        if abs(p_lo - p_hi) < tol_p:
            break
        (s0, f0, _), (s1, f1, _) = lo, hi
        ds = (s0 * f1 - s1 * f0) / (f1 - f0) if f1 != f0 else 0.5 * (s0 + s1)
        if not s0 < ds < s1:
            ds = 0.5 * (s0 + s1)
        res = c.correct(a.y + ds * a.tangent, a.tangent, A)
        if res is None:
            break
        trial = c.point(res, a.tangent, a.s + ds, False)
        ft = test(trial)
        best = trial
        if (ft > 0) == (f0 > 0):
            lo = (ds, ft, trial)
            if side == -1:
                hi = (hi[0], 0.5 * hi[1], hi[2])
            side = -1
        else:
            hi = (ds, ft, trial)
            if side == 1:
                lo = (lo[0], 0.5 * lo[1], lo[2])
            side = 1
    p_lo, p_hi = c.unscale(lo[2].y)[1], c.unscale(hi[2].y)[1]
    return best, (min(p_lo, p_hi), max(p_lo, p_hi))


_POW6 = np.arange(6.0)


def _extrapolate(points: Sequence[_Point], cur: _Point, p_target: float,
                 order: int = 3) -> np.ndarray | None:
    """Predictor at the (scaled) parameter value p_target: the cubic Hermite interpolant of
    z(p) through the last two points and their slopes (both with a refreshed monodromy,
    away from a fold), else the polynomial through z(p) of the last order + 1 points when
    they are monotone in p along with the tangent at the last one (None otherwise, e.g.
    near a fold)."""
    pts = [q for q in points if q.s <= cur.s][-(order + 1):]
    if len(pts) < 2:
        return None
    prev = pts[-2]
    last3 = pts[-3:]
    if len(last3) == 3 and all(q.fresh and abs(q.tangent[-1]) > 0.2 for q in last3):
        # quintic Hermite through the last three points and their slopes dz/dp, if they
        # are monotone in p along the tangents: an extrapolation error ~ h^6 instead of h^4
        ps = np.array([q.y[-1] for q in last3])
        d = np.diff(ps)
        if (np.all(d > 0) or np.all(d < 0)) and all(
                (q.tangent[-1] > 0) == (d[0] > 0) for q in last3):
            h = d[-1]
            x = (ps - ps[-1]) / h
            V = np.zeros((6, 6))
            V[0::2] = x[:, None] ** _POW6
            V[1::2, 1:] = _POW6[1:] * x[:, None] ** _POW6[:-1]
            R = np.empty((6, cur.y.size))
            R[0::2] = [q.y for q in last3]
            R[1::2] = [q.tangent * (h / q.tangent[-1]) for q in last3]
            try:
                coef = np.linalg.solve(V, R)
            except np.linalg.LinAlgError:
                coef = None
            if coef is not None:
                xt = (p_target - ps[-1]) / h
                out = (xt ** np.arange(6)) @ coef
                out[-1] = p_target
                return out
    if prev.fresh and cur.fresh and min(abs(prev.tangent[-1]), abs(cur.tangent[-1])) > 0.2 \
            and (cur.y[-1] - prev.y[-1]) * cur.tangent[-1] > 0:
        # cubic Hermite through the last two points with their slopes dz/dp (the tangents
        # from their flows): an extrapolation error ~6x below the 4-point Lagrange one
        h = cur.y[-1] - prev.y[-1]
        x = (p_target - prev.y[-1]) / h
        d0, d1 = prev.tangent / prev.tangent[-1] * h, cur.tangent / cur.tangent[-1] * h
        h00, h10 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x
        h01, h11 = -2 * x**3 + 3 * x**2, x**3 - x**2
        out = h00 * prev.y + h10 * d0 + h01 * cur.y + h11 * d1
        out[-1] = p_target
        return out
    ps = np.array([q.y[-1] for q in pts])
    d = np.diff(ps)
    if not (np.all(d > 0) or np.all(d < 0)) or (d[-1] > 0) != (cur.tangent[-1] > 0):
        return None
    Y = np.array([q.y for q in pts])
    out = np.zeros_like(cur.y)
    for i in range(len(pts)):                       # Lagrange basis in p
        w = 1.0
        for j in range(len(pts)):
            if j != i:
                w *= (p_target - ps[j]) / (ps[i] - ps[j])
        out += w * Y[i]
    out[-1] = p_target
    return out


def continue_branch(family: Family, z0: np.ndarray, p0: float, requested: Sequence[float],
                    scale: np.ndarray, *, options: ContinuationOptions | None = None,
                    inactive: np.ndarray | None = None,
                    sample: Callable[..., BranchPoint] | None = None,
                    direction: float = 1.0, guess: bool = False) -> ContinuationResult:
    """Continue the orbit z0 at p0 (a fixed point of family.at(p0), to be corrected here)
    in the parameter family.name towards increasing p (direction > 0) or decreasing p,
    through folds, until p leaves [min(requested), max(requested)]. ``sample(z, p)`` gives
    a BranchPoint with the orbit's amplitudes (used at requested values and bifurcations,
    and along the branch with options.sample_branch). ``guess``: z0 is a guess (e.g. the
    linear steady state) rather than an orbit; the start is then found by Newton with the
    flow at every iterate (:meth:`_Continuer.land`). RuntimeError if the start does not
    converge."""
    opts = options or ContinuationOptions()
    req = np.unique(np.asarray(requested, float))
    lo, hi = float(req[0]), float(req[-1])
    if family.name == "speed_rpm":
        p_scale = opts.parameter_scale or 1.0
    else:
        p_scale = opts.parameter_scale or max(abs(p0) * 1e-2, 1e-3)
    samp = sample or (lambda z, p, got=None: None)   # type: ignore[return-value]
    c = _Continuer(family, np.asarray(z0, float), float(p0), scale, p_scale, opts,
                   inactive, samp)
    n = c.n
    e_p = np.zeros(n + 1)
    e_p[-1] = 1.0
    sgn = 1.0 if direction >= 0 else -1.0
    # the start: corrected at fixed p0 from z0, by Newton with fresh flows from a guess,
    # else (z0 an orbit already) by the chord corrector with a fresh Jacobian
    start_req = bool(np.any(req == p0))
    if guess:
        res = c.land(c.y0)
    else:
        first_flow = flow(family, np.asarray(z0, float), float(p0), scale, p_scale, opts,
                          inactive)
        res = c.correct(c.y0, e_p, c.jacobian(first_flow), sampled=start_req)
    if res is None:
        raise RuntimeError(f"continuation: the start at {family.name} = {p0:g} did not "
                           "converge")
    cur = c.point(res, sgn * e_p, 0.0, start_req)
    stale = 0                      # points since the last refreshed monodromy
    branch: list[tuple[_Point, bool]] = [(cur, cur.requested)]
    bifs: list[tuple[BifurcationKind, _Point, tuple[float, float]]] = []
    ds = opts.ds
    done_req: set[tuple[int, float]] = set()
    complete = False

    def p_of(pt: _Point) -> float:
        return c.unscale(pt.y)[1]

    given_up: set[float] = set()   # requested values without an orbit (see hop)
    missed: dict[float, int] = {}  # failed landings per requested value

    def crossing_target(p_a: float, p_b: float) -> float | None:
        """The first requested value strictly beyond p_a up to p_b, in travel order."""
        if p_b > p_a:
            sel = req[(req > p_a + 1e-12) & (req <= p_b)]
        else:
            sel = req[(req < p_a - 1e-12) & (req >= p_b)][::-1]
        sel = [float(v) for v in sel if float(v) not in given_up]
        return sel[0] if sel else None

    def hop(pt: _Point) -> tuple[_Corrected, bool] | None:
        """Past a switch of a piecewise-smooth map (a co-simulation's discrete choices),
        where the orbit jumps by the map's jump and arclength steps do not land: Newton at
        fixed p a little further on in the direction of travel (a requested value within
        8 locate_tol first), from the last orbit. (orbit, whether p is a requested value),
        or None for a smooth map or when no such hop lands."""
        if not c.piecewise:
            return None
        p_pt = p_of(pt)
        way = 1.0 if pt.tangent[-1] >= 0 else -1.0
        near = crossing_target(p_pt, p_pt + way * 8 * opts.locate_tol)
        tries = [(near, True)] if near is not None else []
        tries += [(p_pt + way * k * opts.locate_tol, False) for k in (1, 2, 4, 8)]
        for p_to, requested_value in tries:
            y = pt.y.copy()
            y[-1] = p_to / c.w[-1]
            got = c.land(y)
            if got is not None:
                return got, requested_value
            if requested_value:
                # no orbit of the discrete map there (it lies in the gap a switch leaves
                # between the orbits of its two sides): left out, not tried again
                given_up.add(p_to)
        return None

    margin = max(opts.range_margin * (hi - lo), 1e-12)
    seen_lo = p_of(cur) <= lo + 1e-12
    seen_hi = p_of(cur) >= hi - 1e-12
    failures = 0                   # corrector failures since the last point
    while len(branch) < opts.max_points:
        A = cur.jac
        y_pred = cur.y + ds * cur.tangent
        p_a, p_pred = p_of(cur), float((y_pred * c.w)[-1])
        # land on a requested value within reach of a grown step
        target = crossing_target(p_a, p_a + opts.grow * (p_pred - p_a))
        steep = abs(cur.tangent[-1]) > 0.2
        if target is not None and steep:
            # land on the requested value: predictor to p = target, correction at fixed p
            frac = (target - p_a) / (p_pred - p_a)
            y_pred = _extrapolate([q for q, _ in branch], cur, target / c.w[-1])
            if y_pred is None:
                y_pred = cur.y + frac * ds * cur.tangent
                y_pred[-1] = target / c.w[-1]
            # the monodromy is refreshed (a variational flow at the orbit) every
            # refresh_every points, and at every point where the last multipliers come
            # within refresh_margin of the unit circle or the last correction was slow
            fresh = (stale + 1 >= opts.refresh_every or cur.iterations >= opts.fast_iterations
                     or float(np.max(np.abs(cur.mult))) > 1.0 - opts.refresh_margin)
            res = (c.land(y_pred) if fresh else
                   c.correct(y_pred, e_p, A, fresh=False, sampled=True))
            is_req = True
        else:
            res = c.correct(y_pred, cur.tangent, A, sampled=opts.sample_branch)
            is_req = False
        if res is None:
            ds *= 0.5
            failures += 1
            if is_req and c.piecewise and target is not None:
                # a piecewise-smooth map: a requested value whose landing keeps failing
                # while the branch approaches it lies in a switch's gap
                missed[target] = missed.get(target, 0) + 1
                if missed[target] >= HOP_AFTER:
                    given_up.add(target)
            hopped = hop(cur) if failures >= HOP_AFTER or ds < opts.ds_min else None
            if hopped is None:
                if ds < opts.ds_min:
                    break
                continue
            res, is_req = hopped
            ds = opts.ds
        failures = 0
        y_new, it = res.y, res.iterations
        secant = y_new - cur.y
        step_len = float(np.linalg.norm(secant))
        if step_len == 0.0:
            break
        # the new tangent is oriented along the secant (the direction of travel), not the
        # previous tangent, which a large step past a sharp resonance can turn by > 90 deg
        new = c.point(res, secant / step_len, cur.s + step_len, is_req, cur)
        stale = 0 if new.fresh else stale + 1
        # requested values crossed without landing on them (near folds): correct there
        p_new = p_of(new)
        extra: list[_Point] = []
        while True:
            tgt = crossing_target(p_a if not extra else p_of(extra[-1]), p_new)
            if tgt is None or (is_req and tgt == p_new):
                break
            base = extra[-1] if extra else cur
            frac = (tgt - p_of(base)) / (p_new - p_of(base))
            y_guess = base.y + frac * (new.y - base.y)
            y_guess[-1] = tgt / c.w[-1]
            r2 = c.correct(y_guess, e_p, base.jac, sampled=True)
            if r2 is None:
                break
            extra.append(c.point(r2, base.tangent,
                                 base.s + float(np.linalg.norm(r2.y - base.y)), True))
        for pt in extra:
            branch.append((pt, True))
        # test functions between cur and new
        if (cur.tangent[-1] > 0) != (new.tangent[-1] > 0):
            pt, br = _locate(c, cur, new, lambda q: float(q.tangent[-1]),
                             opts.locate_tol)
            bifs.append(("fold", pt, br))
        elif (cur.bp_test > 0) != (new.bp_test > 0):
            # a real multiplier crosses +1 while p goes on: a branch point (e.g. the
            # symmetry-breaking pitchfork of a half-wave symmetric orbit)
            pt, br = _locate(c, cur, new, lambda q: q.bp_test, opts.locate_tol)
            bifs.append(("branch-point", pt, br))
        if (cur.pd_test > 0) != (new.pd_test > 0):
            pt, br = _locate(c, cur, new, lambda q: q.pd_test, opts.locate_tol)
            bifs.append(("period-doubling", pt, br))
        branch.append((new, is_req))
        cur = new
        if it <= opts.fast_iterations:
            ds = min(ds * opts.grow, opts.ds_max)
        elif it >= opts.slow_iterations:
            ds = max(ds * opts.shrink, opts.ds_min)
        p_cur = p_of(cur)
        seen_lo |= p_cur <= lo + 1e-12
        seen_hi |= p_cur >= hi - 1e-12
        moving_up = cur.tangent[-1] > 0
        if (p_cur >= hi - 1e-12 and moving_up and sgn > 0) or \
                (p_cur <= lo + 1e-12 and not moving_up and sgn < 0):
            complete = seen_lo and seen_hi
            break
        # beyond the requested range in the direction of travel: the branch may still turn
        # back (the far fold of an S-curve), so it is followed up to range_margin out
        if p_cur > hi + margin and moving_up or p_cur < lo - margin and not moving_up:
            complete = seen_lo and seen_hi
            break
    branch.sort(key=lambda q: q[0].s)
    out_branch: list[BranchPoint] = []
    points: list[BranchPoint] = []
    for pt, is_req in branch:
        p = p_of(pt)
        inside = lo - 1e-12 <= p <= hi + 1e-12
        bp = c.branch_point(pt, is_req or (opts.sample_branch and inside))
        if is_req:
            bp = replace(bp, parameter=float(req[np.argmin(np.abs(req - p))]))
            key = (len(points), bp.parameter)
            done_req.add(key)
            points.append(bp)
        out_branch.append(bp)
    bif_out = [Bifurcation(kind, c.unscale(pt.y)[1], c.branch_point(pt, True), br)
               for kind, pt, br in bifs]
    return ContinuationResult(family.name, req, points, out_branch, bif_out,
                              family.total_evaluations(), complete)


# -- FRCs ------------------------------------------------------------------------------

def _sampler(family: Family, speed_rpm: float, cvt_ratio: float | None, name: str,
             samples: int, params: Mapping[str, float] | None
             ) -> Callable[[np.ndarray, float], BranchPoint]:
    def sample(z: np.ndarray, p: float,
               got: OrbitRecord | None = None) -> BranchPoint:
        record = got if got is not None else family.at(p).orbit(z, samples)[1]
        amp, max_abs, tmd = _amplitudes(family.states, record, cvt_ratio is not None)
        speed = p if name == "speed_rpm" else speed_rpm
        ratio = cvt_ratio
        if name == "cvt_ratio":
            ratio = p
        elif name == "inertance_kg":
            ratio = relations.ratio_for_inertance(p, params)
        return BranchPoint(p, speed, ratio, {}, amp, max_abs, tmd, np.zeros(0), False,
                           False, 0.0, 0.0, 0)
    return sample


def _frc_scale(states: Sequence[str], scale: np.ndarray, speeds: np.ndarray,
               cvt_ratio: float | None, params: Mapping[str, float]) -> np.ndarray:
    """Scales of the core states over an FRC: the largest linear steady-state amplitudes
    over the requested speeds (at the resonance), so that the scaled orbit is at most ~1
    along the whole curve and the steep resonance flank does not look like a fold."""
    out = scale.copy()
    grid = np.linspace(float(speeds.min()), float(speeds.max()), 51)
    for s in grid:
        lin = relations.linear_steady_state(float(s), cvt_ratio, params)
        for name, value in linear_scales(float(s), lin).items():
            if name in states and value > 0:
                i = states.index(name)
                out[i] = max(out[i], value)
    return out


def continue_frc(speeds_rpm: Sequence[float], cvt_ratio: float | None,
                 params: Mapping[str, float] | None = None, *,
                 identifier: str | None = None, path: PathName = "coupled",
                 options: ContinuationOptions | None = None,
                 cosim: CosimOptions | None = None,
                 instance: fmus.Instance | None = None,
                 inactive_states: Sequence[str] = ()) -> ContinuationResult:
    """The FRC as one continued branch in the servo speed: the orbit at the lowest speed
    (steady_state's shooting from the linear steady state), continued in arclength up to
    the highest speed, through folds; the orbits at the requested ``speeds_rpm`` (several
    where orbits coexist), their Floquet multipliers and stability, and the located folds
    and period doublings. Arguments as for frc.frc_points; inactive_states: states whose
    monodromy columns vanish (not perturbed by the forward-difference flow)."""
    from .frc import validate_ratios, validate_speeds

    speeds = validate_speeds(speeds_rpm)
    if cvt_ratio is not None:
        validate_ratios([cvt_ratio], params)
    return continue_parameter("speed_rpm", speeds, float(np.min(speeds)), cvt_ratio,
                              params, identifier=identifier, path=path, options=options,
                              cosim=cosim, instance=instance,
                              inactive_states=inactive_states)


def continue_parameter(name: str, values: Sequence[float], speed_rpm: float,
                       cvt_ratio: float | None, params: Mapping[str, float] | None = None,
                       *, identifier: str | None = None, path: PathName = "coupled",
                       options: ContinuationOptions | None = None,
                       cosim: CosimOptions | None = None,
                       instance: fmus.Instance | None = None,
                       inactive_states: Sequence[str] = ()) -> ContinuationResult:
    """Continue the orbit in the parameter ``name`` (speed_rpm, cvt_ratio, inertance_kg or
    an FMU parameter such as tmd_spring_hardening) over ``values`` (requested values),
    starting at the lowest value with steady_state's shooting; the other settings are
    speed_rpm [rpm], cvt_ratio and params. ValueError / KeyError naming a bad field."""
    opts = options or ContinuationOptions()
    vals = np.unique(np.asarray(list(values), float))
    if vals.size == 0 or not np.all(np.isfinite(vals)):
        raise ValueError("values: give at least one finite parameter value")
    p0 = float(vals[0])
    if name in ("cvt_ratio", "inertance_kg") and cvt_ratio is None:
        raise ValueError(f"parameter = {name!r} needs a TMD (cvt_ratio not None)")
    speed0 = p0 if name == "speed_rpm" else float(speed_rpm)
    ratio0 = cvt_ratio
    if name == "cvt_ratio":
        ratio0 = p0
    elif name == "inertance_kg":
        ratio0 = relations.ratio_for_inertance(p0, params)
    start_params = dict(params or {})
    if name not in ("speed_rpm", "cvt_ratio", "inertance_kg"):
        start_params[name] = p0
    paired = path == "cosim" and cvt_ratio is not None
    ident = "CoupledRig" if paired else (
        ("MainStructure" if cvt_ratio is None and identifier is None else identifier)
        or "CoupledRig")
    # one FMU instance for the start and the branch (unless the caller gives one)
    own = None if paired or instance is not None else fmus.Instance(ident)
    inst = instance if own is None else own
    try:
        pool, p_all = _parameters(ident, ratio0, params)
        validate_point(speed0, ratio0, p_all)
        if paired:
            fam = cosim_family(name, speed0, float(ratio0), pool, cosim or CosimOptions())
        else:
            fam = fmu_family(name, ident, speed0,
                             cvt_ratio if name != "cvt_ratio" else ratio0, pool, inst,
                             params, owns_instance=own is not None)
    except BaseException:
        if own is not None:
            own.free()             # (fmu_family frees an instance it owns; idempotent)
        raise
    try:
        guess, scale = _start(fam.at(p0), ident, speed0, ratio0, p_all, None, True)
        if name == "speed_rpm":
            scale = _frc_scale(fam.states, scale, vals, ratio0, p_all)
        inactive = np.array([s in inactive_states for s in fam.states])
        sample = _sampler(fam, speed0, cvt_ratio, name, opts.samples_per_period, params)
        kw = dict(options=opts, inactive=inactive if inactive.any() else None,
                  sample=sample)
        extra = 0
        try:
            # the start by Newton with the flow from the describing-function linear
            # steady state (FMU families: a few flows)
            if paired:
                raise RuntimeError("the co-simulated pair starts from steady_state")
            res = continue_branch(fam, guess, p0, vals, scale, guess=True, **kw)
        except RuntimeError:
            # steady_state's shooting (with its time-stepping fallback), then the branch
            st = steady_state(speed0, ratio0, start_params, identifier=identifier,
                              path=path, options=SteadyStateOptions(rtol=1e-8),
                              cosim=cosim, instance=None if paired else inst,
                              inactive_states=inactive_states)
            z0 = np.array([st.initial_state[s] for s in fam.states])
            res = continue_branch(fam, z0, p0, vals, scale, **kw)
            extra = int(st.periods)
        res.evaluations += extra
        res.inertance_kg, res.damping_Ns_m = _tmd_setting(fam, name, ident, p_all,
                                                          cvt_ratio, ratio0)
    finally:
        fam.free()
    return res


def _tmd_setting(fam: Family, name: str, ident: str, params: Mapping[str, float],
                 cvt_ratio: float | None, ratio0: float | None) -> tuple[float, float]:
    """(inertance, damping) the model applies at the start's setting: the FMU's outputs
    (constant along a speed family; else at the start's CVT ratio); nan without TMD."""
    if cvt_ratio is None or ratio0 is None:
        return math.nan, math.nan
    pm = fam.current()
    if name == "speed_rpm" and pm is not None:
        return pm.tmd_setting()
    model = "TMDCVT" if isinstance(pm, CosimPeriodMap) else ident
    tmd = {k: v for k, v in params.items() if k in fmus.info(model).variables}
    return fmu_tmd_setting(model, tmd, float(ratio0))
