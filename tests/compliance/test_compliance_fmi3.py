"""FMI 3.0 variants (build/fmus/fmi3/) of every model: Co-Simulation and Model Exchange call
sequences against the FMI 3.0 state tables, instantiation token, Scheduled Execution
refusal, FMU state replay."""

from __future__ import annotations

from ctypes import byref, c_bool, c_double, c_size_t, c_uint, c_void_p

import numpy as np
import pytest
from compliance_common import FMI3_IDS, check, fmu_file
from fmpy.fmi3 import (
    FMU3Model,
    FMU3Slave,
    fmi3ClockUpdateCallback,
    fmi3LockPreemptionCallback,
    fmi3LogMessageCallback,
    fmi3UnlockPreemptionCallback,
)

from pyfmu_wrapper import fmus

OK, ERROR = 0, 3
STATES = ("instantiated", "initializationMode", "stepMode", "terminated")
# FMI 3.0 sec 4.2 (Co-Simulation, no Event Mode): function -> states where it is allowed
SPEC3 = {
    "fmi3EnterInitializationMode": {"instantiated"},
    "fmi3ExitInitializationMode": {"initializationMode"},
    "fmi3DoStep": {"stepMode"},
    "fmi3Terminate": {"stepMode"},
    "fmi3GetDirectionalDerivative": {"initializationMode", "stepMode", "terminated"},
    "fmi3SetFloat64": {"instantiated", "initializationMode", "stepMode"},
    "fmi3GetFMUState": set(STATES),
    "fmi3Reset": set(STATES),
    "fmi3EnterContinuousTimeMode": set(),   # Model Exchange only: never in a CS instance
}


class Fmu3:
    def __init__(self, fmu: str, token: str | None = None) -> None:
        fi = fmus.info(fmu_file(fmu, 3))
        self.md = fi.md
        self.messages: list[tuple[int, str]] = []
        self.slave = FMU3Slave(guid=token or fi.md.guid, unzipDirectory=str(fi.unzipdir),
                               modelIdentifier=fi.md.coSimulation.modelIdentifier,
                               instanceName="compliance3")
        self.f = self.slave._functions
        self.time = 0.0

    def log(self, env, status, category, message) -> None:
        self.messages.append((status, message.decode(errors="replace")))

    def instantiate(self) -> None:
        self.slave.instantiate(logMessage=self.log)

    def vr(self, name: str) -> int:
        return next(v.valueReference for v in self.md.modelVariables if v.name == name)

    def drive(self, state: str) -> None:
        if state == "instantiated":
            return
        self.slave.enterInitializationMode(startTime=0.0)
        if state == "initializationMode":
            return
        self.slave.exitInitializationMode()
        self.slave.doStep(0.0, 1e-3)
        self.time = 1e-3
        if state == "terminated":
            self.slave.terminate()

    def call(self, name: str) -> int:
        c = self.slave.component
        out = [v for v in self.md.modelVariables if v.causality == "output"][0]
        inp = [v for v in self.md.modelVariables if v.causality == "input"][0]
        if name == "fmi3EnterInitializationMode":
            return self.f[name](c, False, 0.0, 0.0, False, 0.0)
        if name in ("fmi3ExitInitializationMode", "fmi3Terminate", "fmi3Reset",
                    "fmi3EnterContinuousTimeMode"):
            return self.f[name](c)
        if name == "fmi3DoStep":
            b1, b2, b3, t = c_bool(), c_bool(), c_bool(), c_double()
            return self.f[name](c, self.time, 1e-3, True, byref(b1), byref(b2), byref(b3),
                                byref(t))
        if name == "fmi3GetDirectionalDerivative":
            res = (c_double * 1)()
            return self.f[name](c, (c_uint * 1)(out.valueReference), 1,
                                (c_uint * 1)(inp.valueReference), 1, (c_double * 1)(1.0), 1,
                                res, 1)
        if name == "fmi3SetFloat64":
            return self.f[name](c, (c_uint * 1)(inp.valueReference), 1,
                                (c_double * 1)(float(inp.start)), 1)
        if name == "fmi3GetFMUState":
            s = c_void_p()
            st = self.f[name](c, byref(s))
            if s.value:
                self.f["fmi3FreeFMUState"](c, byref(s))
            return st
        raise KeyError(name)

    def free(self) -> None:
        self.slave.freeInstance()


