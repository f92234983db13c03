"""Period maps of the rig.

The forcing K A cos(s pi t / 30) has period T = 60 / s seconds and its phase is fixed by the
absolute time, so the state one period after t = 0 is a function of the state at t = 0 alone:
the *period map* z -> P(z). Every map here evaluates P with FMUs, never with Python
equations:

- :class:`FmuPeriodMap`: one Co-Simulation FMU instance (CoupledRig, RigEffects,
  MainStructure, ...): fmi2Reset, parameters and the initial state as start values, init,
  doStep over one period (a few microseconds of overhead);
- :class:`CosimPeriodMap`: the co-simulated MainStructure + TMDCVT pair
  (pyfmu_wrapper.master), one reset and run per period.

Both share :class:`PeriodMap`: ``T`` [s], ``states`` (names of the components of z),
``evaluations`` (restarts so far), ``__call__(z) -> P(z)``, ``sample(z, n)`` (the orbit from
z at n + 1 points over one period), ``flow(z, parameter)`` (P(z) with its derivatives, a
:class:`Flow`), ``tmd_setting()`` (the inertance and damping the FMUs apply) and ``free()``.

Derivatives of the period map (:meth:`PeriodMap.flow`): the monodromy matrix
dP/dz and dP/dp for one parameter p. P depends on p through the equations and, for
p = speed_rpm, through the period T(s) = 60 / s as well:
dP/ds = (d z(t)/ds at fixed t = T) + f(z(T)) dT/ds. The base class forms them by forward
differences (n + 1 extra period maps; :data:`FD_STEP`).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from .. import fmus
from ..relations import forcing_period

#: the states every rig model has: main mass x, v and the TMD's u = y - x, u'
CORE_STATES = ("x", "v", "relative_displacement", "relative_velocity")

#: forward-difference step of :meth:`PeriodMap.flow`, relative: state j is perturbed by
#: FD_STEP * max(|z_j|, mean |z|, 1e-9), the parameter by FD_STEP * max(|p|, 1). With the
#: FMUs' integration error ~ rtol 1e-8 near 1e-6 gives a derivative error ~ 1e-2 * rtol / FD_STEP
#: + FD_STEP (truncation) relative: ~1e-4..1e-6.
FD_STEP = 1e-6


@dataclass(frozen=True)
class Extrema:
    """The smallest and largest value of each state of a map over one period (lo, hi: one
    entry per state of the map, in its order), as the FMU's solver tracks them
    (solver_extrema: the cubic Hermite interpolant of every solver step)."""

    lo: np.ndarray
    hi: np.ndarray
    #: from a variational flow of an FMU with state_min/max_sensitivity outputs: d lo / d z
    #: and d hi / d z at t = 0 (n x n; by the envelope theorem row i of the monodromy at the
    #: time of that extremum), else None
    d_lo: np.ndarray | None = None
    d_hi: np.ndarray | None = None

    def moved(self, dz: np.ndarray) -> Extrema:
        """The extrema of the orbit from z + dz to first order (needs d_lo, d_hi)."""
        assert self.d_lo is not None and self.d_hi is not None
        return Extrema(self.lo + self.d_lo @ dz, self.hi + self.d_hi @ dz)


#: what an orbit's amplitudes are computed from: samples (times (m + 1,), states
#: (m + 1, n)) over one period, or the extrema of the period
OrbitRecord = tuple[np.ndarray, np.ndarray] | Extrema


@dataclass(frozen=True)
class Flow:
    """The period map at z with its first derivatives.

    z_end: P(z), the states one period after z (n,).
    monodromy: dP/dz (n, n), row i = state i at T, column j = state j at t = 0 (Floquet
        multipliers: its eigenvalues).
    d_parameter: dP/dp (n,) for ``parameter``; for speed_rpm [per rpm] including the change
        of the period, f(P(z)) dT/ds.
    parameter: the name of p.
    evaluations: period integrations this flow cost (1 when the FMU integrates the
        variational equations, n + 2 by forward differences).
    samples: (times (m + 1,) [s], states (m + 1, n)) of the orbit from z over the period,
        as :meth:`PeriodMap.sample` gives them, when the flow was asked for samples.
    """

    z_end: np.ndarray
    monodromy: np.ndarray
    d_parameter: np.ndarray
    parameter: str
    evaluations: int
    samples: OrbitRecord | None = None


def setting_inputs(pool: Mapping[str, float], cvt_ratio: float | None) -> dict[str, float]:
    """``pool`` plus the TMD setting of a period map: ``cvt_ratio``, or without the TMD
    (``cvt_ratio`` None) a zero ``tmd_force``."""
    fixed = dict(pool)
    if cvt_ratio is None:
        fixed["tmd_force"] = 0.0
    else:
        fixed["cvt_ratio"] = float(cvt_ratio)
    return fixed


def state_names(identifier: str) -> list[str]:
    """Continuous states of an FMU, from its model description's derivatives."""
    md = fmus.info(identifier).md
    return [d.variable.derivative.name for d in md.derivatives]


