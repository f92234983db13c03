"""Co-simulation master: MainStructure + TMDCVT coupled through fmpy's FMU2Slave.

Connections (paper eqs 12-13 split at the TMD's attachment point):

    MainStructure.a              -> TMDCVT.base_acceleration   (m/s^2)
    TMDCVT.relative_force        -> MainStructure.tmd_force    (N)
    cvt_ratio (constant or r(t)) -> TMDCVT.cvt_ratio           (1)

Communication points are t0 + n h (integer n, never accumulated). Both connections have
direct feed-through, so the pair is an algebraic loop; both outputs are affine in the inputs,
and at the initialisation exchange and at every communication point the loop is solved in
closed form with the feed-through gains read from the FMUs' directional derivatives (the
"loop solve"): the coupling values are consistent at every point of every scheme.

Inside a macro step (options: JacobiOptions, GaussSeidelOptions, IterativeOptions):

``jacobi``
    both FMUs step in parallel; each input follows the polynomial of order ``extrapolation``
    through the last consistent values (fmi2SetRealInputDerivatives).
``gauss_seidel``
    MainStructure steps first on the extrapolated force; TMDCVT then steps with
    base_acceleration interpolated through MainStructure's end point.
``iterative``
    the step is repeated from saved FMU states with inputs interpolating the end-point guess,
    the end point is loop-solved again, until it moves by less than ``tol`` (|dF| + M |da|, N).

Friction reversals (``refine``): where the TMD's relative velocity changes sign over a step
(the dry-friction force jumps there), the step is rolled back and redone as ``refine``
sub-steps, and the input history restarts after it (``restart_at_reversal``).

Momentum transfer (``momentum_transfer``): a ratio schedule is sampled at the communication
points and held over each step. When the inertance changes, TMDCVT keeps (m + I) u'; the
master applies the reaction -m du' to the structure as a force over the next step, so the
total momentum (M + m) x' + m u' is conserved as in CoupledRig.

Method, defaults and measured accuracy: docs/cosimulation.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from ctypes import (
    POINTER,
    Structure,
    addressof,
    byref,
    c_double,
    c_int,
    c_long,
    c_uint,
    c_void_p,
    cast,
    pointer,
)
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from . import cosim_kernel, fmus, relations

Schedule = float | Callable[[float], float]

STATE_KEYS = ("x", "v", "relative_displacement", "relative_velocity")
OUTPUT_KEYS = ("time", "x", "v", "a", "relative_displacement", "relative_velocity",
               "relative_force", "cvt_ratio")
DEFAULT_SCHEME = "iterative"
# macro step [s] per scheme: steady-state amplitudes within 0.5 % of CoupledRig for the six
# paper settings over 150-250 rpm (docs/cosimulation.md, benchmarks/cosim_convergence.py)
DEFAULT_STEP = {"jacobi": 3e-3, "gauss_seidel": 4e-3, "iterative": 5e-3}
DEFAULT_H = DEFAULT_STEP[DEFAULT_SCHEME]


class CouplingError(RuntimeError):
    """An FMU call failed or the coupling iteration did not converge."""


# -- options -------------------------------------------------------------------------------
def _check_step(h: float) -> float:
    h = float(h)
    if not math.isfinite(h) or h <= 0.0:
        raise ValueError(f"h = {h} s: the communication step must be finite and > 0")
    return h


def _check_integer(name: str, value: Any, ok: Callable[[int], bool], rule: str) -> int:
    try:
        i = int(value)
    except (TypeError, ValueError):
        i = None
    if i is None or i != value or not ok(i):
        raise ValueError(f"{name} = {value}: {rule}")
    return i


@dataclass(frozen=True, kw_only=True)
class SchemeOptions:
    """Options every scheme has.

    h: communication (macro) step [s].
    extrapolation: polynomial order (0, 1, 2) of the inputs inside a step.
    refine: sub-steps of a step containing a friction reversal (1 = no refinement).
    restart_at_reversal: restart the input history after a friction reversal.
    momentum_transfer: apply the reaction of a TMD momentum jump (ratio change) to the
    structure."""

    scheme: ClassVar[str]
    h: float
    extrapolation: int = 2
    refine: int = 8
    restart_at_reversal: bool = True
    momentum_transfer: bool = True

    def __post_init__(self) -> None:
        self._set("h", _check_step(self.h))
        self._set("extrapolation", _check_integer("extrapolation", self.extrapolation,
                                                  lambda p: p in (0, 1, 2), "must be 0, 1 or 2"))
        self._set("refine", _check_integer("refine", self.refine, lambda m: m >= 1,
                                           "must be an integer >= 1"))
        self._set("restart_at_reversal", bool(self.restart_at_reversal))
        self._set("momentum_transfer", bool(self.momentum_transfer))

    def _set(self, name: str, value: object) -> None:
        object.__setattr__(self, name, value)  # frozen: normalised once, here


@dataclass(frozen=True, kw_only=True)
class JacobiOptions(SchemeOptions):
    """Jacobi: both FMUs step in parallel on extrapolated inputs."""

    scheme: ClassVar[str] = "jacobi"
    h: float = DEFAULT_STEP["jacobi"]


@dataclass(frozen=True, kw_only=True)
class GaussSeidelOptions(SchemeOptions):
    """Gauss-Seidel: MainStructure first, TMDCVT on the interpolated acceleration."""

    scheme: ClassVar[str] = "gauss_seidel"
    h: float = DEFAULT_STEP["gauss_seidel"]


@dataclass(frozen=True, kw_only=True)
class IterativeOptions(SchemeOptions):
    """Waveform iteration of each macro step from saved FMU states.

    tol: end-point tolerance [N] on |dF| + M |da|.
    max_iter: passes per step before giving up (counted in CoSimStats.not_converged).
    relaxation: under-relaxation factor in (0, 1] of the end-point update."""

    scheme: ClassVar[str] = "iterative"
    h: float = DEFAULT_STEP["iterative"]
    tol: float = 1e-2
    max_iter: int = 20
    relaxation: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        tol = float(self.tol)
        if not tol > 0.0:
            raise ValueError(f"tol = {tol}: must be > 0")
        self._set("tol", tol)
        self._set("max_iter", _check_integer("max_iter", self.max_iter, lambda n: n >= 1,
                                             "must be >= 1"))
        relaxation = float(self.relaxation)
        if not 0.0 < relaxation <= 1.0:
            raise ValueError(f"relaxation = {relaxation}: must be in (0, 1]")
        self._set("relaxation", relaxation)


SCHEMES: dict[str, type[SchemeOptions]] = {
    "jacobi": JacobiOptions, "gauss_seidel": GaussSeidelOptions, "iterative": IterativeOptions}


def scheme_options(scheme: str | None = None, **overrides: Any) -> SchemeOptions:
    """The options of ``scheme`` (None: DEFAULT_SCHEME) with the given fields changed;
    ``h=None`` keeps the scheme's DEFAULT_STEP."""
    name = DEFAULT_SCHEME if scheme is None else scheme
    cls = SCHEMES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise ValueError(f"scheme = {scheme!r}: unknown; known: {', '.join(SCHEMES)}")
    if "h" in overrides and overrides["h"] is None:
        del overrides["h"]
    known = [f.name for f in fields(cls)]
    unknown = set(overrides) - set(known)
    if unknown:
        raise KeyError(f"scheme_options: unknown option(s) {sorted(unknown)} for {name}; "
                       f"known: {known}")
    return cls(**overrides)


