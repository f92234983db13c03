"""Linearise an FMU at an operating point and check the paper's eq 1 against it.

The state-space model (A, B, C, D) is read out of the compiled FMU through its Model Exchange
interface, never re-derived in Python:

* ``method="directional"``: ``fmi2GetDirectionalDerivative`` with unknowns = the state
  derivatives and the Real outputs, knowns = the states and the Real inputs;
* ``method="finite_difference"``: central differences of ``fmi2GetDerivatives`` (and of the
  outputs) after ``fmi2SetContinuousStates`` / ``fmi2SetReal`` of the inputs, the cross-check.

State, input and output names come from the model description: the ``<Derivatives>`` of the
ModelStructure, and each derivative's ``derivative=`` attribute naming its state.

On top of that this module holds the checks against the paper: the TMD's natural frequency and
damping ratio over the CVT range (eq 1 and eq 11), the rig's two modes, the linear frequency
response of the main mass, and the describing-function (equivalent viscous) damping of the dry
friction (eq 7). All quantities are SI: m, m/s, N, kg, N.s/m, rad/s; speeds in rpm where the
paper uses rpm.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from ctypes import c_double
from dataclasses import dataclass
from typing import Literal

import control
import numpy as np

from .. import fmus
from ..relations import forcing_frequency

Method = Literal["directional", "finite_difference"]
METHODS: tuple[str, ...] = ("directional", "finite_difference")
FORCING_INPUT = "excitation_force"


# -- the model description's view of the linear system --------------------------------------

@dataclass(frozen=True)
class Structure:
    """Names of a model's states (in fmi2GetContinuousStates order), their derivatives, its Real
    inputs and its continuous Real outputs, all read from modelDescription.xml."""

    states: tuple[str, ...]
    derivatives: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    parameters: tuple[str, ...]


def model_structure(identifier: str) -> Structure:
    """The linearisation's names for FMU ``identifier`` (TMDCVT, MainStructure, CoupledRig)."""
    md = fmus.info(identifier).md
    states, ders = [], []
    for unknown in md.derivatives:
        der = unknown.variable
        if der.derivative is None:
            raise fmus.FmuError(f"{md.modelName}: derivative {der.name} names no state")
        ders.append(der.name)
        states.append(der.derivative.name)
    inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    # continuous Real outputs only: the discrete ones (the variational-equation monodromy and
    # sensitivities) are sampled quantities, not functions of the state at an instant
    outputs = [u.variable.name for u in md.outputs
               if u.variable.type == "Real" and u.variable.variability == "continuous"]
    params = [v.name for v in md.modelVariables if v.causality == "parameter"]
    return Structure(tuple(states), tuple(ders), tuple(inputs), tuple(outputs), tuple(params))


# -- one Model Exchange instance held at an operating point ----------------------------------