@check("FMI 3.0 call sequence")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_call_sequences(fmu: str) -> None:
    failures = []
    for state in STATES:
        for name, allowed in SPEC3.items():
            inst = Fmu3(fmu)
            inst.instantiate()
            inst.drive(state)
            n = len(inst.messages)
            st = inst.call(name)
            new = inst.messages[n:]
            if state in allowed and st != OK:
                failures.append(f"{name} in {state}: {st} {new}")
            if state not in allowed and (st != ERROR or not any(m[0] == ERROR for m in new)):
                failures.append(f"{name} in {state}: expected fmi3Error + message, got {st}")
            inst.free()
    assert not failures, "\n".join(failures)


@check("FMI 3.0 call sequence")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_wrong_token_and_scheduled_execution_are_refused(fmu: str) -> None:
    inst = Fmu3(fmu, token="{00000000-0000-0000-0000-000000000000}")
    with pytest.raises(Exception, match="instantiate"):
        inst.instantiate()
    assert any(m[0] == ERROR and "instantiationToken" in m[1] for m in inst.messages)
    msgs: list[bytes] = []
    cb = fmi3LogMessageCallback(lambda env, st, cat, msg: msgs.append(msg))
    me = inst.f["fmi3InstantiateModelExchange"]
    assert not me(b"x", b"{00000000-0000-0000-0000-000000000000}", b"", False, False, None,
                  cb)
    assert msgs and b"instantiationToken" in msgs[-1]
    se = inst.f["fmi3InstantiateScheduledExecution"]
    assert not se(b"x", inst.md.guid.encode(), b"", False, False, None, cb,
                  fmi3ClockUpdateCallback(), fmi3LockPreemptionCallback(),
                  fmi3UnlockPreemptionCallback())
    assert b"not supported" in msgs[-1]


# ---- Model Exchange ---------------------------------------------------------------------

ME_STATES = ("instantiated", "initializationMode", "eventMode", "continuousTimeMode",
             "terminated")
# FMI 3.0 sec 3.2 (Model Exchange): function -> states where it is allowed
SPEC3_ME = {
    "fmi3EnterInitializationMode": {"instantiated"},
    "fmi3ExitInitializationMode": {"initializationMode"},
    "fmi3EnterEventMode": {"eventMode", "continuousTimeMode"},
    "fmi3UpdateDiscreteStates": {"eventMode"},
    "fmi3EnterContinuousTimeMode": {"eventMode"},
    "fmi3CompletedIntegratorStep": {"continuousTimeMode"},
    "fmi3SetTime": {"eventMode", "continuousTimeMode"},
    "fmi3SetContinuousStates": {"continuousTimeMode"},
    "fmi3GetContinuousStateDerivatives": {"initializationMode", "eventMode",
                                          "continuousTimeMode", "terminated"},
    "fmi3GetContinuousStates": {"initializationMode", "eventMode", "continuousTimeMode",
                                "terminated"},
    "fmi3GetNominalsOfContinuousStates": {"instantiated", "eventMode", "continuousTimeMode",
                                          "terminated"},
    "fmi3GetNumberOfContinuousStates": set(ME_STATES),
    "fmi3Terminate": {"eventMode", "continuousTimeMode"},
    "fmi3GetDirectionalDerivative": {"initializationMode", "eventMode", "continuousTimeMode",
                                     "terminated"},
    "fmi3SetFloat64": {"instantiated", "initializationMode", "eventMode",
                       "continuousTimeMode"},
    "fmi3GetFMUState": set(ME_STATES),
    "fmi3Reset": set(ME_STATES),
    "fmi3DoStep": set(),                   # Co-Simulation only: never in an ME instance
}