def _resolve_options(options: SchemeOptions | str | None) -> SchemeOptions:
    if options is None or isinstance(options, str):
        return scheme_options(options)
    if type(options) not in SCHEMES.values():
        raise TypeError(f"options = {options!r}: expected a scheme name or one of "
                        f"{', '.join(c.__name__ for c in SCHEMES.values())}")
    return options


# -- FMU access ----------------------------------------------------------------------------
class _StructureOut(Structure):
    """MainStructure outputs read at a communication point (the fmi2GetReal value array)."""

    _fields_ = [("x", c_double), ("v", c_double), ("a", c_double)]


class _TmdOut(Structure):
    """TMDCVT outputs read at a communication point (the fmi2GetReal value array)."""

    _fields_ = [("relative_displacement", c_double), ("relative_velocity", c_double),
                ("relative_force", c_double), ("inertance", c_double),
                ("applied_cvt_ratio", c_double)]


class _RigOut(Structure):
    """CoupledRig outputs recorded by simulate_coupled (the fmi2GetReal value array)."""

    _fields_ = [(name, c_double) for name in (
        "x", "v", "a", "relative_displacement", "relative_velocity", "relative_force",
        "applied_cvt_ratio", "y")]


class _Raw:
    """Raw ctypes access to one FMI 2.0 CS instance: prebuilt value-reference arrays; the
    outputs are read into ``out``, a Structure whose fields are the output variables."""

    def __init__(self, inst: fmus.Instance, out_type: type[Structure], inp: str) -> None:
        self.inst = inst
        dll = inst.fmu.dll
        self.c = inst.fmu.component
        self.do_step = dll.fmi2DoStep
        self.set_real = dll.fmi2SetReal
        self.get_real = dll.fmi2GetReal
        self.set_der = dll.fmi2SetRealInputDerivatives
        self.get_state = dll.fmi2GetFMUstate
        self.set_state = dll.fmi2SetFMUstate
        self.free_state = dll.fmi2FreeFMUstate
        self.dd = dll.fmi2GetDirectionalDerivative
        names = [field[0] for field in out_type._fields_]
        self.n_out = len(names)
        self.out_vr = (c_uint * self.n_out)(*[inst.vr(n) for n in names])
        self.out = out_type()
        # the fields are consecutive doubles: the structure is the value array itself
        self.out_ptr = cast(pointer(self.out), POINTER(c_double))
        self.values = (c_double * self.n_out).from_buffer(self.out)
        vin = inst.vr(inp)
        self.in_vr = (c_uint * 1)(vin)
        self.in_val = (c_double * 1)()
        self.der_vr = (c_uint * 2)(vin, vin)
        self.der_order = (c_int * 2)(1, 2)
        self.der_val = (c_double * 2)()
        self.state = c_void_p()
        self.state_ref = byref(self.state)
        self.name = inst.info.md.modelName

    def kernel_view(self) -> cosim_kernel.Fmu:
        """This instance as the native loop sees it: its FMI functions and these buffers."""
        dll = self.inst.fmu.dll
        fn = {name: cast(getattr(dll, f"fmi2{name}"), c_void_p).value
              for name in ("DoStep", "SetReal", "GetReal", "SetRealInputDerivatives",
                           "GetFMUstate", "SetFMUstate")}
        return cosim_kernel.Fmu(
            self.c, fn["DoStep"], fn["SetReal"], fn["GetReal"], fn["SetRealInputDerivatives"],
            fn["GetFMUstate"], fn["SetFMUstate"], addressof(self.out_vr), self.n_out,
            addressof(self.out), self.in_vr[0], addressof(self.in_val), addressof(self.state))

    def check(self, rc: int, what: str) -> None:
        if rc > 1:  # worse than fmi2Warning
            msgs = "; ".join(m for _, _, m in self.inst.messages[-3:])
            raise CouplingError(f"{self.name}: {what} failed (status {rc}): {msgs}")

    # the hot path: one ctypes call each, status checked inline (no extra Python call on OK)
    def read(self) -> None:
        rc = self.get_real(self.c, self.out_vr, self.n_out, self.out_ptr)
        if rc > 1:
            self.check(rc, "fmi2GetReal")

    def set_input(self, value: float) -> None:
        self.in_val[0] = value
        rc = self.set_real(self.c, self.in_vr, 1, self.in_val)
        if rc > 1:
            self.check(rc, "fmi2SetReal")

    def set_derivatives(self, d1: float, d2: float) -> None:
        if d1 == 0.0 and d2 == 0.0:
            return  # setting the input value already cleared them
        dv = self.der_val
        dv[0] = d1
        dv[1] = d2
        rc = self.set_der(self.c, self.der_vr, 2, self.der_order, dv)
        if rc > 1:
            self.check(rc, "fmi2SetRealInputDerivatives")

    def step(self, t: float, h: float) -> None:
        rc = self.do_step(self.c, t, h, 0)
        if rc > 1:
            self.check(rc, f"fmi2DoStep(t={t:.9g}, h={h:g})")

    def save(self) -> None:
        rc = self.get_state(self.c, self.state_ref)
        if rc > 1:
            self.check(rc, "fmi2GetFMUstate")

    def restore(self) -> None:
        rc = self.set_state(self.c, self.state)
        if rc > 1:
            self.check(rc, "fmi2SetFMUstate")

    def gain(self, output: str, inp: str) -> float:
        """Directional derivative d output / d input at the current point (analytic)."""
        u = (c_uint * 1)(self.inst.vr(output))
        k = (c_uint * 1)(self.inst.vr(inp))
        one = (c_double * 1)(1.0)
        res = (c_double * 1)()
        self.check(self.dd(self.c, u, 1, k, 1, one, res), "fmi2GetDirectionalDerivative")
        return float(res[0])

    def free(self) -> None:
        if self.state:
            self.free_state(self.c, byref(self.state))
            self.state = c_void_p()
        self.inst.free()


