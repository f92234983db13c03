"""Low-level FMI 2.0 driver for the compliance suite, over fmpy's ctypes bindings.

Unlike ``pyfmu_wrapper.fmus.Instance`` nothing here raises on an error status: every FMI
function is called through fmpy's raw ctypes function objects (``fmu._functions``), so a
test sees the status code the FMU returned and the log lines it produced for that call.

``SPEC_MASKS`` is the state table of the FMI 2.0 standard (sections 3.2.3 and 4.2.4),
written down here from the standard and independently of ``fmi2_plumbing.c``: the tests
compare the FMU's behaviour against it.
"""

from __future__ import annotations

import ctypes
from ctypes import byref, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import calloc, free
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2CoSimulation,
    fmi2EventInfo,
    fmi2ModelExchange,
)

from pyfmu_wrapper import fmus

OK, WARNING, DISCARD, ERROR, FATAL, PENDING = range(6)

_LOGGER6 = ctypes.CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p, c_char_p)
_KEEP_ALIVE: list = []

# life states (names as in the standard)
INSTANTIATED = "instantiated"
INIT = "initializationMode"
EVENT = "eventMode"
CONTINUOUS = "continuousTimeMode"
STEP_COMPLETE = "stepComplete"
STEP_FAILED = "stepFailed"
TERMINATED = "terminated"
ERROR_STATE = "error"

ALL = {INSTANTIATED, INIT, EVENT, CONTINUOUS, STEP_COMPLETE, STEP_FAILED, TERMINATED,
       ERROR_STATE}
AFTER_INIT = ALL - {INSTANTIATED}
ME_RUN = {EVENT, CONTINUOUS}

# function -> (interface: "both" | "ME" | "CS", states in which the call is allowed)
SPEC_MASKS: dict[str, tuple[str, set[str]]] = {
    "fmi2SetDebugLogging": ("both", ALL),
    "fmi2SetupExperiment": ("both", {INSTANTIATED}),
    "fmi2EnterInitializationMode": ("both", {INSTANTIATED}),
    "fmi2ExitInitializationMode": ("both", {INIT}),
    "fmi2Terminate": ("both", {EVENT, CONTINUOUS, STEP_COMPLETE, STEP_FAILED}),
    "fmi2Reset": ("both", ALL),
    "fmi2GetReal": ("both", AFTER_INIT),
    "fmi2GetInteger": ("both", AFTER_INIT),
    "fmi2GetBoolean": ("both", AFTER_INIT),
    "fmi2GetString": ("both", AFTER_INIT),
    "fmi2SetReal": ("both", {INSTANTIATED, INIT, EVENT, CONTINUOUS, STEP_COMPLETE}),
    "fmi2SetInteger": ("both", {INSTANTIATED, INIT, EVENT, STEP_COMPLETE}),
    "fmi2SetBoolean": ("both", {INSTANTIATED, INIT, EVENT, STEP_COMPLETE}),
    "fmi2SetString": ("both", {INSTANTIATED, INIT, EVENT, STEP_COMPLETE}),
    "fmi2GetFMUstate": ("both", ALL),
    "fmi2SetFMUstate": ("both", ALL),
    "fmi2FreeFMUstate": ("both", ALL),
    "fmi2SerializedFMUstateSize": ("both", ALL),
    "fmi2SerializeFMUstate": ("both", ALL),
    "fmi2DeSerializeFMUstate": ("both", ALL),
    "fmi2GetDirectionalDerivative": ("both", AFTER_INIT),
    # Model Exchange (3.2.3)
    "fmi2EnterEventMode": ("ME", ME_RUN),
    "fmi2NewDiscreteStates": ("ME", {EVENT}),
    "fmi2EnterContinuousTimeMode": ("ME", {EVENT}),
    "fmi2CompletedIntegratorStep": ("ME", {CONTINUOUS}),
    "fmi2SetTime": ("ME", ME_RUN),
    "fmi2SetContinuousStates": ("ME", {CONTINUOUS}),
    "fmi2GetEventIndicators": ("ME", {INIT, EVENT, CONTINUOUS, TERMINATED, ERROR_STATE}),
    "fmi2GetContinuousStates": ("ME", {INIT, EVENT, CONTINUOUS, TERMINATED, ERROR_STATE}),
    "fmi2GetDerivatives": ("ME", {EVENT, CONTINUOUS, TERMINATED, ERROR_STATE}),
    "fmi2GetNominalsOfContinuousStates": ("ME", {INSTANTIATED, EVENT, CONTINUOUS, TERMINATED,
                                                 ERROR_STATE}),
    # Co-Simulation (4.2.4); stepInProgress/stepCanceled are unreachable (no async steps)
    "fmi2SetRealInputDerivatives": ("CS", {INSTANTIATED, INIT, STEP_COMPLETE}),
    "fmi2GetRealOutputDerivatives": ("CS", {STEP_COMPLETE, STEP_FAILED, TERMINATED,
                                            ERROR_STATE}),
    "fmi2DoStep": ("CS", {STEP_COMPLETE}),
    "fmi2CancelStep": ("CS", set()),
    "fmi2GetStatus": ("CS", {STEP_COMPLETE, STEP_FAILED, TERMINATED}),
    "fmi2GetRealStatus": ("CS", {STEP_COMPLETE, STEP_FAILED, TERMINATED}),
    "fmi2GetIntegerStatus": ("CS", {STEP_COMPLETE, STEP_FAILED, TERMINATED}),
    "fmi2GetBooleanStatus": ("CS", {STEP_COMPLETE, STEP_FAILED, TERMINATED}),
    "fmi2GetStringStatus": ("CS", {STEP_COMPLETE, STEP_FAILED, TERMINATED}),
}