class Fmu3Me:
    """An FMI 3.0 Model Exchange instance driven through the raw functions."""

    def __init__(self, fmu: str) -> None:
        fi = fmus.info(fmu_file(fmu, 3))
        self.md = fi.md
        self.messages: list[tuple[int, str]] = []
        self.model = FMU3Model(guid=fi.md.guid, unzipDirectory=str(fi.unzipdir),
                               modelIdentifier=fi.md.modelExchange.modelIdentifier,
                               instanceName="compliance3me")
        self.f = self.model._functions
        self.model.instantiate(logMessage=self.log)
        self.n = len(self.md.derivatives)

    def log(self, env, status, category, message) -> None:
        self.messages.append((status, message.decode(errors="replace")))

    def drive(self, state: str) -> None:
        if state == "instantiated":
            return
        self.model.enterInitializationMode(startTime=0.0)
        if state == "initializationMode":
            return
        self.model.exitInitializationMode()
        self.model.updateDiscreteStates()
        if state == "eventMode":
            return
        self.model.enterContinuousTimeMode()
        if state == "terminated":
            self.model.terminate()

    def call(self, name: str) -> int:
        c = self.model.component
        f = self.f[name]
        out = [v for v in self.md.modelVariables if v.causality == "output"][0]
        inp = [v for v in self.md.modelVariables if v.causality == "input"][0]
        xs = (c_double * max(self.n, 1))()
        b = [c_bool() for _ in range(6)]
        if name == "fmi3EnterInitializationMode":
            return f(c, False, 0.0, 0.0, False, 0.0)
        if name in ("fmi3ExitInitializationMode", "fmi3EnterEventMode",
                    "fmi3EnterContinuousTimeMode", "fmi3Terminate", "fmi3Reset"):
            return f(c)
        if name == "fmi3UpdateDiscreteStates":
            t = c_double()
            return f(c, byref(b[0]), byref(b[1]), byref(b[2]), byref(b[3]), byref(b[4]),
                     byref(t))
        if name == "fmi3CompletedIntegratorStep":
            return f(c, True, byref(b[0]), byref(b[1]))
        if name == "fmi3SetTime":
            return f(c, 0.0)
        if name == "fmi3SetContinuousStates":
            self.f["fmi3GetNominalsOfContinuousStates"](c, xs, self.n)  # finite values
            return f(c, xs, self.n)
        if name in ("fmi3GetContinuousStateDerivatives", "fmi3GetContinuousStates",
                    "fmi3GetNominalsOfContinuousStates"):
            return f(c, xs, self.n)
        if name == "fmi3GetNumberOfContinuousStates":
            n = c_size_t()
            st = f(c, byref(n))
            assert st != OK or n.value == self.n
            return st
        if name == "fmi3GetDirectionalDerivative":
            res = (c_double * 1)()
            return f(c, (c_uint * 1)(out.valueReference), 1, (c_uint * 1)(inp.valueReference),
                     1, (c_double * 1)(1.0), 1, res, 1)
        if name == "fmi3SetFloat64":
            return f(c, (c_uint * 1)(inp.valueReference), 1, (c_double * 1)(float(inp.start)), 1)
        if name == "fmi3GetFMUState":
            s = c_void_p()
            st = f(c, byref(s))
            if s.value:
                self.f["fmi3FreeFMUState"](c, byref(s))
            return st
        if name == "fmi3DoStep":
            t = c_double()
            return f(c, 0.0, 1e-3, True, byref(b[0]), byref(b[1]), byref(b[2]), byref(t))
        raise KeyError(name)

    def free(self) -> None:
        self.model.freeInstance()