# -- argument checks -----------------------------------------------------------------------
def _check_params(identifier: str, params: Mapping[str, float] | None,
                  field_name: str) -> dict[str, float]:
    known = fmus.info(identifier).parameters()
    out: dict[str, float] = {}
    for name, value in (params or {}).items():
        if name not in known:
            raise KeyError(f"{field_name}: {identifier} has no parameter {name!r}; known: "
                           f"{', '.join(sorted(known))}")
        if not isinstance(value, bool) and not math.isfinite(float(value)):
            raise ValueError(f"{field_name}[{name!r}] = {value} is not finite")
        out[name] = value
    return out


def _check_speed(speed_rpm: float) -> float:
    s = float(speed_rpm)
    if not math.isfinite(s) or s < 0.0:
        raise ValueError(f"speed_rpm = {speed_rpm}: must be finite and >= 0 (0 = no forcing)")
    return s


def _check_initial_state(initial_state: Mapping[str, float] | None) -> dict[str, float]:
    out = {}
    for k, val in (initial_state or {}).items():
        if k not in STATE_KEYS:
            raise KeyError(f"initial_state: unknown state {k!r}; known: {', '.join(STATE_KEYS)}")
        val = float(val)
        if not math.isfinite(val):
            raise ValueError(f"initial_state[{k!r}] = {val} is not finite")
        out[k] = val
    return out


def _check_record_every(record_every: int) -> int:
    if isinstance(record_every, bool) or int(record_every) != record_every or record_every < 1:
        raise ValueError(f"record_every = {record_every}: must be an integer >= 1")
    return int(record_every)


def _ratio_function(cvt_ratio: Schedule, r_min: float, r_max: float) -> Callable[[float], float]:
    """Validated r(t): a constant must lie in [r_min, r_max]; a schedule is checked per use."""
    if callable(cvt_ratio):
        def r_of_t(t: float) -> float:
            r = float(cvt_ratio(t))
            if not math.isfinite(r) or not r_min - 1e-12 <= r <= r_max + 1e-12:
                raise ValueError(f"cvt_ratio({t:.9g}) = {r} is outside [{r_min}, {r_max}]")
            return r
        return r_of_t
    r = float(cvt_ratio)
    if not math.isfinite(r) or not r_min - 1e-12 <= r <= r_max + 1e-12:
        raise ValueError(f"cvt_ratio = {cvt_ratio} is outside [{r_min}, {r_max}]")
    return lambda t: r