# the status functions may answer fmi2Discard: "status not available" (FMI 2.0 4.2.3)
MAY_DISCARD = {"fmi2GetStatus", "fmi2GetIntegerStatus", "fmi2GetStringStatus"}

REACHABLE = {"CS": [INSTANTIATED, INIT, STEP_COMPLETE, TERMINATED, ERROR_STATE],
             "ME": [INSTANTIATED, INIT, EVENT, CONTINUOUS, TERMINATED]}


def allowed(function: str, kind: str, state: str) -> bool:
    iface, states = SPEC_MASKS[function]
    return (iface == "both" or iface == kind) and state in states


@dataclass
class Library:
    """The FMU's shared library loaded once through fmpy, with both interfaces' functions."""

    identifier: str
    guid: str
    unzipdir: Path
    md: object
    functions: dict = field(default_factory=dict)
    keep: list = field(default_factory=list)

    @classmethod
    def load(cls, identifier: str) -> Library:
        fi = fmus.info(str(fmus.build_dir() / "fmus" / f"{identifier}.fmu"))
        md = fi.md
        lib = cls(identifier, md.guid, fi.unzipdir, md)
        for klass in (FMU2Model, FMU2Slave):
            iface = md.modelExchange if klass is FMU2Model else md.coSimulation
            f = klass(guid=md.guid, unzipDirectory=str(fi.unzipdir),
                      modelIdentifier=iface.modelIdentifier, instanceName="compliance")
            lib.keep.append(f)
            lib.functions.update(f._functions)
        return lib

    def vr(self, name: str) -> int:
        return next(v.valueReference for v in self.md.modelVariables if v.name == name)

    def variables(self, **attrs: str) -> list:
        return [v for v in self.md.modelVariables
                if all(getattr(v, k) == val for k, val in attrs.items())]