class _OperatingPoint:
    """An ME instance initialised with ``parameters``, in continuous-time mode at ``time`` with
    the given inputs and states (defaults: the model description's start values)."""

    def __init__(self, identifier: str, parameters: Mapping[str, float] | None,
                 inputs: Mapping[str, float] | None, states: Mapping[str, float] | None,
                 time: float) -> None:
        self.s = model_structure(identifier)
        self.identifier = identifier
        _check_names(identifier, "parameters", parameters, self.s.parameters)
        _check_names(identifier, "inputs", inputs, self.s.inputs)
        _check_names(identifier, "states", states, self.s.states)
        if not math.isfinite(time):
            raise ValueError(f"{identifier}: time = {time} is not finite")
        fi = fmus.info(identifier)
        self.inputs = {n: float((inputs or {}).get(n, fi.start(n))) for n in self.s.inputs}
        self.x0 = np.array([float((states or {}).get(n, fi.start(n))) for n in self.s.states])
        for name, value in [*self.inputs.items(), *zip(self.s.states, self.x0, strict=True)]:
            if not math.isfinite(value):
                raise ValueError(f"{identifier}: {name} = {value} is not finite")
        self.inst = fmus.Instance(identifier, kind="ME")
        try:
            fmu = self.inst.fmu
            fmu.setupExperiment(startTime=time)
            self.inst.set(dict(parameters or {}))
            self.inst.set(self.inputs)
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            while fmu.newDiscreteStates()[0]:
                pass
            fmu.enterContinuousTimeMode()
            fmu.setTime(time)
        except Exception as exc:
            msgs = "; ".join(m for _, _, m in self.inst.messages)
            self.inst.free()
            raise ValueError(f"{identifier}: cannot initialise at the operating point: {exc}"
                             + (f" ({msgs})" if msgs else "")) from exc
        self.n = len(self.s.states)
        self._x = (c_double * self.n)()
        self._dx = (c_double * self.n)()
        self.vr_der = [fi.vr(n) for n in self.s.derivatives]
        self.vr_out = [fi.vr(n) for n in self.s.outputs]
        self.vr_state = [fi.vr(n) for n in self.s.states]
        self.vr_in = [fi.vr(n) for n in self.s.inputs]
        self.set_states(self.x0)

    def set_states(self, x: np.ndarray) -> None:
        self._x[:] = [float(v) for v in x]
        self.inst.fmu.setContinuousStates(self._x, self.n)

    def evaluate(self) -> np.ndarray:
        """[state derivatives..., outputs...] at the current states, inputs and time."""
        self.inst.fmu.getDerivatives(self._dx, self.n)
        out = self.inst.fmu.getReal(self.vr_out) if self.vr_out else []
        return np.array([*self._dx, *out], dtype=float)

    def values(self) -> dict[str, float]:
        f = self.evaluate()
        return dict(zip([*self.s.derivatives, *self.s.outputs], f.tolist(), strict=True))

    def nominals(self) -> np.ndarray:
        nom = (c_double * self.n)()
        self.inst.fmu.getNominalsOfContinuousStates(nom, self.n)
        return np.array(nom[:], dtype=float)

    def jacobian_directional(self) -> np.ndarray:
        unknowns = self.vr_der + self.vr_out
        cols = [self.inst.fmu.getDirectionalDerivative(unknowns, [vr], [1.0])
                for vr in self.vr_state + self.vr_in]
        return np.array(cols, dtype=float).reshape(len(cols), len(unknowns)).T

    def jacobian_finite_difference(self, rel_step: float) -> np.ndarray:
        cols = []
        nom = self.nominals()
        for j in range(self.n):
            h = rel_step * max(abs(self.x0[j]), nom[j])
            xp, xm = self.x0.copy(), self.x0.copy()
            xp[j] += h
            xm[j] -= h
            self.set_states(xp)
            fp = self.evaluate()
            self.set_states(xm)
            fm = self.evaluate()
            cols.append((fp - fm) / (2 * h))
        self.set_states(self.x0)
        for name in self.s.inputs:
            u0 = self.inputs[name]
            h = rel_step * max(abs(u0), 1.0)
            self.inst.set({name: u0 + h})
            fp = self.evaluate()
            self.inst.set({name: u0 - h})
            fm = self.evaluate()
            self.inst.set({name: u0})
            cols.append((fp - fm) / (2 * h))
        return np.array(cols, dtype=float).T

    def free(self) -> None:
        self.inst.free()

    def __enter__(self) -> _OperatingPoint:
        return self

    def __exit__(self, *exc: object) -> None:
        self.free()


def _check_names(identifier: str, field: str, given: Mapping[str, float] | None,
                 allowed: Sequence[str]) -> None:
    for name in given or {}:
        if name not in allowed:
            raise KeyError(f"{identifier}: {field} has no variable {name!r}; allowed: "
                           f"{', '.join(allowed)}")