def _grid_count(t_end: float, t_now: float, t0: float, h: float) -> int:
    """Index of the last communication point t0 + n h not after t_end (within 1e-9 h)."""
    if not math.isfinite(t_end) or t_end < t_now - 1e-9 * h:
        raise ValueError(f"t_end = {t_end} s is before the current time {t_now} s")
    return int(math.floor((t_end - t0) / h + 1e-9))


# -- input polynomials ---------------------------------------------------------------------
def _extrapolate(hist: list[float], p: int, h: float) -> tuple[float, float]:
    """Slope and curvature at t_n of the polynomial through the last p + 1 points."""
    if p <= 0:
        return 0.0, 0.0
    v2, v1, v0 = hist
    if p == 1:
        return (v0 - v1) / h, 0.0
    return (3.0 * v0 - 4.0 * v1 + v2) / (2.0 * h), (v0 - 2.0 * v1 + v2) / (h * h)


def _interpolate(hist: list[float], end: float, p: int, h: float) -> tuple[float, float]:
    """Slope and curvature at t_n of the polynomial through (t_{n-1},) t_n and t_{n+1}."""
    v1, v0 = hist[1], hist[2]
    if p <= 1:
        return (end - v0) / h, 0.0
    return (end - v1) / (2.0 * h), (end - 2.0 * v0 + v1) / (h * h)


@dataclass
class CoSimStats:
    """Counters of the last reset: macro steps, FMU steps, loop residuals."""

    macro_steps: int = 0
    fmu_steps: int = 0
    iterations: int = 0  # iterative scheme: total passes over (sub-)steps
    max_iterations: int = 0
    max_step_residual_N: float = 0.0
    not_converged: int = 0
    refined_steps: int = 0
    init_residual_N: float = 0.0
    #: the discrete choices since reset (which steps were refined at a friction reversal,
    #: after which the input history restarted), folded into one number: two runs with the
    #: same value took the same branch of the piecewise-smooth macro-step map
    switching: int = 0


#: switching = (switching * SWITCH_MUL + 2 (n + 1) + restarted) mod 2**64 per switched step n
SWITCH_MUL = 1000003
_MASK64 = (1 << 64) - 1