@check("FMI 3.0 ME call sequence")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_model_exchange_call_sequences(fmu: str) -> None:
    failures = []
    for state in ME_STATES:
        for name, allowed in SPEC3_ME.items():
            inst = Fmu3Me(fmu)
            inst.drive(state)
            n = len(inst.messages)
            st = inst.call(name)
            new = inst.messages[n:]
            if state in allowed and st != OK:
                failures.append(f"{name} in {state}: {st} {new}")
            if state not in allowed and (st != ERROR or not any(m[0] == ERROR for m in new)):
                failures.append(f"{name} in {state}: expected fmi3Error + message, got {st}")
            inst.free()
    assert not failures, "\n".join(failures)


@check("FMI 3.0 ME call sequence")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_model_exchange_rejects_bad_state_vectors(fmu: str) -> None:
    inst = Fmu3Me(fmu)
    inst.drive("continuousTimeMode")
    c, n = inst.model.component, inst.n
    xs = (c_double * (n + 1))()
    for name in ("fmi3GetContinuousStates", "fmi3GetContinuousStateDerivatives",
                 "fmi3SetContinuousStates", "fmi3GetNominalsOfContinuousStates"):
        assert inst.f[name](c, xs, n + 1) == ERROR, name
        assert "nContinuousStates" in inst.messages[-1][1]
    xs[0] = float("nan")
    assert inst.f["fmi3SetContinuousStates"](c, xs, n) == ERROR
    assert "not finite" in inst.messages[-1][1]
    assert inst.f["fmi3GetEventIndicators"](c, xs, 1) == ERROR
    assert inst.f["fmi3GetEventIndicators"](c, xs, 0) == OK
    ni = c_size_t(7)
    assert inst.f["fmi3GetNumberOfEventIndicators"](c, byref(ni)) == OK and ni.value == 0
    inst.free()


