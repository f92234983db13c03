"""FMI 2.0 call-sequence conformance through fmpy's raw ctypes functions.

For every FMU, interface (CS, ME), reachable life state and FMI function: a call the
standard allows must succeed; a call it forbids must return fmi2Error with an error log
line naming the function, and must not crash or corrupt the instance (it is freed after).
"""

from __future__ import annotations

import pytest
from compliance_common import FMU_IDS, check
from fmi2_driver import (
    DISCARD,
    ERROR,
    MAY_DISCARD,
    REACHABLE,
    SPEC_MASKS,
    WARNING,
    Library,
    Raw,
    allowed,
)

CASES = [(i, k, s) for i in FMU_IDS for k in ("CS", "ME") for s in REACHABLE[k]]


@pytest.fixture(scope="module")
def libs() -> dict[str, Library]:
    return {i: Library.load(i) for i in FMU_IDS}


@check("call sequence")
@pytest.mark.parametrize("fmu,kind,state", CASES, ids=[f"{i}-{k}-{s}" for i, k, s in CASES])
def test_every_function_in_every_state(libs: dict[str, Library], fmu: str, kind: str,
                                       state: str) -> None:
    failures = []
    for name in SPEC_MASKS:
        inst = Raw(libs[fmu], kind)
        assert not inst.freed, f"fmi2Instantiate returned NULL: {inst.messages}"
        try:
            inst.drive(state)
            n_before = len(inst.messages)
            status = inst.valid_call(name, state)
            new = inst.messages[n_before:]
            if allowed(name, kind, state):
                limit = DISCARD if name in MAY_DISCARD else WARNING
                if status > limit:
                    failures.append(f"{name} allowed in {state} but returned {status}: {new}")
            else:
                errors = [m for m in new if m[0] == ERROR and name in m[2]]
                if status != ERROR:
                    failures.append(f"{name} forbidden in {state} but returned {status}")
                elif not errors:
                    failures.append(f"{name} returned fmi2Error without an error log line "
                                    f"naming it: {new}")
            # the instance must still answer (no corruption): reset is allowed everywhere
            st = inst.call("fmi2Reset")
            if st != 0:
                failures.append(f"fmi2Reset after {name} in {state} returned {st}")
        finally:
            inst.free()
    assert not failures, "\n".join(failures)


@check("call sequence")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_wrong_guid_gives_null_and_a_message(libs: dict[str, Library], fmu: str) -> None:
    for kind in ("CS", "ME"):
        inst = Raw(libs[fmu], kind, guid="{00000000-0000-0000-0000-000000000000}")
        assert inst.freed, "fmi2Instantiate accepted a wrong GUID"
        assert any(m[0] == ERROR and "GUID" in m[2] for m in inst.messages), inst.messages


@check("call sequence")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_logger_receives_categories(libs: dict[str, Library], fmu: str) -> None:
    declared = {c for c, _ in libs[fmu].md.logCategories} if isinstance(
        libs[fmu].md.logCategories[0], tuple) else {
        getattr(c, "name", c) for c in libs[fmu].md.logCategories}
    inst = Raw(libs[fmu], "CS", logging_on=True)
    try:
        inst.drive("stepComplete")
        inst.call("fmi2DoStep", 5.0, 1e-3, 1)  # wrong communication point -> error
        cats = {m[1] for m in inst.messages}
        assert "logSolver" in cats and "logStatusError" in cats, inst.messages
        assert cats <= declared, f"undeclared categories {cats - declared}"
        # debug logging off: no more logSolver lines, errors still reported
        assert inst.call("fmi2SetDebugLogging", 0, 0, None) == 0
        n = len(inst.messages)
        inst.do_step(1e-3)
        assert not inst.messages[n:], inst.messages[n:]
        from ctypes import c_char_p
        assert inst.call("fmi2SetDebugLogging", 1, 1, (c_char_p * 1)(b"noSuchCategory")) == ERROR
        assert inst.messages[-1][0] == ERROR and "noSuchCategory" in inst.messages[-1][2]
    finally:
        inst.free()


@check("call sequence")
@pytest.mark.parametrize("fmu", FMU_IDS)
@pytest.mark.parametrize("kind", ["CS", "ME"])
def test_terminate_reset_free_from_every_state(libs: dict[str, Library], fmu: str,
                                               kind: str) -> None:
    for state in REACHABLE[kind]:
        for seq in (["fmi2Terminate", "fmi2FreeInstance"], ["fmi2Reset", "again"],
                    ["fmi2FreeInstance"]):
            inst = Raw(libs[fmu], kind)
            inst.drive(state)
            try:
                for name in seq:
                    if name == "fmi2FreeInstance":
                        inst.free()
                    elif name == "again":
                        # after reset the instance is as new: a full run must work
                        inst.time = 0.0
                        inst.drive("terminated" if kind == "CS" else "eventMode")
                    else:
                        st = inst.call(name)
                        assert st in (0, ERROR), f"{name} in {state}: status {st}"
                        assert (st == 0) == allowed(name, kind, state), (name, state, st)
            finally:
                inst.free()