class CoSimPair:
    """MainStructure and TMDCVT coupled by a fixed-step co-simulation master.

    Parameters
    ----------
    options: a scheme name ("jacobi", "gauss_seidel", "iterative") or its options object
        (``scheme_options(...)``, JacobiOptions, ...); None = ``scheme_options()``.
    structure_params, tmd_params: parameter start values by name (variables.toml).
    native: run the macro steps of a constant ratio in the native loop
        (pyfmu_wrapper.cosim_kernel; bitwise the same results): None = when it is available,
        True = always (RuntimeError naming why it is not), False = never. A ratio schedule
        always runs in Python.
    """

    def __init__(self, options: SchemeOptions | str | None = None, *,
                 structure_params: Mapping[str, float] | None = None,
                 tmd_params: Mapping[str, float] | None = None,
                 native: bool | None = None) -> None:
        self.options = _resolve_options(options)
        self._h = self.options.h
        self.structure_params = _check_params("MainStructure", structure_params,
                                              "structure_params")
        self.tmd_params = _check_params("TMDCVT", tmd_params, "tmd_params")
        tp = fmus.info("TMDCVT").parameters()
        tp.update(self.tmd_params)
        self._m = float(tp["tmd_mass"])
        self._r_min, self._r_max = float(tp["cvt_ratio_min"]), float(tp["cvt_ratio_max"])
        # reversal handling only matters when there is a friction jump (d > 0)
        friction = float(tp["friction_force"]) > 0.0
        self._refine = self.options.refine if friction else 1
        self._restart = self.options.restart_at_reversal and friction
        # without the momentum-consistent ratio change TMDCVT's u' does not jump
        self._momentum_transfer = self.options.momentum_transfer and bool(
            tp["momentum_consistent"])
        self._iterative = isinstance(self.options, IterativeOptions)
        if isinstance(self.options, IterativeOptions):
            self._tol, self._max_iter = self.options.tol, self.options.max_iter
            self._relaxation = self.options.relaxation
        self._s = _Raw(fmus.Instance("MainStructure", "CS"), _StructureOut, "tmd_force")
        self._t = _Raw(fmus.Instance("TMDCVT", "CS"), _TmdOut, "base_acceleration")
        self._ratio_vr = (c_uint * 1)(self._t.inst.vr("cvt_ratio"))
        self._ratio_val = (c_double * 1)()
        self._scheme_step = {"jacobi": self._step_jacobi, "gauss_seidel": self._step_gs,
                             "iterative": self._step_iterative}[self.options.scheme]
        self._ready = False
        self.stats = CoSimStats()
        self._kernel = None if native is False else cosim_kernel.load()
        if native and self._kernel is None:
            raise RuntimeError(f"native co-simulation loop unavailable: "
                               f"{cosim_kernel.unavailable_reason()}")
        if self._kernel is not None:
            self._kfmus = (self._s.kernel_view(), self._t.kernel_view())
            self._loop = self._kernel_loop()
            self._row = c_long()

    @property
    def native(self) -> bool:
        """True when constant-ratio macro steps run in the native loop."""
        return self._kernel is not None

    def _kernel_loop(self) -> cosim_kernel.Loop:
        """The native loop's fixed settings (the per-run ones are set in _native_steps)."""
        o = self.options
        loop = cosim_kernel.Loop()
        loop.scheme = cosim_kernel.SCHEMES[o.scheme]
        loop.p_max, loop.refine, loop.restart = o.extrapolation, self._refine, self._restart
        if isinstance(o, IterativeOptions):
            loop.tol, loop.max_iter, loop.relaxation = o.tol, o.max_iter, o.relaxation
        si = [f[0] for f in _StructureOut._fields_]
        ti = [f[0] for f in _TmdOut._fields_]
        loop.s_a, loop.s_x, loop.s_v = si.index("a"), si.index("x"), si.index("v")
        loop.t_F, loop.t_w = ti.index("relative_force"), ti.index("relative_velocity")
        loop.t_u, loop.t_ratio = ti.index("relative_displacement"), ti.index("applied_cvt_ratio")
        return loop

    @property
    def scheme(self) -> str:
        """The coupling scheme's name."""
        return self.options.scheme

    @property
    def h(self) -> float:
        """Communication (macro) step [s]."""
        return self._h

    def set_step(self, h: float) -> None:
        """Change the macro step [s] (ValueError naming h if it is not > 0); it applies from
        the next :meth:`reset`, which ``run`` then requires."""
        self._h = _check_step(h)
        self._ready = False

    # -- set-up ----------------------------------------------------------------------
    def reset(self, speed_rpm: float, cvt_ratio: Schedule,
              initial_state: Mapping[str, float] | None = None, *, t0: float = 0.0) -> None:
        """fmi2Reset both FMUs, set parameters, initial state and ratio, initialise at t0 [s],
        and solve the coupling loop at t0 (initialisation exchange)."""
        speed = _check_speed(speed_rpm)
        init = _check_initial_state(initial_state)
        self._r = _ratio_function(cvt_ratio, self._r_min, self._r_max)
        self._constant_ratio = not callable(cvt_ratio)
        t0 = float(t0)
        if not math.isfinite(t0):
            raise ValueError(f"t0 = {t0} s is not finite")
        s, t = self._s, self._t
        for raw in (s, t):
            raw.inst.reset()
        sp = dict(self.structure_params, speed_rpm=speed)
        sp.update({k: init[k] for k in ("x", "v") if k in init})
        tp = dict(self.tmd_params)
        tp.update({k: init[k] for k in ("relative_displacement", "relative_velocity")
                   if k in init})
        r0 = self._r(t0)
        tp["cvt_ratio"] = r0
        s.inst.initialize(sp, start_time=t0)
        t.inst.initialize(tp, start_time=t0)
        self._t0, self._n, self._r_now = t0, 0, r0
        self._M = 1.0 / s.gain("a", "tmd_force")
        self._Js = 1.0 / self._M
        self._Jt = t.gain("relative_force", "base_acceleration")
        self.stats = CoSimStats()
        a, F = self._initialisation_exchange()
        self._a, self._F = a, F
        self._ha = [a, a, a]
        self._hF = [F, F, F]
        self._nhist = 0  # number of past points beyond the current one
        self._I_now = t.out.inertance
        self._w = t.out.relative_velocity
        self._pending_jump_I: tuple[float, float] | None = None
        self._first_run = True
        self._ready = True

    def _initialisation_exchange(self) -> tuple[float, float]:
        """Newton on the loop at t0 from zero inputs (exact in one step, checked by
        read-back); the consistent (a, F) are set as inputs and returned."""
        s, t = self._s, self._t
        a_in, F_in = 0.0, 0.0
        s.set_input(F_in)  # tmd_force = 0
        t.set_input(a_in)  # base_acceleration = 0
        for _ in range(5):
            s.read()
            t.read()
            a, F = self._loop_solve(s.out.a, t.out.relative_force, a_in, F_in)
            res = abs(F - F_in) + self._M * abs(a - a_in)
            s.set_input(F)
            t.set_input(a)
            a_in, F_in = a, F
            if res <= 1e-9 * (1.0 + abs(F)):
                break
        s.read()
        t.read()
        self.stats.init_residual_N = (abs(t.out.relative_force - F_in)
                                      + self._M * abs(s.out.a - a_in))
        return a_in, F_in

    def _loop_solve(self, a_s: float, F_t: float, a_in: float, F_in: float) -> tuple[float, float]:
        """Consistent (a, F) from outputs a_s(F_in), F_t(a_in) and the feed-through gains."""
        Js, Jt = self._Js, self._Jt
        a = (a_s + Js * (F_t - Jt * a_in - F_in)) / (1.0 - Js * Jt)
        return a, F_t + Jt * (a - a_in)

    @property
    def time(self) -> float:
        """Current communication point t0 + n h [s]."""
        return self._t0 + self._n * self._h

    def coupling_residual(self) -> dict[str, float]:
        """Coupling equations at the current communication point, read back from the FMUs:
        tmd_force - relative_force [N] and base_acceleration - a [m/s^2]."""
        self._require()
        s, t = self._s, self._t
        s.read()
        t.read()
        return {"force_N": s.in_val[0] - t.out.relative_force,
                "acceleration_m_s2": t.in_val[0] - s.out.a}

    def _require(self) -> None:
        if not self._ready:
            raise RuntimeError("CoSimPair.reset(...) must be called before run()")

    # -- stepping --------------------------------------------------------------------
    def run(self, t_end: float, record_every: int = 1) -> dict[str, np.ndarray]:
        """Advance to the last communication point t0 + n h not after t_end [s] and return the
        recorded points (every ``record_every``-th grid point n, counted from reset; the start
        point is included on the first run after reset) as arrays keyed ``OUTPUT_KEYS``."""
        self._require()
        record_every = _check_record_every(record_every)
        n_start = self._n
        n_end = _grid_count(float(t_end), self.time, self._t0, self._h)
        first = n_start if self._first_run else n_start + 1
        first_rec = -(-first // record_every) * record_every
        n_rec = max(0, (n_end - first_rec) // record_every + 1) if n_end >= first_rec else 0
        rec = np.empty((n_rec, len(OUTPUT_KEYS)))
        k = 0
        if self._first_run:
            if n_start % record_every == 0 and n_rec:
                self._record(rec, k)
                k += 1
            self._first_run = False
        k = self._macro_steps(n_start, n_end, record_every, rec, k)
        self.stats.macro_steps += n_end - n_start
        return {key: rec[:k, i].copy() for i, key in enumerate(OUTPUT_KEYS)}

    def _macro_steps(self, n_start: int, n_end: int, record_every: int, rec: np.ndarray,
                     k: int) -> int:
        """Macro steps from t0 + n_start h to t0 + n_end h, each: the scheme's step (redone
        in sub-steps at a friction reversal), the ratio of the new point, the input history;
        every ``record_every``-th point goes into rec from row k. Returns the next row."""
        if (self._kernel is not None and self._constant_ratio
                and self._pending_jump_I is None):
            return self._native_steps(n_start, n_end, record_every, rec, k)
        h, t0 = self._h, self._t0
        s, t = self._s, self._t
        ha, hF = self._ha, self._hF
        const, restart = self._constant_ratio, self._restart
        refine = self._refine > 1
        save = refine and not self._iterative  # the iterative step saves the same point itself
        p_max = self.options.extrapolation
        for n in range(n_start, n_end):
            f_extra = 0.0
            if self._pending_jump_I is not None:
                f_extra = self._jump_force(*self._pending_jump_I)
                self._pending_jump_I = None
            w_n = self._w
            if save:
                s.save()
                t.save()
            a, F = self._advance(t0 + n * h, h, ha, hF, min(p_max, self._nhist), f_extra)
            refined = refine and w_n * t.out.relative_velocity <= 0.0
            if refined:
                a, F = self._refined_step(n, f_extra)
            self._n = n + 1
            if not const and self._set_ratio(self._r(t0 + (n + 1) * h)):
                s.read()
                a, F = self._loop_solve(s.out.a, t.out.relative_force, t.in_val[0], s.in_val[0])
                s.set_input(F)
                t.set_input(a)
            self._a, self._F = a, F
            ha[0], ha[1], ha[2] = ha[1], ha[2], a
            hF[0], hF[1], hF[2] = hF[1], hF[2], F
            w = t.out.relative_velocity
            restarted = restart and w * self._w <= 0.0
            if restarted:
                self._nhist = 0  # friction jump: polynomials through it would ring
            else:
                self._nhist = min(self._nhist + 1, 2)
            if refined or restarted:
                st = self.stats
                st.switching = (st.switching * SWITCH_MUL + 2 * (n + 1) + int(restarted)) \
                    & _MASK64
            self._w = w
            if (n + 1) % record_every == 0:
                self._record(rec, k, fresh=True)
                k += 1
        return k

    def _native_steps(self, n_start: int, n_end: int, record_every: int, rec: np.ndarray,
                      k: int) -> int:
        """:meth:`_macro_steps` in the native loop (constant ratio, no pending jump)."""
        loop = self._loop
        loop.t0, loop.h, loop.Js, loop.Jt, loop.M = self._t0, self._h, self._Js, self._Jt, self._M
        loop.n, loop.nhist, loop.w, loop.a, loop.F = n_start, self._nhist, self._w, self._a, self._F
        loop.ha[:] = self._ha
        loop.hF[:] = self._hF
        loop.fmu_steps = loop.refined_steps = loop.iterations = loop.not_converged = 0
        loop.max_iterations, loop.max_step_residual = 0, 0.0
        loop.switching = self.stats.switching
        self._row.value = k
        assert rec.flags.c_contiguous and rec.dtype == np.float64
        rc = self._kernel.cosim_run(byref(self._kfmus[0]), byref(self._kfmus[1]), byref(loop),
                                    n_start, n_end, record_every, rec.ctypes.data,
                                    byref(self._row))
        self._n, self._nhist, self._w = loop.n, loop.nhist, loop.w
        self._a, self._F = loop.a, loop.F
        self._ha[:] = loop.ha
        self._hF[:] = loop.hF
        st = self.stats
        st.fmu_steps += loop.fmu_steps
        st.refined_steps += loop.refined_steps
        st.iterations += loop.iterations
        st.max_iterations = max(st.max_iterations, loop.max_iterations)
        st.not_converged += loop.not_converged
        st.max_step_residual_N = max(st.max_step_residual_N, loop.max_step_residual)
        st.switching = loop.switching
        if rc == 1:
            raw = (self._s, self._t)[loop.err_fmu]
            what = cosim_kernel.CALLS.get(loop.err_call, "FMI call")
            if loop.err_call == 1:
                what += f"(t={loop.err_t:.9g}, h={loop.err_h:g})"
            raw.check(loop.err_status, what)
        if rc != 0:
            raise CouplingError(f"native co-simulation loop: bad arguments (status {rc})")
        return self._row.value

    def _refined_step(self, n: int, f_extra: float) -> tuple[float, float]:
        """A relative-velocity reversal inside step n: the friction force jumps by
        2 d m/(m + I), which no input polynomial resolves. Roll back to the saved states and
        redo the step as ``refine`` sub-steps on the grid t0 + (n refine + j) h/refine
        (integers, never accumulated). Returns the consistent (a, F) at its end."""
        s, t = self._s, self._t
        s.restore()
        t.restore()
        m, t0 = self._refine, self._t0
        hs = self._h / m
        sa, sF = [self._ha[2]] * 3, [self._hF[2]] * 3
        for j in range(m):
            a, F = self._advance(t0 + (n * m + j) * hs, hs, sa, sF, min(1, j), f_extra)
            sa[1], sa[2] = sa[2], a
            sF[1], sF[2] = sF[2], F
        self.stats.refined_steps += 1
        return a, F

    def _set_ratio(self, r: float) -> bool:
        """Set cvt_ratio at the current point (outputs re-read); True if the inertance
        changed, which makes TMDCVT's next step jump u' (momentum-consistent)."""
        if r == self._r_now:
            return False
        t = self._t
        self._ratio_val[0] = r
        t.check(t.set_real(t.c, self._ratio_vr, 1, self._ratio_val), "fmi2SetReal(cvt_ratio)")
        self._r_now = r
        I_old = self._I_now
        t.read()
        self._I_now = t.out.inertance
        if self._I_now == I_old:
            return True
        self._Jt = t.gain("relative_force", "base_acceleration")
        if self._momentum_transfer:
            self._pending_jump_I = (I_old, self._I_now)
        return True

    def _jump_force(self, I_old: float, I_new: float) -> float:
        """Force [N] over the coming step that gives the structure the reaction -m du' of the
        TMD's momentum-consistent velocity jump, with the inertances [kg] TMDCVT reported."""
        m = self._m
        # the jump is linear in u': the factor q = u'_new / u' (u' = 1), then du' = u' (q - 1)
        q = relations.momentum_consistent_velocity(1.0, m, I_old, I_new)
        return -m * (self._w * (q - 1.0)) / self._h

    def _advance(self, tn: float, hs: float, ha: list[float], hF: list[float], p: int,
                 f_extra: float) -> tuple[float, float]:
        """One (sub-)step of the scheme from tn [s] over hs [s], history ha/hF (consistent
        values at tn - 2 hs, tn - hs, tn; p = usable polynomial order), plus the
        momentum-transfer force f_extra [N]; ends with the loop solve at tn + hs and the
        consistent inputs set. Returns (a, F)."""
        s, t = self._s, self._t
        if f_extra != 0.0:
            s.set_input(hF[2] + f_extra)
            t.set_input(ha[2] + self._Js * f_extra)
        self._scheme_step(tn, hs, ha, hF, p)
        s.read()
        t.read()
        a, F = self._loop_solve(s.out.a, t.out.relative_force, t.in_val[0], s.in_val[0])
        s.set_input(F)
        t.set_input(a)
        return a, F

    def _step_jacobi(self, tn: float, hs: float, ha: list[float], hF: list[float],
                     p: int) -> None:
        s, t = self._s, self._t
        s.set_derivatives(*_extrapolate(hF, p, hs))
        t.set_derivatives(*_extrapolate(ha, p, hs))
        s.step(tn, hs)
        t.step(tn, hs)
        self.stats.fmu_steps += 2

    def _step_gs(self, tn: float, hs: float, ha: list[float], hF: list[float], p: int) -> None:
        s, t = self._s, self._t
        d1, d2 = _extrapolate(hF, p, hs)
        s.set_derivatives(d1, d2)
        s.step(tn, hs)
        s.read()
        F_pred = hF[2] + d1 * hs + 0.5 * d2 * hs * hs
        a_end = s.out.a + self._Js * (F_pred - s.in_val[0])  # a at t+h with the predicted F
        t.set_derivatives(*_interpolate(ha, a_end, max(p, 1), hs))
        t.step(tn, hs)
        self.stats.fmu_steps += 2

    def _step_iterative(self, tn: float, hs: float, ha: list[float], hF: list[float],
                        p: int) -> None:
        """Waveform iteration of one step from saved states (see the module docstring)."""
        s, t = self._s, self._t
        s.save()
        t.save()
        da1, da2 = _extrapolate(ha, p, hs)
        dF1, dF2 = _extrapolate(hF, p, hs)
        a_g = ha[2] + da1 * hs + 0.5 * da2 * hs * hs
        F_g = hF[2] + dF1 * hs + 0.5 * dF2 * hs * hs
        pi = max(p, 1)
        M, tol, w = self._M, self._tol, self._relaxation
        a_in, F_in = t.in_val[0], s.in_val[0]
        res = math.inf
        for it in range(1, self._max_iter + 1):
            if it > 1:
                s.restore()
                t.restore()
            s.set_derivatives(*_interpolate(hF, F_g, pi, hs))
            t.set_derivatives(*_interpolate(ha, a_g, pi, hs))
            s.step(tn, hs)
            t.step(tn, hs)
            s.read()
            t.read()
            a, F = self._loop_solve(s.out.a, t.out.relative_force, a_in, F_in)
            res = abs(F - F_g) + M * abs(a - a_g)
            if res <= tol:
                break
            a_g += w * (a - a_g)
            F_g += w * (F - F_g)
        else:
            self.stats.not_converged += 1
        st = self.stats
        st.iterations += it
        if it > st.max_iterations:
            st.max_iterations = it
        st.fmu_steps += 2 * it
        if res > st.max_step_residual_N:
            st.max_step_residual_N = res

    def _record(self, rec: np.ndarray, k: int, fresh: bool = False) -> None:
        """Row k: time, states (read at this point unless fresh) and the loop-solved a, F."""
        s, t = self._s, self._t
        if not fresh:
            s.read()
            t.read()
        so, to = s.out, t.out
        rec[k] = (self.time, so.x, so.v, self._a, to.relative_displacement,
                  to.relative_velocity, self._F, to.applied_cvt_ratio)

    def free(self) -> None:
        """Free both FMU instances (and their saved states); a second call does nothing."""
        if getattr(self, "_freed", False):
            return
        self._freed = True
        for raw in (self._s, self._t):
            raw.free()
        self._ready = False

    def __enter__(self) -> CoSimPair:
        return self

    def __exit__(self, *exc: object) -> None:
        self.free()


def cosimulate(speed_rpm: float, cvt_ratio: Schedule, t_end: float,
               options: SchemeOptions | str | None = None, *,
               initial_state: Mapping[str, float] | None = None,
               structure_params: Mapping[str, float] | None = None,
               tmd_params: Mapping[str, float] | None = None, t0: float = 0.0,
               record_every: int = 1) -> dict[str, np.ndarray]:
    """One co-simulation of the pair from t0 to t_end [s] with ``options`` (a scheme name or
    options object, None = the default scheme); see CoSimPair."""
    with CoSimPair(options, structure_params=structure_params, tmd_params=tmd_params) as pair:
        pair.reset(speed_rpm, cvt_ratio, initial_state, t0=t0)
        return pair.run(t_end, record_every)


def simulate_coupled(speed_rpm: float, cvt_ratio: Schedule, t_end: float, h: float,
                     initial_state: Mapping[str, float] | None = None,
                     params: Mapping[str, float] | None = None, *, t0: float = 0.0,
                     record_every: int = 1) -> dict[str, np.ndarray]:
    """The exact coupled reference: CoupledRig (eqs 12-13 in one FMU) on the same grid
    t0 + n h [s], the ratio sampled and held per step as in the co-simulation. Returns
    ``OUTPUT_KEYS`` plus "y" (absolute TMD displacement [m])."""
    h = _check_step(h)
    speed = _check_speed(speed_rpm)
    init = _check_initial_state(initial_state)
    p = _check_params("CoupledRig", params, "params")
    allp = fmus.info("CoupledRig").parameters()
    allp.update(p)
    r_of_t = _ratio_function(cvt_ratio, float(allp["cvt_ratio_min"]),
                             float(allp["cvt_ratio_max"]))
    record_every = _check_record_every(record_every)
    constant = not callable(cvt_ratio)
    n_end = _grid_count(float(t_end), t0, t0, h)
    names = [field[0] for field in _RigOut._fields_]
    inst = fmus.Instance("CoupledRig", "CS")
    try:
        values = dict(p, speed_rpm=speed, cvt_ratio=r_of_t(t0), **init)
        inst.initialize(values, start_time=t0)
        raw = _Raw(inst, _RigOut, "cvt_ratio")
        rec = np.empty((n_end // record_every + 1, len(names) + 1))
        k = 0
        r_now = raw.in_val[0] = r_of_t(t0)
        for n in range(n_end + 1):
            tn = t0 + n * h
            if not constant and n > 0:
                r = r_of_t(tn)
                if r != r_now:
                    raw.set_input(r)
                    r_now = r
            if n % record_every == 0:
                raw.read()
                rec[k, 0] = tn
                rec[k, 1:] = raw.values
                k += 1
            if n < n_end:
                raw.step(tn, h)
    finally:
        inst.free()
    out = {"time": rec[:k, 0]}
    for i, name in enumerate(names):
        out["cvt_ratio" if name == "applied_cvt_ratio" else name] = rec[:k, i + 1].copy()
    return out