def linearise(identifier: str, parameters: Mapping[str, float] | None = None,
              inputs: Mapping[str, float] | None = None,
              states: Mapping[str, float] | None = None, *, time: float = 0.0,
              method: Method = "directional", rel_step: float = 1e-6) -> control.StateSpace:
    """State-space model of FMU ``identifier`` at an operating point, from the FMU itself.

    ``parameters``, ``inputs`` and ``states`` map variable names to values (SI units of the
    variable table); missing ones keep their start values. ``time`` [s] is the ME time (the
    crank excitation enters through time, not through an input). ``method`` is "directional"
    (fmi2GetDirectionalDerivative) or "finite_difference" (central differences with step
    ``rel_step * max(|value|, nominal)``). Returns a ``control.StateSpace`` with x' = A x + B u,
    y = C x + D u and states/inputs/outputs named as in modelDescription.xml.

    Limitation of "finite_difference": an input sitting exactly on a bound the FMU clamps to
    (cvt_ratio at cvt_ratio_min/max) gets half its one-sided slope, since the central
    difference steps outside; "directional" gives the inside slope there.
    """
    if method not in METHODS:
        raise ValueError(f"method = {method!r}; choose one of {', '.join(METHODS)}")
    if not (isinstance(rel_step, float | int) and 0 < rel_step < 1):
        raise ValueError(f"rel_step = {rel_step!r} must be in (0, 1)")
    with _OperatingPoint(identifier, parameters, inputs, states, time) as op:
        J = (op.jacobian_directional() if method == "directional"
             else op.jacobian_finite_difference(float(rel_step)))
        n, p = op.n, len(op.s.inputs)
        return control.ss(J[:n, :n], J[:n, n:n + p], J[n:, :n], J[n:, n:n + p],
                          states=list(op.s.states), inputs=list(op.s.inputs),
                          outputs=list(op.s.outputs), name=identifier)


def operating_values(identifier: str, parameters: Mapping[str, float] | None = None,
                     inputs: Mapping[str, float] | None = None,
                     states: Mapping[str, float] | None = None, *,
                     time: float = 0.0) -> dict[str, float]:
    """The FMU's state derivatives and Real outputs at the operating point, by name."""
    with _OperatingPoint(identifier, parameters, inputs, states, time) as op:
        return op.values()