class Raw:
    """One instance driven through the raw FMI functions; every call returns its status."""

    def __init__(self, lib: Library, kind: str, guid: str | None = None,
                 logging_on: bool = False, name: str = "compliance") -> None:
        self.lib, self.kind = lib, kind
        self.f = lib.functions
        self.messages: list[tuple[int, str, str]] = []
        self.cb = fmi2CallbackFunctions()
        # Not fmpy's addLoggerProxy: it keeps ONE global logger (s_logger in fmpy's
        # logging.so) for all instances, so messages go to the most recently registered
        # Python logger and crash once that one is garbage collected. Our FMUs always call
        # logger(env, name, status, category, "%s", message): on x86-64 the variadic
        # argument arrives like a sixth named one.
        self._logger = _LOGGER6(self._log6)
        self.cb.logger = ctypes.cast(self._logger, fmi2CallbackLoggerTYPE)
        self.cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _KEEP_ALIVE.append((self._logger, self.cb))  # the FMU may log until it is freed
        self.time = 0.0
        self.states = lib.variables(causality="output", initial="exact")
        self.nx = len(lib.md.derivatives)
        uri = (lib.unzipdir / "resources").as_uri().encode()
        self.c = self.f["fmi2Instantiate"](
            name.encode(), fmi2CoSimulation if kind == "CS" else fmi2ModelExchange,
            (guid if guid is not None else lib.guid).encode(), uri, byref(self.cb), 0,
            1 if logging_on else 0)
        self.freed = self.c is None

    def _log6(self, env, instance_name, status, category, fmt, arg) -> None:
        message = arg if fmt == b"%s" else fmt
        self.messages.append((status, (category or b"").decode(errors="replace"),
                              (message or b"").decode(errors="replace")))

    def call(self, name: str, *args: object) -> int:
        return int(self.f[name](self.c, *args))

    def free(self) -> None:
        if not self.freed:
            self.f["fmi2FreeInstance"](self.c)
            self.freed = True

    # -- arrays ---------------------------------------------------------------------------
    @staticmethod
    def vrs(*vrs: int) -> ctypes.Array:
        return (c_uint * max(1, len(vrs)))(*vrs)

    def get_real(self, *vrs: int) -> tuple[int, list[float]]:
        buf = (c_double * max(1, len(vrs)))()
        st = self.call("fmi2GetReal", self.vrs(*vrs), len(vrs), buf)
        return st, list(buf[: len(vrs)])

    def set_real(self, values: dict[int, float]) -> int:
        vals = (c_double * max(1, len(values)))(*values.values())
        return self.call("fmi2SetReal", self.vrs(*values), len(values), vals)

    def do_step(self, h: float) -> int:
        st = self.call("fmi2DoStep", c_double(self.time), c_double(h), 1)
        if st <= WARNING:
            self.time += h
        return st

    # -- driving to a life state ----------------------------------------------------------
    def drive(self, state: str) -> None:
        """Bring a fresh instance into `state` with legal calls; raises if a call fails."""
        seq: list[tuple[str, tuple]] = []
        if state == INSTANTIATED:
            return
        if state == ERROR_STATE:
            # tolerances the solver cannot meet: step size underflow -> fmi2Error
            vr_r, vr_a = self.lib.vr("solver_rtol"), self.lib.vr("solver_atol")
            self._ok("fmi2SetReal", self.set_real({vr_r: 1e-300, vr_a: 1e-300}))
            # away from rest, so that the solver's error estimate is not exactly zero
            self._ok("fmi2SetReal", self.set_real({v.valueReference: 0.01
                                                   for v in self.states}))
        seq.append(("fmi2SetupExperiment", (0, c_double(0.0), c_double(0.0), 0,
                                            c_double(0.0))))
        seq.append(("fmi2EnterInitializationMode", ()))
        if state != INIT:
            seq.append(("fmi2ExitInitializationMode", ()))
        for name, args in seq:
            self._ok(name, self.call(name, *args))
        if self.kind == "CS" and state in (STEP_COMPLETE, TERMINATED):
            self._ok("fmi2DoStep", self.do_step(1e-3))
        if state == ERROR_STATE:
            st = self.do_step(1e-3)
            if st != ERROR:
                raise AssertionError(f"could not reach the error state (doStep -> {st})")
        if state == CONTINUOUS:
            self._ok("fmi2EnterContinuousTimeMode", self.call("fmi2EnterContinuousTimeMode"))
        if state == TERMINATED:
            self._ok("fmi2Terminate", self.call("fmi2Terminate"))

    def _ok(self, name: str, status: int) -> None:
        if status > WARNING:
            raise AssertionError(f"{name} failed with status {status} while driving the "
                                 f"instance: {self.messages[-3:]}")

    # -- one valid call of each function ----------------------------------------------------
    def valid_call(self, name: str, state: str) -> int:
        """Call `name` with arguments that are valid for this FMU (the state decides only
        whether the call is allowed)."""
        lib, f = self.lib, self.f
        c = self.c
        inputs = lib.variables(causality="input")
        out = lib.variables(causality="output")[0]
        nx = self.nx
        xbuf = (c_double * max(1, nx))()
        if name == "fmi2SetDebugLogging":
            cats = (c_char_p * 1)(b"logAll")
            return self.call(name, 1, 1, cats)
        if name == "fmi2SetupExperiment":
            return self.call(name, 0, c_double(0.0), c_double(0.0), 0, c_double(0.0))
        if name in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
                    "fmi2Terminate", "fmi2Reset", "fmi2EnterEventMode",
                    "fmi2EnterContinuousTimeMode", "fmi2CancelStep"):
            return self.call(name)
        if name == "fmi2GetReal":
            return self.get_real(0, out.valueReference)[0]
        if name in ("fmi2GetInteger", "fmi2GetBoolean"):
            typ = "Integer" if name == "fmi2GetInteger" else "Boolean"
            vs = [v.valueReference for v in lib.md.modelVariables if v.type == typ]
            return self.call(name, self.vrs(*vs), len(vs), (c_int * max(1, len(vs)))())
        if name == "fmi2GetString":
            return self.call(name, self.vrs(), 0, (c_char_p * 1)())
        if name == "fmi2SetReal":
            return self.set_real({inputs[0].valueReference: float(inputs[0].start)})
        if name in ("fmi2SetInteger", "fmi2SetBoolean"):
            typ = "Integer" if name == "fmi2SetInteger" else "Boolean"
            vs = [v for v in lib.md.modelVariables if v.type == typ
                  and v.causality == "parameter"] if state in (INSTANTIATED, INIT) else []
            vals = (c_int * max(1, len(vs)))(
                *[int(v.start in ("true", "1", True)) if typ == "Boolean" else int(v.start)
                  for v in vs])
            return self.call(name, self.vrs(*[v.valueReference for v in vs]), len(vs), vals)
        if name == "fmi2SetString":
            return self.call(name, self.vrs(), 0, (c_char_p * 1)())
        if name == "fmi2GetFMUstate":
            s = c_void_p()
            st = self.call(name, byref(s))
            if s.value:
                f["fmi2FreeFMUstate"](c, byref(s))
            return st
        if name in ("fmi2SetFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
                    "fmi2DeSerializeFMUstate"):
            s = c_void_p()
            if SPEC_MASKS["fmi2GetFMUstate"][1] >= {state}:
                f["fmi2GetFMUstate"](c, byref(s))
            try:
                if name == "fmi2SetFMUstate":
                    return self.call(name, s)
                size = c_size_t(0)
                st = self.call("fmi2SerializedFMUstateSize", s, byref(size))
                if name == "fmi2SerializedFMUstateSize":
                    return st
                buf = (ctypes.c_char * max(1, size.value))()
                st = self.call("fmi2SerializeFMUstate", s, buf, size.value)
                if name == "fmi2SerializeFMUstate":
                    return st
                s2 = c_void_p()
                st = self.call(name, buf, size.value, byref(s2))
                if s2.value:
                    f["fmi2FreeFMUstate"](c, byref(s2))
                return st
            finally:
                if s.value:
                    f["fmi2FreeFMUstate"](c, byref(s))
        if name == "fmi2FreeFMUstate":
            s = c_void_p()
            return self.call(name, byref(s))
        if name == "fmi2GetDirectionalDerivative":
            unknown = self.vrs(out.valueReference)
            known = self.vrs(inputs[0].valueReference)
            dv = (c_double * 1)(1.0)
            res = (c_double * 1)()
            return self.call(name, unknown, 1, known, 1, dv, res)
        if name == "fmi2NewDiscreteStates":
            info = fmi2EventInfo()
            return self.call(name, byref(info))
        if name == "fmi2CompletedIntegratorStep":
            a, b = ctypes.c_int(), ctypes.c_int()
            return self.call(name, 1, byref(a), byref(b))
        if name == "fmi2SetTime":
            return self.call(name, c_double(self.time))
        if name in ("fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2GetContinuousStates",
                    "fmi2GetNominalsOfContinuousStates"):
            return self.call(name, xbuf, nx)
        if name == "fmi2GetEventIndicators":
            return self.call(name, (c_double * 1)(), 0)
        if name == "fmi2SetRealInputDerivatives":
            return self.call(name, self.vrs(inputs[0].valueReference), 1, (c_int * 1)(1),
                             (c_double * 1)(0.0))
        if name == "fmi2GetRealOutputDerivatives":
            return self.call(name, self.vrs(), 0, (c_int * 1)(), (c_double * 1)())
        if name == "fmi2DoStep":
            return self.do_step(1e-3)
        if name in ("fmi2GetStatus", "fmi2GetIntegerStatus", "fmi2GetStringStatus",
                    "fmi2GetRealStatus", "fmi2GetBooleanStatus"):
            kinds = {"fmi2GetStatus": 0, "fmi2GetIntegerStatus": 1, "fmi2GetStringStatus": 1,
                     "fmi2GetRealStatus": 2, "fmi2GetBooleanStatus": 3}
            ctype = {"fmi2GetStatus": c_int, "fmi2GetIntegerStatus": c_int,
                     "fmi2GetStringStatus": c_char_p, "fmi2GetRealStatus": c_double,
                     "fmi2GetBooleanStatus": c_int}[name]
            value = ctype()
            return self.call(name, kinds[name], byref(value))
        raise KeyError(name)