@check("FMI 3.0 ME == FMI 2.0 ME")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_model_exchange_matches_fmi2_derivatives(fmu: str) -> None:
    """Same states and inputs -> bit-identical derivatives and outputs in both versions, at
    perturbed states (not only at the start)."""
    from fmpy.fmi2 import FMU2Model

    fi2 = fmus.info(fmu_file(fmu, 2))
    m2 = FMU2Model(guid=fi2.md.guid, unzipDirectory=str(fi2.unzipdir),
                   modelIdentifier=fi2.md.modelExchange.modelIdentifier, instanceName="m2")
    m2.instantiate()
    m2.setupExperiment(startTime=0.0)
    m2.enterInitializationMode()
    m2.exitInitializationMode()
    m2.newDiscreteStates()
    m2.enterContinuousTimeMode()
    m3 = Fmu3Me(fmu)
    m3.drive("continuousTimeMode")
    n = m3.n
    rng = np.random.default_rng(3)
    buf = (c_double * n)()
    m3.model.getNominalsOfContinuousStates(buf, n)
    nominal = np.array(buf)
    out2 = [v.valueReference for v in fi2.md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    out3 = [v.valueReference for v in m3.md.modelVariables
            if v.causality == "output" and v.type == "Float64"]
    for _ in range(5):
        x = (c_double * n)(*(rng.normal(0.0, 1.0, n) * nominal))
        t = float(rng.uniform(0.0, 2.0))
        for m in (m2, m3.model):
            m.setTime(t)
            m.setContinuousStates(x, n)
        dx2, dx3 = (c_double * n)(), (c_double * n)()
        assert m2.getDerivatives(dx2, n) == OK and m3.model.getContinuousStateDerivatives(
            dx3, n) == OK
        d2, d3 = np.array(dx2), np.array(dx3)
        assert np.array_equal(d2, d3), (d2, d3)
        assert np.array_equal(m2.getReal(out2), m3.model.getFloat64(out3))
    assert np.ptp(d2) > 0 or n == 0
    m2.terminate()
    m2.freeInstance()
    m3.free()


@check("FMI 3.0 state replay")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_serialized_state_replays_bit_identically(fmu: str) -> None:
    def run(inst: Fmu3, t0: float, n: int) -> np.ndarray:
        vrs = [v.valueReference for v in inst.md.modelVariables
               if v.causality == "output" and v.type == "Float64"]
        out = []
        for i in range(n):
            inst.slave.doStep(t0 + i * 1e-3, 1e-3)
            out.append(inst.slave.getFloat64(vrs))
        return np.array(out)

    a = Fmu3(fmu)
    a.instantiate()
    a.slave.enterInitializationMode(startTime=0.0)
    states = [v.valueReference for v in a.md.modelVariables
              if v.initial == "exact" and v.causality == "output"]
    a.slave.setFloat64(states[:1], [0.02])
    a.slave.exitInitializationMode()
    run(a, 0.0, 100)
    blob = a.slave.serializeFMUState(a.slave.getFMUState())
    ref = run(a, 0.1, 150)
    b = Fmu3(fmu)
    b.instantiate()
    s = b.slave.deserializeFMUState(blob)
    b.slave.setFMUState(s)
    b.slave.freeFMUState(s)
    replay = run(b, 0.1, 150)
    assert np.ptp(ref, axis=0).max() > 0
    assert np.array_equal(ref.view(np.uint64), replay.view(np.uint64))
    a.free()
    b.free()


def _fmi3_machine(fmu: str):
    from hypothesis import strategies as st
    from hypothesis.stateful import RuleBasedStateMachine, precondition, rule

    reals = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([0.0, 1e-3, -1e-3, 1e300, float("nan")]))

    class Fmi3Calls(RuleBasedStateMachine):
        def __init__(self) -> None:
            super().__init__()
            self.inst: Fmu3 | None = None
            self.seen = 0

        def _check(self, status: int) -> None:
            assert self.inst is not None
            assert 0 <= status <= ERROR, f"illegal status {status}"
            new = self.inst.messages[self.seen:]
            self.seen = len(self.inst.messages)
            if status == ERROR:
                assert any(m[0] == ERROR for m in new), f"fmi3Error without a message: {new}"

        @precondition(lambda self: self.inst is None)
        @rule()
        def instantiate(self) -> None:
            self.inst = Fmu3(fmu)
            self.inst.instantiate()
            self.seen = 0

        @precondition(lambda self: self.inst is not None)
        @rule(name=st.sampled_from(sorted(SPEC3)))
        def call(self, name: str) -> None:
            assert self.inst is not None
            self._check(self.inst.call(name))

        @precondition(lambda self: self.inst is not None)
        @rule(vr=st.integers(0, 100), value=reals)
        def set_float64(self, vr: int, value: float) -> None:
            assert self.inst is not None
            f = self.inst.f["fmi3SetFloat64"]
            self._check(f(self.inst.slave.component, (c_uint * 1)(vr), 1,
                          (c_double * 1)(value), 1))

        @precondition(lambda self: self.inst is not None)
        @rule(vr=st.integers(0, 100), n_values=st.integers(0, 2))
        def get_float64(self, vr: int, n_values: int) -> None:
            assert self.inst is not None
            f = self.inst.f["fmi3GetFloat64"]
            self._check(f(self.inst.slave.component, (c_uint * 1)(vr), 1, (c_double * 2)(),
                          n_values))

        @precondition(lambda self: self.inst is not None)
        @rule(t=reals, h=reals)
        def do_step(self, t: float, h: float) -> None:
            assert self.inst is not None
            b1, b2, b3, last = c_bool(), c_bool(), c_bool(), c_double()
            self._check(self.inst.f["fmi3DoStep"](self.inst.slave.component, t, h, False,
                                                  byref(b1), byref(b2), byref(b3),
                                                  byref(last)))

        @precondition(lambda self: self.inst is not None)
        @rule()
        def free(self) -> None:
            assert self.inst is not None
            self.inst.free()
            self.inst = None

        def teardown(self) -> None:
            if self.inst is not None:
                assert self.inst.call("fmi3Reset") == OK
                self.inst.time = 0.0
                self.inst.drive("stepMode")
                self.inst.free()

    return Fmi3Calls