def fmu_tmd_setting(identifier: str, params: Mapping[str, float],
                    cvt_ratio: float) -> tuple[float, float]:
    """Inertance [kg] and viscous damping [N s/m] that the FMU ``identifier`` outputs
    (``inertance``, ``damping``) once initialised with ``params`` at ``cvt_ratio``."""
    with fmus.Instance(identifier) as inst:
        inst.initialize({**params, "cvt_ratio": float(cvt_ratio)})
        inertance, damping = inst.get("inertance", "damping")
    return float(inertance), float(damping)


class PeriodMap(ABC):
    """z (the states at t = 0) -> P(z) (the states at t = T)."""

    T: float                  # forcing period [s]
    states: list[str]         # names of the components of z
    evaluations: int          # restarts so far (one per period integrated)

    @abstractmethod
    def __call__(self, z: np.ndarray) -> np.ndarray:
        """The states one period after z."""

    @abstractmethod
    def sample(self, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Times (m + 1,) [s] and states (m + 1, n_states) over one period from z, at about
        n equal steps (m = n for an FMU; the pair samples on its macro-step grid)."""

    def orbit(self, z: np.ndarray, n: int) -> tuple[np.ndarray, OrbitRecord]:
        """(P(z), what the amplitudes of the orbit from z are computed from): the
        :meth:`sample` of n steps here; the extrema of one period where the FMU tracks them
        (:class:`FmuPeriodMap`)."""
        got = self.sample(z, n)
        return np.asarray(got[1][-1], dtype=float), got

    def tmd_setting(self) -> tuple[float, float]:
        """(inertance [kg], damping [N s/m]) the model applies; nan, nan without TMD."""
        return math.nan, math.nan

    def switching(self, z: np.ndarray) -> int | None:
        """For a map that is only piecewise smooth (a fixed-step co-simulation's discrete
        choices): a number that is the same for two starts z exactly when their periods take
        the same branch; None for a smooth map."""
        return None

    @abstractmethod
    def free(self) -> None:
        """Release what the map owns (a second call does nothing)."""

    @abstractmethod
    def parameter_value(self, parameter: str) -> float:
        """The value of ``parameter`` the map applies (KeyError naming it if it has none)."""

    @abstractmethod
    def map_with(self, z: np.ndarray, parameter: str, value: float) -> np.ndarray:
        """P(z) with ``parameter`` set to ``value`` for this one evaluation (speed_rpm: over
        the period 60 / value); the map is left as it was."""

    def flow(self, z: np.ndarray, parameter: str = "speed_rpm") -> Flow:
        """P(z), dP/dz and dP/d``parameter`` by forward differences: n + 2 period maps
        (steps: :data:`FD_STEP`)."""
        z = np.asarray(z, dtype=float)
        n = len(self.states)
        if z.shape != (n,):
            raise ValueError(f"z: {n} states expected, got shape {z.shape}")
        p = self.parameter_value(parameter)
        before = self.evaluations
        z_end = np.asarray(self(z), dtype=float)
        floor = max(float(np.mean(np.abs(z))), 1e-9)
        phi = np.empty((n, n))
        for j in range(n):
            dz = FD_STEP * max(abs(float(z[j])), floor)
            zp = z.copy()
            zp[j] += dz
            phi[:, j] = (np.asarray(self(zp), dtype=float) - z_end) / ((z[j] + dz) - z[j])
        dp = FD_STEP * max(abs(p), 1.0)
        d_par = (np.asarray(self.map_with(z, parameter, p + dp), dtype=float) - z_end) / (
            (p + dp) - p)
        return Flow(z_end=z_end, monodromy=phi, d_parameter=d_par, parameter=parameter,
                    evaluations=self.evaluations - before)


@dataclass(frozen=True)
class _SensitivityOutputs:
    """Value references of an FMU's variational outputs (solver_sensitivities)."""

    n: int                              # the FMU's continuous states
    index: list[int]                    # the map's states in the FMU's state order
    switch_vr: int                      # solver_sensitivities
    ratio_switch_vr: int | None         # solver_ratio_sensitivity
    monodromy_vrs: list[int]            # n * n, row-major
    parameter_vrs: dict[str, list[int]]  # speed_rpm / cvt_ratio -> n
    derivative_vrs: list[int]           # der(state) of the map's states
    applied_ratio_vr: int | None

    @staticmethod
    def of(instance: fmus.Instance, states: Sequence[str]) -> _SensitivityOutputs | None:
        variables = instance.info.variables
        if "monodromy_0" not in variables and "monodromy_00" not in variables:
            return None
        order = state_names(instance.info.md.modelName)
        n = len(order)
        missing = [s for s in states if s not in order]
        if missing:
            raise KeyError(f"{instance.info.md.modelName} has no state(s) {missing}")

        def array(name: str, size: int) -> list[int] | None:
            width = len(str(size - 1))
            names = [f"{name}_{i:0{width}d}" for i in range(size)]
            if any(k not in variables for k in names):
                return None
            return [variables[k].valueReference for k in names]

        parameter_vrs = {}
        for parameter, name in (("speed_rpm", "speed_sensitivity"),
                                ("cvt_ratio", "ratio_sensitivity")):
            vrs = array(name, n)
            if vrs is not None:
                parameter_vrs[parameter] = vrs
        monodromy = array("monodromy", n * n)
        if monodromy is None:
            raise KeyError(f"{instance.info.md.modelName}: monodromy outputs incomplete "
                           f"({n} x {n} expected)")

        def vr(name: str) -> int | None:
            return variables[name].valueReference if name in variables else None

        return _SensitivityOutputs(
            n=n, index=[order.index(s) for s in states],
            switch_vr=variables["solver_sensitivities"].valueReference,
            ratio_switch_vr=vr("solver_ratio_sensitivity"), monodromy_vrs=monodromy,
            parameter_vrs=parameter_vrs,
            derivative_vrs=[variables[f"der({s})"].valueReference for s in states],
            applied_ratio_vr=vr("applied_cvt_ratio"))


class FmuPeriodMap(PeriodMap):
    """Period map of one Co-Simulation FMU instance with a periodic forcing.

    ``fixed`` holds parameters and (constant) inputs applied at every restart; ``states``
    are the FMU's continuous states, set as start values before initialization. With
    ``owns_instance`` the instance is freed by :meth:`free`."""

    def __init__(self, instance: fmus.Instance, speed_rpm: float,
                 fixed: Mapping[str, float], states: Sequence[str], *,
                 owns_instance: bool = False) -> None:
        self.instance = instance
        self.T = forcing_period(speed_rpm)
        self.states = list(states)
        self._owns = owns_instance
        self._has_tmd = "cvt_ratio" in fixed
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
        self._values = {name: float(value) for name, value in
                        {**fixed, "speed_rpm": speed_rpm}.items()}
        self._state_vrs = [instance.vr(n) for n in self.states]
        self._sens = _SensitivityOutputs.of(instance, self.states)
        self._extrema_sens_vrs: list[int] | None = None   # set by _extrema_outputs
        self._extrema_vrs = self._extrema_outputs()
        self._reads: dict[tuple[str, bool, bool], tuple[list[int], list[int]]] = {}
        if self._extrema_vrs is not None and "solver_extrema" not in self._values:
            groups["Boolean"][0].append(variables["solver_extrema"].valueReference)
            groups["Boolean"][1].append(True)
        self.evaluations = 0

    def _extrema_outputs(self) -> tuple[list[int], list[int]] | None:
        """Value references of state_min_* / state_max_* in the map's state order (None
        when the FMU has no such outputs)."""
        variables = self.instance.info.variables
        if "state_max_0" not in variables:
            return None
        order = state_names(self.instance.info.md.modelName)
        width = len(str(len(order) - 1))
        index = [order.index(s) for s in self.states]
        self._extrema_sens_vrs = None
        n = len(order)
        w2 = len(str(n * n - 1))
        if f"state_max_sensitivity_{0:0{w2}d}" in variables:
            def rows(name: str) -> list[int]:
                return [variables[f"{name}_{i * n + j:0{w2}d}"].valueReference
                        for i in index for j in index]
            self._extrema_sens_vrs = rows("state_min_sensitivity") + rows(
                "state_max_sensitivity")
        return ([variables[f"state_min_{i:0{width}d}"].valueReference for i in index],
                [variables[f"state_max_{i:0{width}d}"].valueReference for i in index])

    @property
    def has_sensitivities(self) -> bool:
        """Whether :meth:`flow` integrates the FMU's variational equations."""
        return self._sens is not None

    def set_value(self, name: str, value: float) -> None:
        """Set the Real parameter or input ``name`` (speed_rpm: and the period) for every
        later evaluation: the map moves along a family without a new map."""
        var = self.instance.info.variables.get(name)
        if var is None or var.type != "Real":
            raise KeyError(f"{self.instance.info.md.modelName} has no Real variable {name!r}")
        vrs, vals = self._groups["Real"]
        if var.valueReference in vrs:
            vals[vrs.index(var.valueReference)] = float(value)
        else:
            vrs.append(var.valueReference)
            vals.append(float(value))
        self._values[name] = float(value)
        if name == "speed_rpm":
            self.T = forcing_period(float(value))
        if name == "cvt_ratio":
            self._has_tmd = True

    def extrema(self) -> Extrema:
        """The extrema of the states over the last evaluation (one doStep over the period;
        RuntimeError if the FMU does not track them)."""
        if self._extrema_vrs is None or self._values.get("solver_extrema", 1.0) == 0.0:
            raise RuntimeError(f"{self.instance.info.md.modelName} does not track extrema")
        lo_vrs, hi_vrs = self._extrema_vrs
        got = self.instance.fmu.getReal(lo_vrs + hi_vrs)
        n = len(lo_vrs)
        return Extrema(np.array(got[:n]), np.array(got[n:]))

    def orbit(self, z: np.ndarray, n: int) -> tuple[np.ndarray, OrbitRecord]:
        if self._extrema_vrs is None or self._values.get("solver_extrema", 1.0) == 0.0:
            return super().orbit(z, n)
        z_end = self(z)
        return z_end, self.extrema()

    def parameter_value(self, parameter: str) -> float:
        """The value set at every restart, else the FMU's start value (a Real parameter or
        input; KeyError naming it otherwise)."""
        if parameter in self._values:
            return self._values[parameter]
        var = self.instance.info.variables.get(parameter)
        if (var is None or var.type != "Real" or var.causality not in ("parameter", "input")
                or var.start is None):
            raise KeyError(f"{self.instance.info.md.modelName} has no Real parameter or "
                           f"input {parameter!r}")
        return float(var.start)

    def map_with(self, z: np.ndarray, parameter: str, value: float) -> np.ndarray:
        self.parameter_value(parameter)
        var = self.instance.info.variables[parameter]
        if var.type != "Real":
            raise TypeError(f"{parameter!r} is {var.type}, a derivative needs a Real")
        vrs, vals = self._groups["Real"]
        added = var.valueReference not in vrs
        if added:
            vrs.append(var.valueReference)
            vals.append(float(value))
        k = vrs.index(var.valueReference)
        old, old_T = vals[k], self.T
        vals[k] = float(value)
        if parameter == "speed_rpm":
            self.T = forcing_period(float(value))
        try:
            return self(z)
        finally:
            vals[k], self.T = old, old_T
            if added:
                vrs.pop()
                vals.pop()

    def _restart(self, z: np.ndarray, sensitivities: Sequence[int] = ()) -> None:
        """Reset, parameters, states z, init; ``sensitivities``: Boolean value references
        set to true after the fixed values (the FMU's sensitivity switches)."""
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
        if sensitivities:
            fmu.setBoolean(list(sensitivities), [True] * len(sensitivities))
        fmu.setReal(self._state_vrs, [float(v) for v in z])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        self.evaluations += 1

    def __call__(self, z: np.ndarray) -> np.ndarray:
        self._restart(z)
        self.instance.fmu.doStep(0.0, self.T)
        return np.array(self.instance.fmu.getReal(self._state_vrs))

    def flow(self, z: np.ndarray, parameter: str = "speed_rpm", samples: int = 0) -> Flow:
        """P(z), dP/dz and dP/d``parameter`` from one period with the FMU's variational
        equations (solver_sensitivities) when it has them: speed_rpm from its
        speed_sensitivity outputs plus the change of the period, f(P(z)) dT/ds with
        dT/ds = -60 / s^2; cvt_ratio from ratio_sensitivity (0 where the ratio is clamped);
        any other parameter by a forward difference in that parameter alone (one more
        period). ``samples`` > 0: Flow.samples is what the amplitudes are computed from:
        the extrema of the period where the FMU tracks them (solver_extrema), else the same
        integration stepped over the communication points of :meth:`sample` (``samples``
        equal steps) and the orbit there. Without sensitivity outputs: :meth:`PeriodMap.flow` (and
        :meth:`sample` for the samples)."""
        sens = self._sens
        if sens is None:
            fl = super().flow(z, parameter)
            if samples > 0:
                fl = replace(fl, samples=self.sample(z, samples),
                             evaluations=fl.evaluations + 1)
            return fl
        z = np.asarray(z, dtype=float)
        if z.shape != (len(self.states),):
            raise ValueError(f"z: {len(self.states)} states expected, got shape {z.shape}")
        p = self.parameter_value(parameter)
        before = self.evaluations
        analytic = parameter in sens.parameter_vrs
        switches = [sens.switch_vr]
        if analytic and parameter == "cvt_ratio":
            switches.append(sens.ratio_switch_vr)
        self._restart(z, switches)
        fmu = self.instance.fmu
        sampled: OrbitRecord | None = None
        tracked = self._extrema_vrs is not None and self._values.get("solver_extrema",
                                                                       1.0) != 0.0
        if samples > 0 and not tracked:
            sampled = self._stepped(z, samples)
            z_end = sampled[1][-1].copy()
            phi_flat = np.array(fmu.getReal(sens.monodromy_vrs))
            par_raw = (np.array(fmu.getReal(sens.parameter_vrs[parameter])) if analytic
                       else None)
            extra = (fmu.getReal(sens.derivative_vrs) if parameter == "speed_rpm" else
                     fmu.getReal([sens.applied_ratio_vr])) if analytic else []
        else:
            # one period, then everything the flow needs in one getReal
            fmu.doStep(0.0, self.T)
            vrs, cuts = self._flow_reads(parameter, analytic, samples > 0)
            got = np.array(fmu.getReal(vrs))
            parts = np.split(got, cuts)
            z_end, phi_flat = parts[0], parts[1]
            par_raw = parts[2] if analytic else None
            extra = parts[3] if analytic else []
            if samples > 0:
                m = len(self.states)
                ext = parts[4 if analytic else 2]
                d_lo = d_hi = None
                if self._extrema_sens_vrs is not None:
                    ds = parts[-1].reshape(2, m, m)
                    d_lo, d_hi = ds[0].copy(), ds[1].copy()
                sampled = Extrema(ext[:m].copy(), ext[m:].copy(), d_lo, d_hi)
        phi = phi_flat.reshape(sens.n, sens.n)[np.ix_(sens.index, sens.index)]
        if analytic:
            assert par_raw is not None
            d_par = par_raw[sens.index]
            if parameter == "speed_rpm":
                d_par = d_par + np.asarray(extra, dtype=float) * (-60.0 / p**2)
            elif float(extra[0]) != p:             # clamped: the ratio has no effect
                d_par = np.zeros_like(d_par)
        else:
            dp = FD_STEP * max(abs(p), 1.0)
            d_par = (self.map_with(z, parameter, p + dp) - z_end) / ((p + dp) - p)
        return Flow(z_end=z_end, monodromy=phi, d_parameter=d_par, parameter=parameter,
                    evaluations=self.evaluations - before, samples=sampled)

    def _flow_reads(self, parameter: str, analytic: bool, extrema: bool
                    ) -> tuple[list[int], list[int]]:
        """Value references a flow reads after its period (states, monodromy, the
        parameter's sensitivity, the derivatives or the applied ratio, the extrema) and the
        split points between them; cached per (parameter, analytic, extrema)."""
        key = (parameter, analytic, extrema)
        cached = self._reads.get(key)
        if cached is None:
            sens = self._sens
            assert sens is not None
            groups = [self._state_vrs, sens.monodromy_vrs]
            if analytic:
                groups.append(sens.parameter_vrs[parameter])
                groups.append(sens.derivative_vrs if parameter == "speed_rpm"
                              else [sens.applied_ratio_vr])
            if extrema:
                assert self._extrema_vrs is not None
                groups.append(self._extrema_vrs[0] + self._extrema_vrs[1])
                if self._extrema_sens_vrs is not None:
                    groups.append(self._extrema_sens_vrs)
            cuts = list(np.cumsum([len(g) for g in groups])[:-1])
            cached = ([v for g in groups for v in g], [int(c) for c in cuts])
            self._reads[key] = cached
        return cached

    def sample(self, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        self._restart(z)
        return self._stepped(z, n)

    def _stepped(self, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Step the restarted instance over one period in n equal communication steps."""
        fmu = self.instance.fmu
        t = self.T * np.arange(n + 1) / n          # communication points t0 + i h
        out = np.empty((n + 1, len(self.states)))
        out[0] = z
        for i in range(n):
            fmu.doStep(t[i], t[i + 1] - t[i])
            out[i + 1] = fmu.getReal(self._state_vrs)
        return t, out

    def tmd_setting(self) -> tuple[float, float]:
        """The FMU's ``inertance`` and ``damping`` outputs at the last evaluation (constant
        inputs: the same at every point of the orbit)."""
        if not self._has_tmd or self.evaluations == 0:
            return math.nan, math.nan
        inertance, damping = self.instance.get("inertance", "damping")
        return float(inertance), float(damping)

    def free(self) -> None:
        if self._owns:
            self._owns = False
            self.instance.free()


def cosim_pair(scheme: str | None, h: float, structure_params: Mapping[str, float],
               tmd_params: Mapping[str, float]):
    """The master's co-simulated MainStructure + TMDCVT pair with macro step h [s] and
    scheme ``scheme`` (None: the master's default scheme)."""
    from .. import master

    return master.CoSimPair(master.scheme_options(scheme, h=h),
                            structure_params=structure_params, tmd_params=tmd_params)


class CosimPeriodMap(PeriodMap):
    """Period map of the co-simulated pair (pyfmu_wrapper.master.CoSimPair) at a constant
    CVT ratio. The macro step h [s] is adjusted to a whole number of steps per period;
    ``params`` are split into MainStructure and TMDCVT parameters by name (KeyError naming
    the ones neither has)."""

    def __init__(self, speed_rpm: float, cvt_ratio: float, params: Mapping[str, float],
                 h: float, scheme: str | None) -> None:
        self._h_asked = h
        self.T = forcing_period(speed_rpm)
        self.steps = max(1, round(self.T / h))      # whole number of macro steps per period
        self.h = self.T / self.steps
        structure = set(fmus.info("MainStructure").parameters())
        tmd = set(fmus.info("TMDCVT").parameters())
        unknown = set(params) - structure - tmd
        if unknown:
            raise KeyError(f"co-simulation: unknown parameter(s) {sorted(unknown)}")
        self._sp = {k: v for k, v in params.items() if k in structure}
        self._tp = {k: v for k, v in params.items() if k in tmd}
        self._scheme = scheme
        self.pair = cosim_pair(scheme, self.h, self._sp, self._tp)
        self.speed_rpm, self.cvt_ratio = speed_rpm, cvt_ratio
        self.states = list(CORE_STATES)
        self.evaluations = 0
        # the last period run: its start z, every macro-step point (sample() reuses it) and
        # its CoSimStats.switching
        self._last: tuple[np.ndarray, dict, int] | None = None

    def set_value(self, parameter: str, value: float) -> None:
        """Move the map to another value of ``parameter`` in place (the pair is kept unless a
        TMDCVT parameter changes): speed_rpm (macro steps: as for a new map), cvt_ratio or a
        model parameter."""
        self.parameter_value(parameter)
        value = float(value)
        self._last = None
        if parameter == "speed_rpm":
            self.speed_rpm, self.T = value, forcing_period(value)
            self.steps = max(1, round(self.T / self._h_asked))
            self.h = self.T / self.steps
            self.pair.set_step(self.h)
        elif parameter == "cvt_ratio":
            self.cvt_ratio = value
        elif parameter in self._sp:
            self._sp[parameter] = value
            self.pair.structure_params[parameter] = value
        else:
            self._tp[parameter] = value
            self.pair.free()
            self.pair = cosim_pair(self._scheme, self.h, self._sp, self._tp)

    def parameter_value(self, parameter: str) -> float:
        if parameter == "speed_rpm":
            return float(self.speed_rpm)
        if parameter == "cvt_ratio":
            return float(self.cvt_ratio)
        if parameter in self._sp:
            return float(self._sp[parameter])
        if parameter in self._tp:
            return float(self._tp[parameter])
        raise KeyError(f"co-simulation: the period map does not set {parameter!r}")

    def map_with(self, z: np.ndarray, parameter: str, value: float) -> np.ndarray:
        """P(z) at a changed parameter: speed_rpm and the model parameters on a temporary
        pair (speed: the same number of macro steps over the changed period), cvt_ratio on
        this pair."""
        self.parameter_value(parameter)
        if parameter == "cvt_ratio":
            old = self.cvt_ratio
            self.cvt_ratio = float(value)
            try:
                return self(z)
            finally:
                self.cvt_ratio = old
        sp, tp, speed = dict(self._sp), dict(self._tp), self.speed_rpm
        if parameter == "speed_rpm":
            speed = float(value)
        elif parameter in sp:
            sp[parameter] = float(value)
        else:
            tp[parameter] = float(value)
        T = forcing_period(speed)
        pair = cosim_pair(self._scheme, T / self.steps, sp, tp)
        try:
            pair.reset(speed, self.cvt_ratio,
                       initial_state=dict(zip(self.states, map(float, z), strict=True)))
            self.evaluations += 1
            rec = pair.run(T, record_every=self.steps)
        finally:
            pair.free()
        return np.array([rec[n][-1] for n in self.states])

    def _run(self, z: np.ndarray) -> tuple[np.ndarray, dict, int]:
        """One period from z: (z, every macro-step point, CoSimStats.switching), kept for
        :meth:`sample` and :meth:`switching` at the same z."""
        z = np.array(z, dtype=float)
        if self._last is None or not np.array_equal(self._last[0], z):
            self.pair.reset(self.speed_rpm, self.cvt_ratio,
                            initial_state=dict(zip(self.states, map(float, z), strict=True)))
            self.evaluations += 1
            rec = self.pair.run(self.T)
            self._last = (z, rec, self.pair.stats.switching)
        return self._last

    def switching(self, z: np.ndarray) -> int | None:
        """Which steps of the period from z were refined at a friction reversal or restarted
        the input history (CoSimStats.switching)."""
        return self._run(z)[2]

    def __call__(self, z: np.ndarray) -> np.ndarray:
        rec = self._run(z)[1]
        return np.array([rec[n][-1] for n in self.states])

    def sample(self, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        every = max(1, self.steps // max(n, 1))
        while self.steps % every:
            every -= 1
        rec = self._run(z)[1]
        return (np.asarray(rec["time"][::every]),
                np.column_stack([rec[s][::every] for s in self.states]))

    def tmd_setting(self) -> tuple[float, float]:
        """TMDCVT's ``inertance`` and ``damping`` outputs with the pair's TMD parameters."""
        return fmu_tmd_setting("TMDCVT", self._tp, self.cvt_ratio)

    def free(self) -> None:
        self.pair.free()


def near_orbit(pm: PeriodMap, periods: int) -> np.ndarray:
    """A state on the way to the steady orbit: ``periods`` period maps from rest with
    x = 2 mm."""
    z = np.zeros(len(pm.states))
    z[0] = 2e-3
    for _ in range(periods):
        z = pm(z)
    return z


#: relative step of :func:`central_monodromy` and :func:`central_parameter`
CENTRAL_STEP = 1e-5


def central_monodromy(pm: PeriodMap, z: np.ndarray, nominal: np.ndarray) -> np.ndarray:
    """dP/dz at z by central differences, state j perturbed by ``CENTRAL_STEP * nominal[j]``
    (2 n period maps): a reference for the monodromy of :meth:`PeriodMap.flow`."""
    n = len(z)
    phi = np.empty((n, n))
    for j in range(n):
        d = CENTRAL_STEP * nominal[j]
        zp, zm = z.copy(), z.copy()
        zp[j] += d
        zm[j] -= d
        phi[:, j] = (pm(zp) - pm(zm)) / (zp[j] - zm[j])
    return phi


def central_parameter(pm: PeriodMap, z: np.ndarray, parameter: str) -> np.ndarray:
    """dP/dp at z for the parameter p by central differences, step
    ``CENTRAL_STEP * max(|p|, 1)`` (2 period maps)."""
    p = pm.parameter_value(parameter)
    d = CENTRAL_STEP * max(abs(p), 1.0)
    return (pm.map_with(z, parameter, p + d) - pm.map_with(z, parameter, p - d)) / (2 * d)
