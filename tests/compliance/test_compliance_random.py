"""Property-based random FMI call sequences (hypothesis stateful testing): whatever an
importer calls, in whatever order and with whatever arguments, the FMU never crashes,
always returns a legal status, and logs a message for every error."""

from __future__ import annotations

import math
from ctypes import byref, c_double

from compliance_common import FMU_IDS, InstanceMachine, check
from fmi2_driver import DISCARD, ERROR, FATAL, OK, SPEC_MASKS, Library, Raw
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

_LIBS: dict[str, Library] = {}

WEIRD_REALS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                        st.sampled_from([0.0, -0.0, 1.0, 1e-3, -1e-3, 1e300, -1e300,
                                         math.nan, math.inf]))


def machine_for(fmu: str) -> type[RuleBasedStateMachine]:
    class FmiCalls(InstanceMachine):
        def __init__(self) -> None:
            super().__init__()
            if fmu not in _LIBS:
                _LIBS[fmu] = Library.load(fmu)
            self.lib = _LIBS[fmu]
            self.inst: Raw | None = None
            self.kind = "CS"
            self.n_seen = 0
            self.last_status = OK

        def _check(self, status: int) -> None:
            assert self.inst is not None
            assert OK <= status <= FATAL and status != FATAL, f"illegal status {status}"
            new = self.inst.messages[self.n_seen:]
            self.n_seen = len(self.inst.messages)
            if status in (ERROR, DISCARD):
                assert any(m[0] == status for m in new), \
                    f"status {status} without a log message of that status: {new}"
            self.last_status = status

        @precondition(lambda self: self.inst is None)
        @rule(kind=st.sampled_from(["CS", "ME"]), logging=st.booleans())
        def instantiate(self, kind: str, logging: bool) -> None:
            self.inst = Raw(self.lib, kind, logging_on=logging)
            assert not self.inst.freed
            self.kind, self.n_seen = kind, 0

        @precondition(lambda self: self.inst is not None)
        @rule(name=st.sampled_from(sorted(SPEC_MASKS)))
        def call_function(self, name: str) -> None:
            assert self.inst is not None
            # the arguments are valid; the life state is whatever the sequence made it
            self._check(self.inst.valid_call(name, state="random"))

        @precondition(lambda self: self.inst is not None)
        @rule(which=st.integers(0, 200), value=WEIRD_REALS)
        def set_real_anything(self, which: int, value: float) -> None:
            assert self.inst is not None
            self._check(self.inst.set_real({which: value}))

        @precondition(lambda self: self.inst is not None)
        @rule(which=st.integers(0, 200))
        def get_real_anything(self, which: int) -> None:
            assert self.inst is not None
            self._check(self.inst.get_real(which)[0])

        @precondition(lambda self: self.inst is not None)
        @rule(t=WEIRD_REALS, h=WEIRD_REALS)
        def do_step_anything(self, t: float, h: float) -> None:
            assert self.inst is not None
            self._check(self.inst.call("fmi2DoStep", c_double(t), c_double(h), 0))

        @precondition(lambda self: self.inst is not None)
        @rule(t=WEIRD_REALS)
        def set_time_anything(self, t: float) -> None:
            assert self.inst is not None
            self._check(self.inst.call("fmi2SetTime", c_double(t)))

        @invariant()
        def still_answers(self) -> None:
            # a harmless query always gets a legal answer
            if self.inst is not None:
                value = c_double()
                self._check(self.inst.call("fmi2GetRealStatus", 2, byref(value)))

        def teardown(self) -> None:
            if self.inst is not None:
                # reset works from wherever the sequence ended, and a full run follows
                assert self.inst.call("fmi2Reset") == OK
                self.inst.time = 0.0
                self.inst.drive("eventMode" if self.kind == "ME" else "stepComplete")
                self.inst.free()

    FmiCalls.__name__ = f"FmiCalls_{fmu}"
    return FmiCalls


SETTINGS = settings(max_examples=40, stateful_step_count=40, deadline=None,
                    derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

for _fmu in FMU_IDS:
    _cls = machine_for(_fmu)
    _test = SETTINGS(_cls).TestCase
    _test.runTest = check("random call sequences")(_test.runTest)
    _test.fmu_id = _fmu
    globals()[f"TestRandomCalls_{_fmu}"] = _test
del _test, _cls