@check("FMI 3.0 random call sequences")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_random_call_sequences(fmu: str) -> None:
    from hypothesis import HealthCheck, settings
    from hypothesis.stateful import run_state_machine_as_test

    run_state_machine_as_test(_fmi3_machine(fmu), settings=settings(
        max_examples=15, stateful_step_count=30, deadline=None, derandomize=True,
        database=None, suppress_health_check=[HealthCheck.too_slow]))


def _fmi3_me_machine(fmu: str):
    from hypothesis import strategies as st
    from hypothesis.stateful import RuleBasedStateMachine, precondition, rule

    reals = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([0.0, 1e-3, -1e-3, 1e300, float("nan")]))

    class Fmi3MeCalls(RuleBasedStateMachine):
        def __init__(self) -> None:
            super().__init__()
            self.inst: Fmu3Me | None = None
            self.seen = 0

        def _check(self, status: int) -> None:
            assert self.inst is not None
            assert 0 <= status <= ERROR, f"illegal status {status}"
            new = self.inst.messages[self.seen:]
            self.seen = len(self.inst.messages)
            if status == ERROR:
                assert any(m[0] == ERROR for m in new), f"fmi3Error without a message: {new}"

        @precondition(lambda self: self.inst is None)
        @rule()
        def instantiate(self) -> None:
            self.inst = Fmu3Me(fmu)
            self.seen = 0

        @precondition(lambda self: self.inst is not None)
        @rule(name=st.sampled_from(sorted(SPEC3_ME)))
        def call(self, name: str) -> None:
            assert self.inst is not None
            self._check(self.inst.call(name))

        @precondition(lambda self: self.inst is not None)
        @rule(t=reals)
        def set_time(self, t: float) -> None:
            assert self.inst is not None
            self._check(self.inst.f["fmi3SetTime"](self.inst.model.component, t))

        @precondition(lambda self: self.inst is not None)
        @rule(x=reals, n_extra=st.integers(-1, 1))
        def states_and_derivatives(self, x: float, n_extra: int) -> None:
            assert self.inst is not None
            c, n = self.inst.model.component, max(self.inst.n + n_extra, 0)
            xs = (c_double * (self.inst.n + 1))(*([x] * (self.inst.n + 1)))
            self._check(self.inst.f["fmi3SetContinuousStates"](c, xs, n))
            self._check(self.inst.f["fmi3GetContinuousStateDerivatives"](c, xs, n))

        @precondition(lambda self: self.inst is not None)
        @rule(vr=st.integers(0, 100), value=reals)
        def set_float64(self, vr: int, value: float) -> None:
            assert self.inst is not None
            self._check(self.inst.f["fmi3SetFloat64"](self.inst.model.component,
                                                      (c_uint * 1)(vr), 1,
                                                      (c_double * 1)(value), 1))

        @precondition(lambda self: self.inst is not None)
        @rule()
        def free(self) -> None:
            assert self.inst is not None
            self.inst.free()
            self.inst = None

        def teardown(self) -> None:
            if self.inst is not None:
                assert self.inst.call("fmi3Reset") == OK
                self.inst.drive("continuousTimeMode")
                self.inst.free()

    return Fmi3MeCalls


@check("FMI 3.0 ME random call sequences")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_model_exchange_random_call_sequences(fmu: str) -> None:
    from hypothesis import HealthCheck, settings
    from hypothesis.stateful import run_state_machine_as_test

    run_state_machine_as_test(_fmi3_me_machine(fmu), settings=settings(
        max_examples=15, stateful_step_count=30, deadline=None, derandomize=True,
        database=None, suppress_health_check=[HealthCheck.too_slow]))
