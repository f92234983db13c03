"""FMI 3.0 Co-Simulation variants (build/fmus/fmi3/): call sequences against the FMI 3.0
state table, instantiation token, Model Exchange refusal, FMU state replay."""

from __future__ import annotations

from ctypes import byref, c_bool, c_double, c_uint, c_void_p

import numpy as np
import pytest
from compliance_common import check, fmu_file
from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback

from pyfmu_wrapper import fmus

PAPER3 = ("TMDCVT", "MainStructure", "CoupledRig")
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
@pytest.mark.parametrize("fmu", PAPER3)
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
@pytest.mark.parametrize("fmu", PAPER3)
def test_fmi3_wrong_token_and_model_exchange_are_refused(fmu: str) -> None:
    inst = Fmu3(fmu, token="{00000000-0000-0000-0000-000000000000}")
    with pytest.raises(Exception, match="instantiate"):
        inst.instantiate()
    assert any(m[0] == ERROR and "instantiationToken" in m[1] for m in inst.messages)
    me = inst.f["fmi3InstantiateModelExchange"]
    msgs: list[bytes] = []
    cb = fmi3LogMessageCallback(lambda env, st, cat, msg: msgs.append(msg))
    assert not me(b"x", inst.md.guid.encode(), b"", False, False, None, cb)
    assert msgs and b"Co-Simulation only" in msgs[0]


@check("FMI 3.0 state replay")
@pytest.mark.parametrize("fmu", PAPER3)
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
@pytest.mark.parametrize("fmu", PAPER3)
def test_fmi3_random_call_sequences(fmu: str) -> None:
    from hypothesis import HealthCheck, settings
    from hypothesis.stateful import run_state_machine_as_test

    run_state_machine_as_test(_fmi3_machine(fmu), settings=settings(
        max_examples=15, stateful_step_count=30, deadline=None, derandomize=True,
        database=None, suppress_health_check=[HealthCheck.too_slow]))