def forcing_column(identifier: str, parameters: Mapping[str, float] | None = None,
                   inputs: Mapping[str, float] | None = None,
                   states: Mapping[str, float] | None = None, *,
                   forcing_output: str = FORCING_INPUT, probe_span_s: float = 2.0,
                   n_probe: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """How a time-dependent forcing enters the model, measured on the FMU.

    The crank force F(t) = K A cos(w t) (MainStructure, CoupledRig) is not an input, so its
    column of B is the change of the state derivatives between two times divided by the change
    of the FMU's own ``forcing_output`` (exact for a model affine in F, as eq 14 is). The
    times are t = 0 and, of ``n_probe`` times evenly over (0, ``probe_span_s``], the one that
    changes F most (no model knowledge of the period needed). Returns (b, d): the columns for
    the state derivatives and for the Real outputs.
    """
    s = model_structure(identifier)
    if forcing_output not in s.outputs:
        raise KeyError(f"{identifier} has no output {forcing_output!r}")
    if not (probe_span_s > 0 and n_probe >= 1):
        raise ValueError(f"probe_span_s = {probe_span_s}, n_probe = {n_probe} must be > 0")
    n = len(s.states)
    k_force = n + s.outputs.index(forcing_output)
    with _OperatingPoint(identifier, parameters, inputs, states, 0.0) as op:
        f0 = op.evaluate()
        best = f0
        for t in np.linspace(0.0, probe_span_s, n_probe + 1)[1:]:
            op.inst.fmu.setTime(float(t))
            f = op.evaluate()
            if abs(f[k_force] - f0[k_force]) > abs(best[k_force] - f0[k_force]):
                best = f
    dF = best[k_force] - f0[k_force]
    if dF == 0.0:
        raise ValueError(f"{identifier}: {forcing_output} does not change with time "
                         "(zero crank amplitude?)")
    col = (best - f0) / dF
    col[k_force] = 0.0   # the forcing output itself is no function of the new input
    return col[:n], col[n:]


def with_forcing_input(sys: control.StateSpace, identifier: str,
                       parameters: Mapping[str, float] | None = None,
                       inputs: Mapping[str, float] | None = None,
                       states: Mapping[str, float] | None = None,
                       name: str = FORCING_INPUT) -> control.StateSpace:
    """``sys`` (a linearisation of ``identifier``) with the time forcing added as input
    ``name`` [N], its B and D columns from :func:`forcing_column`."""
    b, d = forcing_column(identifier, parameters, inputs, states)
    return control.ss(sys.A, np.column_stack([sys.B, b]), sys.C, np.column_stack([sys.D, d]),
                      states=list(sys.state_labels), inputs=[*sys.input_labels, name],
                      outputs=list(sys.output_labels), name=sys.name)


# -- paper eq 1: the TMD's natural frequency over the CVT range ------------------------------

@dataclass(frozen=True)
class TmdRow:
    """One ratio of the eq 1 check: FMU (control.damp of the linearised TMDCVT) vs formula."""

    cvt_ratio: float
    inertance_kg: float           # the FMU's `inertance` output
    damping_Ns_m: float           # the FMU's `damping` output
    omega_fmu_rad_s: float
    omega_formula_rad_s: float    # sqrt(k/(m + I)), eq 1
    rel_error: float
    zeta_fmu: float
    zeta_formula: float           # c/(2 sqrt(k (m + I)))
    zeta_rel_error: float

    def json_row(self) -> dict[str, float]:
        return {"cvt_ratio": self.cvt_ratio, "inertance_kg": self.inertance_kg,
                "omega_fmu_rad_s": self.omega_fmu_rad_s,
                "omega_formula_rad_s": self.omega_formula_rad_s, "rel_error": self.rel_error}


def tmd_parameters(parameters: Mapping[str, float] | None = None) -> dict[str, float]:
    """TMDCVT parameters for the linear check: FMU defaults, ``parameters``, friction off.

    Dry friction must be off: linearising d (2/pi) atan(sigma v) at v = 0 gives a viscous
    damper of slope 2 d sigma / pi (7.0e5 N.s/m for the paper's d = 11 N, sigma = 1e5 s/m),
    which locks the TMD to the structure, so eq 1 cannot be seen in the linear model."""
    p = dict(fmus.info("TMDCVT").parameters())
    _check_names("TMDCVT", "parameters", parameters, tuple(p))
    p["friction_force"] = 0.0
    p.update(parameters or {})
    if p["friction_force"] != 0.0:
        raise ValueError(f"friction_force = {p['friction_force']} N: the eq 1 check needs the "
                         "dry friction off (friction_force = 0); see docs/linearisation.md")
    return p


def modal_pair(sys: control.StateSpace) -> tuple[float, float]:
    """(omega_n [rad/s], zeta) of a system with one complex-conjugate pole pair."""
    wn, zeta, poles = control.damp(sys, doprint=False)
    if len(poles) != 2 or abs(poles[0].imag) == 0.0 or not np.isclose(wn[0], wn[1]):
        raise ValueError(f"{sys.name}: poles {poles} are not one oscillatory pair")
    return float(wn[0]), float(zeta[0])


def tmd_frequency_check(n_ratios: int = 50, parameters: Mapping[str, float] | None = None,
                        method: Method = "directional") -> list[TmdRow]:
    """Eq 1 on the compiled TMDCVT: for ``n_ratios`` ratios evenly over the FMU's
    [cvt_ratio_min, cvt_ratio_max], linearise on a fixed base (base_acceleration = 0, zero
    state, friction off) and compare control.damp's omega_n and zeta with sqrt(k/(m+I)) and
    c/(2 sqrt(k (m+I))), I and c being the FMU's own `inertance` and `damping` outputs."""
    if not isinstance(n_ratios, int) or n_ratios < 2:
        raise ValueError(f"n_ratios = {n_ratios!r} must be an integer >= 2")
    p = tmd_parameters(parameters)
    k, m = p["tmd_stiffness"], p["tmd_mass"]
    rows = []
    for r in np.linspace(p["cvt_ratio_min"], p["cvt_ratio_max"], n_ratios):
        op_in = {"cvt_ratio": float(r), "base_acceleration": 0.0}
        sys = linearise("TMDCVT", p, op_in, method=method)
        vals = operating_values("TMDCVT", p, op_in)
        I, c = vals["inertance"], vals["damping"]
        wn, zeta = modal_pair(sys)
        w_f = math.sqrt(k / (m + I))
        z_f = c / (2.0 * math.sqrt(k * (m + I)))
        rows.append(TmdRow(float(r), I, c, wn, w_f, abs(wn - w_f) / w_f, zeta, z_f,
                           abs(zeta - z_f) / z_f if z_f else abs(zeta)))
    return rows


# -- the whole rig: two modes and the linear FRC of the main mass ----------------------------

def _split_parameters(parameters: Mapping[str, float] | None) -> tuple[dict, dict]:
    ms = set(model_structure("MainStructure").parameters)
    tmd = set(model_structure("TMDCVT").parameters)
    out_ms, out_tmd = {}, {}
    for name, value in (parameters or {}).items():
        if name in ms:
            out_ms[name] = value
        elif name in tmd:
            out_tmd[name] = value
        else:
            raise KeyError(f"rig parameters: no parameter {name!r} in MainStructure or TMDCVT")
    return out_ms, out_tmd


def rig_linear_model(cvt_ratio: float, parameters: Mapping[str, float] | None = None, *,
                     source: Literal["interconnect", "coupled"] = "interconnect",
                     method: Method = "directional") -> control.StateSpace:
    """Linear model of the rig at rest with input ``excitation_force`` [N] (the crank force
    K A cos(w t), which the FMUs take from time) and outputs including ``x`` [m].

    source="interconnect": MainStructure and TMDCVT linearised separately and closed with
    control.feedback (TMDCVT.base_acceleration <- MainStructure.a, MainStructure.tmd_force
    <- TMDCVT.relative_force; python-control solves the algebraic loop through the inerter),
    the crank force added to MainStructure as an input; outputs are those of both FMUs.
    source="coupled": CoupledRig linearised, its crank-force column measured likewise;
    outputs are CoupledRig's. Both have the states x, v, relative_displacement,
    relative_velocity.
    ``parameters`` are names of the CoupledRig (= MainStructure + TMDCVT) parameters.
    """
    if not math.isfinite(cvt_ratio):
        raise ValueError(f"cvt_ratio = {cvt_ratio} is not finite")
    if source == "coupled":
        _split_parameters(parameters)
        p = dict(parameters or {})
        sys = linearise("CoupledRig", p, {"cvt_ratio": cvt_ratio}, method=method)
        sys = with_forcing_input(sys, "CoupledRig", p, {"cvt_ratio": cvt_ratio})
        return sys[:, [FORCING_INPUT]]
    if source != "interconnect":
        raise ValueError(f"source = {source!r}; choose 'interconnect' or 'coupled'")
    p_ms, p_tmd = _split_parameters(parameters)
    ms = linearise("MainStructure", p_ms, method=method)
    ms = with_forcing_input(ms, "MainStructure", p_ms)
    tmd = linearise("TMDCVT", p_tmd, {"cvt_ratio": cvt_ratio, "base_acceleration": 0.0},
                    method=method)
    return _close_rig_loop(ms, tmd)


def _close_rig_loop(ms: control.StateSpace, tmd: control.StateSpace) -> control.StateSpace:
    """Close TMDCVT.base_acceleration <- MainStructure.a, MainStructure.tmd_force <-
    TMDCVT.relative_force with control.feedback (positive feedback; it solves the algebraic
    loop through the inerter, I - D2 D1 being invertible). States: MainStructure's then
    TMDCVT's; input: excitation_force; outputs: MainStructure's outputs and TMDCVT's outputs
    (the names are disjoint), the latter evaluated with base_acceleration = a."""
    ms_in, ms_out = list(ms.input_labels), list(ms.output_labels)
    tmd_out = list(tmd.output_labels)
    i_force, i_exc = ms_in.index("tmd_force"), ms_in.index(FORCING_INPUT)
    o_a = ms_out.index("a")
    j_acc = list(tmd.input_labels).index("base_acceleration")
    o_force = tmd_out.index("relative_force")
    # the TMD as the feedback path: MainStructure outputs -> MainStructure inputs
    n_t = tmd.nstates
    B2 = np.zeros((n_t, ms.noutputs))
    B2[:, o_a] = tmd.B[:, j_acc]
    C2 = np.zeros((ms.ninputs, n_t))
    C2[i_force] = tmd.C[o_force]
    D2 = np.zeros((ms.ninputs, ms.noutputs))
    D2[i_force, o_a] = tmd.D[o_force, j_acc]
    loop = control.feedback(ms, control.ss(tmd.A, B2, C2, D2), sign=1)
    # closed-loop outputs of the TMD: y_t = C_t x_t + D_t a, a being a closed-loop output
    n_m = ms.nstates
    C_t = np.hstack([np.zeros((len(tmd_out), n_m)), tmd.C]) + np.outer(tmd.D[:, j_acc],
                                                                         loop.C[o_a])
    D_t = np.outer(tmd.D[:, j_acc], loop.D[o_a])
    states = [*ms.state_labels, *tmd.state_labels]
    outputs = [*ms_out, *tmd_out]
    for kind, names in (("state", states), ("output", outputs)):
        if len(set(names)) != len(names):
            raise ValueError(f"MainStructure and TMDCVT share a {kind} name: {names}")
    sys = control.ss(loop.A, loop.B, np.vstack([loop.C, C_t]), np.vstack([loop.D, D_t]),
                     states=states, inputs=ms_in, outputs=outputs, name="rig_linear")
    return sys[:, [i_exc]]


def natural_frequencies(sys: control.StateSpace) -> np.ndarray:
    """Sorted undamped natural frequencies omega_n [rad/s], one per complex pole pair."""
    wn, _, poles = control.damp(sys, doprint=False)
    return np.sort(np.array([w for w, p in zip(wn, poles, strict=True) if p.imag > 0]))


def forcing_amplitude(parameters: Mapping[str, float] | None = None) -> float:
    """K A [N]: the FMU's excitation_force at t = 0 (eq 14's right-hand side, cos 0 = 1)."""
    p_ms, _ = _split_parameters(parameters)
    return operating_values("MainStructure", p_ms, time=0.0)["excitation_force"]


def linear_amplitude(sys: control.StateSpace, speeds_rpm: Sequence[float] | np.ndarray,
                     force_amplitude_N: float, output: str = "x") -> np.ndarray:
    """Steady-state amplitude of ``output`` under the force K A cos(s pi t/30) applied at
    ``excitation_force``: K A |G(i w)| from control.frequency_response, w = s pi/30 rad/s."""
    w = forcing_frequency(np.asarray(speeds_rpm, dtype=float))
    if w.ndim != 1 or not np.all(np.isfinite(w) & (w > 0)):
        raise ValueError(f"speeds_rpm = {speeds_rpm!r} must be a 1-D array of positive rpm")
    resp = control.frequency_response(sys[[output], [FORCING_INPUT]], w)
    return force_amplitude_N * np.abs(np.asarray(resp.complex).reshape(-1))


# -- dry friction: describing function / equivalent viscous damping --------------------------

def friction_equivalent_damping(friction_force_N: float, sharpness_s_m: float,
                                velocity_amplitude_m_s: float) -> float:
    """Equivalent viscous damping [N.s/m] of f(v) = d (2/pi) atan(sigma v) (eq 7) under
    v = V sin(theta): the first-harmonic (describing-function) gain
    c_eq = (1/(pi V)) int_0^2pi f(V sin t) sin t dt = 4 d/(pi V) (sqrt(1 + a^2) - 1)/a,
    a = sigma V. Limits: 4 d/(pi V) for ideal Coulomb friction (a -> inf), 2 d sigma/pi (the
    linearisation's slope) for a -> 0. V = omega U for a relative amplitude U."""
    d, sigma, V = friction_force_N, sharpness_s_m, velocity_amplitude_m_s
    for name, v in (("friction_force_N", d), ("sharpness_s_m", sigma),
                    ("velocity_amplitude_m_s", V)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} = {v} must be finite and >= 0")
    if V == 0.0:
        return 2.0 * d * sigma / math.pi
    a = sigma * V
    # (sqrt(1 + a^2) - 1)/a written without cancellation for small a
    return 4.0 * d / (math.pi * V) * (a / (math.sqrt(1.0 + a * a) + 1.0))


def friction_equivalent_damping_quad(friction_force_N: float, sharpness_s_m: float,
                                     velocity_amplitude_m_s: float) -> float:
    """The describing-function integral of :func:`friction_equivalent_damping` by quadrature
    (the definition, as a check of the closed form)."""
    from scipy.integrate import quad

    d, sigma, V = friction_force_N, sharpness_s_m, velocity_amplitude_m_s
    if not (V > 0 and math.isfinite(V)):
        raise ValueError(f"velocity_amplitude_m_s = {V} must be finite and > 0")

    def integrand(t: float) -> float:
        return d * (2 / math.pi) * math.atan(sigma * V * math.sin(t)) * math.sin(t)

    # the integrand is even about pi/2 on [0, pi] and the second half mirrors the first
    val, _ = quad(integrand, 0.0, math.pi / 2, limit=200, epsabs=0.0, epsrel=1e-12)
    return 4.0 * val / (math.pi * V)


@dataclass(frozen=True)
class EquivalentLinear:
    """Harmonic-balance estimate with the friction replaced by its describing-function damper."""

    speed_rpm: float
    cvt_ratio: float
    amplitude_m: float                 # main mass |X| [m]
    relative_amplitude_m: float        # TMD |U| = |Y - X| [m]
    friction_damping_Ns_m: float       # c_eq(omega |U|) [N.s/m]
    viscous_damping_Ns_m: float        # the FMU's c(r) [N.s/m]


def equivalent_linear_response(speed_rpm: float, cvt_ratio: float,
                               parameters: Mapping[str, float] | None = None, *,
                               method: Method = "directional") -> EquivalentLinear:
    """Main-mass and TMD amplitudes at ``speed_rpm`` [rpm] with the dry friction (eq 7) replaced
    by the viscous damper c_eq(omega U) of :func:`friction_equivalent_damping`, U solving
    U = |U_linear(c + c_eq(omega U))| (a scalar root, brentq). The linear models are the FMU's
    (:func:`rig_linear_model`, friction_force = 0, damping_model 0 with c_const raised by
    c_eq). ``parameters``: CoupledRig parameter names; friction from friction_force [N] and
    friction_sharpness [s/m] (FMU defaults: the paper's 11 N, 1e5 s/m). Valid while the TMD
    slides the whole cycle (no sticking): c_eq then is the first-harmonic gain."""
    from scipy.optimize import brentq

    if not (math.isfinite(speed_rpm) and speed_rpm > 0):
        raise ValueError(f"speed_rpm = {speed_rpm} must be > 0")
    p_ms, p_tmd = _split_parameters(parameters)
    p = dict(fmus.info("TMDCVT").parameters())
    p.update(p_tmd)
    if p["damping_model"] != 0:
        raise ValueError("equivalent_linear_response needs damping_model = 0 (it raises "
                         "c_const by c_eq)")
    d, sigma = p["friction_force"], p["friction_sharpness"]
    lin = dict(parameters or {}, friction_force=0.0)
    w = forcing_frequency(speed_rpm)
    KA = forcing_amplitude(lin)
    c_visc = operating_values("TMDCVT", dict(p_tmd, friction_force=0.0),
                              {"cvt_ratio": cvt_ratio})["damping"]

    def amplitudes(c_eq: float) -> tuple[float, float]:
        q = dict(lin, c_const=p["c_const"] + c_eq)
        sys = rig_linear_model(cvt_ratio, q, method=method)
        X = linear_amplitude(sys, [speed_rpm], KA, "x")[0]
        U = linear_amplitude(sys, [speed_rpm], KA, "relative_displacement")[0]
        return float(X), float(U)

    U_free = amplitudes(0.0)[1]
    if d == 0.0:
        X, U = amplitudes(0.0)
        return EquivalentLinear(speed_rpm, cvt_ratio, X, U, 0.0, c_visc)

    def g(U: float) -> float:
        return amplitudes(friction_equivalent_damping(d, sigma, w * U))[1] - U

    U = brentq(g, 1e-9 * U_free, U_free, xtol=1e-12 * U_free, rtol=1e-12)
    c_eq = friction_equivalent_damping(d, sigma, w * U)
    X, U = amplitudes(c_eq)
    return EquivalentLinear(speed_rpm, cvt_ratio, X, U, c_eq, c_visc)
