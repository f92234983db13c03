"""Hostile inputs to the FMU-state functions, non-finite results and communication points,
through the raw FMI 2.0 functions (fmi2_driver): states of another model, crafted serialized
states (counts, indices, life-cycle state, non-finite values), parameters and states that
overflow, communication points that are not the FMU's time. Every case must be answered
with fmi2Error (or fmi2Discard) and a log message naming the cause, and leave the instance
usable; the FMI 3.0 variants get the time, life-cycle and foreign-state cases.
test_compliance_fuzz.py runs this module against the ASan+UBSan build too."""

from __future__ import annotations

import ctypes
import math
import struct
from ctypes import byref, c_bool, c_double, c_int, c_size_t, c_uint, c_void_p
from pathlib import Path

import pytest
from compliance_common import FMU_IDS, check, fmu_file
from fmi2_driver import DISCARD, ERROR, OK, WARNING, Library, Raw
from test_compliance_fmi3 import Fmu3

LIFE_OFFSET = 48  # InstanceState: magic, size, guid[40], life


@pytest.fixture(scope="module")
def libs() -> dict[str, Library]:
    return {i: Library.load(i) for i in FMU_IDS}


def _errors(raw: Raw) -> list[str]:
    return [m for s, _, m in raw.messages if s >= DISCARD]


def _get_state(raw: Raw) -> c_void_p:
    s = c_void_p()
    assert raw.call("fmi2GetFMUstate", byref(s)) == OK
    return s


def _serialize(raw: Raw, s: c_void_p) -> bytes:
    n = c_size_t()
    assert raw.call("fmi2SerializedFMUstateSize", s, byref(n)) == OK
    buf = (ctypes.c_char * n.value)()
    assert raw.call("fmi2SerializeFMUstate", s, buf, n) == OK
    return bytes(buf)


def _deserialize(raw: Raw, data: bytes) -> tuple[int, c_void_p]:
    s = c_void_p()
    buf = (ctypes.c_char * len(data)).from_buffer_copy(data)
    return raw.call("fmi2DeSerializeFMUstate", buf, len(data), byref(s)), s


def _set_integer(raw: Raw, vr: int, value: int) -> int:
    return raw.call("fmi2SetInteger", (c_uint * 1)(vr), 1, (c_int * 1)(value))


def _offset_by_diff(a: bytes, b: bytes) -> int:
    """The first byte where two otherwise equal serializations differ, aligned to 4."""
    assert len(a) == len(b)
    diff = [i for i in range(len(a)) if a[i] != b[i]]
    assert diff, "the serializations do not differ"
    return diff[0] & ~3


# ---- finding: states of another model ----------------------------------------------------

def _pairs() -> list[str]:
    """"A<-B": B's state handed to A; each FMU is A twice and B at least once."""
    ids = list(FMU_IDS)
    return [f"{a}<-{ids[(k + d) % len(ids)]}" for k, a in enumerate(ids) for d in (1, 2)
            if len(ids) > d]


@check("foreign FMU state rejected")
@pytest.mark.parametrize("pair", _pairs())
def test_foreign_state_rejected(libs: dict[str, Library], pair: str) -> None:
    a, b = (Raw(libs[i], "CS") for i in pair.split("<-"))
    try:
        a.drive("stepComplete")
        b.drive("stepComplete")
        foreign = _get_state(b)
        data = _serialize(b, foreign)
        for name, args in [("fmi2GetFMUstate", (byref(c_void_p(foreign.value)),)),
                           ("fmi2SetFMUstate", (foreign,)),
                           ("fmi2SerializedFMUstateSize", (foreign, byref(c_size_t()))),
                           ("fmi2SerializeFMUstate", (foreign, (ctypes.c_char * 65536)(),
                                                      65536)),
                           ("fmi2FreeFMUstate", (byref(c_void_p(foreign.value)),))]:
            n = len(a.messages)
            assert a.call(name, *args) == ERROR, name
            assert any("another model" in m or "not an FMU state" in m
                       for _, _, m in a.messages[n:]), (name, a.messages[n:])
        st, _ = _deserialize(a, data)
        assert st == ERROR
        # the foreign state is intact and still B's
        assert b.call("fmi2SetFMUstate", foreign) == OK
        assert b.call("fmi2FreeFMUstate", byref(foreign)) == OK
        assert a.do_step(1e-3) == OK
    finally:
        a.free()
        b.free()


# ---- finding: crafted serialized states --------------------------------------------------

def _crafted_cases(raw: Raw, lib: Library) -> list[tuple[str, bytes, str]]:
    """(description, bytes, field the message must name) for CVTController."""
    s = _get_state(raw)
    base = _serialize(raw, s)
    raw.call("fmi2FreeFMUstate", byref(s))
    cases = [("life = 0", base[:LIFE_OFFSET] + struct.pack("<i", 0) + base[LIFE_OFFSET + 4:],
              "life"),
             ("life = 3 (two bits)", base[:LIFE_OFFSET] + struct.pack("<i", 3) +
              base[LIFE_OFFSET + 4:], "life")]
    # field offsets: a fresh instance's state with one variable changed
    probe = Raw(lib, "CS")
    try:
        s0 = _serialize(probe, _get_state(probe))
        for name, value, bad in [("ratio_table_points", 1_000_000, "ratio_table_points"),
                                 ("period_window", -3, "period_window")]:
            vr = lib.vr(name)
            start = int(next(v.start for v in lib.md.modelVariables if v.name == name))
            assert _set_integer(probe, vr, start - 1) == OK
            off = _offset_by_diff(s0, _serialize(probe, _get_state(probe)))
            assert _set_integer(probe, vr, start) == OK
            cases.append((f"{name} = {value}", base[:off] + struct.pack("<i", value) +
                          base[off + 4:], bad))
    finally:
        probe.free()
    # a double output: located by its value in the stepped state
    vr = lib.vr("estimated_speed_rpm")
    st, (speed,) = raw.get_real(vr)
    assert st == OK and speed > 0.0, "the controller did not lock"
    packed = struct.pack("<d", speed)
    assert base.count(packed) >= 1
    off = base.index(packed)
    for bad_value in (math.nan, math.inf):
        cases.append((f"estimated_speed_rpm = {bad_value}",
                      base[:off] + struct.pack("<d", bad_value) + base[off + 8:],
                      "estimated_speed_rpm"))
    return cases


@check("crafted FMU state rejected")
def test_crafted_cvtcontroller_states_rejected(libs: dict[str, Library]) -> None:
    if "CVTController" not in libs:
        pytest.skip("no CVTController FMU")
    lib = libs["CVTController"]
    raw = Raw(lib, "CS")
    try:
        raw.drive("stepComplete")
        vr_in = lib.vr("main_displacement")
        for _ in range(400):  # a 2 Hz displacement: the estimate locks
            assert raw.set_real({vr_in: 0.01 * math.sin(4.0 * math.pi * raw.time)}) == OK
            assert raw.do_step(5e-3) == OK
        before = _serialize(raw, _get_state(raw))
        for what, data, name in _crafted_cases(raw, lib):
            n = len(raw.messages)
            st, s = _deserialize(raw, data)
            assert st == ERROR, what
            assert not s.value, what
            assert any(name in m for m in _errors(raw)[-3:]) and len(raw.messages) > n, \
                (what, raw.messages[n:])
            # the instance is unchanged and still steps
            assert _serialize(raw, _get_state(raw)) == before, what
        assert raw.do_step(5e-3) == OK
        assert raw.call("fmi2Reset") == OK
    finally:
        raw.free()


@check("crafted FMU state rejected")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_state_memory_tampered_rejected_by_set(libs: dict[str, Library], fmu: str) -> None:
    """A state block altered in memory (life-cycle state 0) is refused by SetFMUstate and
    the instance can still be reset."""
    raw = Raw(libs[fmu], "CS")
    try:
        raw.drive("stepComplete")
        s = _get_state(raw)
        ctypes.memmove(s.value + LIFE_OFFSET, struct.pack("<i", 0), 4)
        assert raw.call("fmi2SetFMUstate", s) == ERROR
        assert any("life" in m for m in _errors(raw))
        assert raw.call("fmi2FreeFMUstate", byref(s)) == OK
        assert raw.call("fmi2Reset") == OK
    finally:
        raw.free()


# ---- finding: non-finite results ---------------------------------------------------------

@check("non-finite results are errors")
def test_overflowing_parameter_is_not_ok(libs: dict[str, Library]) -> None:
    if "TMDCVT" not in libs:
        pytest.skip("no TMDCVT FMU")
    lib = libs["TMDCVT"]
    raw = Raw(lib, "CS")
    try:
        assert raw.set_real({lib.vr("tmd_mass"): 1e308}) == OK
        raw.drive("initializationMode")
        assert raw.call("fmi2ExitInitializationMode") <= WARNING
        outs = [v.valueReference for v in lib.variables(causality="output")
                if v.type == "Real"]
        for _ in range(5):
            st = raw.do_step(1e-3)
            if st != OK:
                break
            st_get, values = raw.get_real(*outs)
            assert st_get != OK or all(map(math.isfinite, values)), values
        assert st in (ERROR, DISCARD)
        assert any("not finite" in m for m in _errors(raw)), raw.messages[-3:]
    finally:
        raw.free()


@check("non-finite results are errors")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_overflowing_me_states_give_no_ok_non_finite(libs: dict[str, Library],
                                                     fmu: str) -> None:
    raw = Raw(libs[fmu], "ME")
    try:
        raw.drive("continuousTimeMode")
        nx = raw.nx
        for value in (1e308, -1e308):
            x = (c_double * nx)(*[value] * nx)
            assert raw.call("fmi2SetContinuousStates", x, nx) == OK
            dx = (c_double * nx)()
            st = raw.call("fmi2GetDerivatives", dx, nx)
            if st <= WARNING:
                assert all(map(math.isfinite, dx)), list(dx)
            else:
                assert st == ERROR and any("not finite" in m for m in _errors(raw))
            outs = [v.valueReference for v in raw.lib.variables(causality="output")
                    if v.type == "Real"]
            st, values = raw.get_real(*outs)
            assert st != OK or all(map(math.isfinite, values)), values
    finally:
        raw.free()


@check("non-finite results are errors")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_overflowing_directional_derivative_is_an_error(libs: dict[str, Library],
                                                        fmu: str) -> None:
    """A seed of 1e308 on every state overflows the directional derivative of a state
    derivative that depends on several states: never OK with a non-finite value."""
    raw = Raw(libs[fmu], "ME")
    try:
        raw.drive("continuousTimeMode")
        md = raw.lib.md
        unknown = [d.variable.valueReference for d in md.derivatives]
        known = [d.variable.derivative.valueReference for d in md.derivatives]
        n, m = len(unknown), len(known)
        seed = (c_double * m)(*[1e308] * m)
        out = (c_double * n)()
        st = raw.call("fmi2GetDirectionalDerivative", (c_uint * n)(*unknown), n,
                      (c_uint * m)(*known), m, seed, out)
        if st <= WARNING:
            assert all(map(math.isfinite, out)), list(out)
        else:
            assert st == ERROR and any("not finite" in m for m in _errors(raw)), raw.messages
    finally:
        raw.free()


# ---- finding: communication points ------------------------------------------------------

def _at(lib: Library, t0: float) -> Raw:
    raw = Raw(lib, "CS")
    from ctypes import c_double as d
    assert raw.call("fmi2SetupExperiment", 0, d(0.0), d(t0), 0, d(0.0)) == OK
    assert raw.call("fmi2EnterInitializationMode") == OK
    assert raw.call("fmi2ExitInitializationMode") <= WARNING
    raw.time = t0
    return raw


@check("communication point checked")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_communication_point_gap_rejected(libs: dict[str, Library], fmu: str) -> None:
    raw = _at(libs[fmu], 1e7)
    try:
        # a 5 ms gap at t = 1e7 is not rounding
        st = raw.call("fmi2DoStep", c_double(1e7 + 5e-3), c_double(1e-3), 1)
        assert st == ERROR and any("does not match" in m for m in _errors(raw))
        # rounding of the importer's time sum (one ulp) is accepted
        assert raw.call("fmi2DoStep", c_double(math.nextafter(1e7, 2e7)), c_double(1e-3),
                        1) == OK
    finally:
        raw.free()


@check("communication point checked")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_step_that_cannot_advance_time_rejected(libs: dict[str, Library], fmu: str) -> None:
    raw = _at(libs[fmu], 1e300)
    try:
        st = raw.call("fmi2DoStep", c_double(1e300), c_double(1e-3), 1)
        assert st == ERROR and any("does not advance" in m for m in _errors(raw))
        assert raw.call("fmi2Reset") == OK
    finally:
        raw.free()


def test_pairs_cover_every_fmu() -> None:
    assert {i for p in _pairs() for i in p.split("<-")} == set(FMU_IDS)


# ---- the same through the FMI 3.0 variants ----------------------------------------------

def _fmi3_ids() -> list[str]:
    return [i for i in FMU_IDS if Path(fmu_file(i, 3)).exists()]


def _fmi3_at(fmu: str, t0: float) -> Fmu3:
    f = Fmu3(fmu)
    f.instantiate()
    c = f.slave.component
    assert f.f["fmi3EnterInitializationMode"](c, False, 0.0, t0, False, 0.0) == OK
    assert f.f["fmi3ExitInitializationMode"](c) <= WARNING
    return f


def _fmi3_step(f: Fmu3, t0: float, h: float) -> int:
    b1, b2, b3, t = c_bool(), c_bool(), c_bool(), c_double()
    return f.f["fmi3DoStep"](f.slave.component, c_double(t0), c_double(h), True, byref(b1),
                             byref(b2), byref(b3), byref(t))


@check("FMI 3.0 hardening")
@pytest.mark.parametrize("fmu", _fmi3_ids())
def test_fmi3_communication_points_and_states(fmu: str) -> None:
    f = _fmi3_at(fmu, 1e7)
    try:
        assert _fmi3_step(f, 1e7 + 5e-3, 1e-3) == ERROR
        assert any("does not match" in m for _, m in f.messages)
        assert _fmi3_step(f, 1e7, 1e-3) == OK
        c = f.slave.component
        s = c_void_p()
        assert f.f["fmi3GetFMUState"](c, byref(s)) == OK
        n = c_size_t()
        assert f.f["fmi3SerializedFMUStateSize"](c, s, byref(n)) == OK
        buf = (ctypes.c_uint8 * n.value)()
        assert f.f["fmi3SerializeFMUState"](c, s, buf, n) == OK
        data = bytes(buf)
        for off, value, name in [(LIFE_OFFSET, 0, "life"), (LIFE_OFFSET, 1 << 3, "life")]:
            bad = data[:off] + struct.pack("<i", value) + data[off + 4:]
            s2 = c_void_p()
            assert f.f["fmi3DeserializeFMUState"](
                c, (ctypes.c_uint8 * len(bad)).from_buffer_copy(bad), len(bad),
                byref(s2)) == ERROR
            assert not s2.value and any(name in m for _, m in f.messages[-2:])
        assert f.f["fmi3FreeFMUState"](c, byref(s)) == OK
    finally:
        f.slave.freeInstance()
    f = _fmi3_at(fmu, 1e300)
    try:
        assert _fmi3_step(f, 1e300, 1e-3) == ERROR
        assert any("does not advance" in m for _, m in f.messages)
    finally:
        f.slave.freeInstance()


@check("FMI 3.0 hardening")
def test_fmi3_foreign_state_rejected() -> None:
    ids = _fmi3_ids()
    if len(ids) < 2:
        pytest.skip("fewer than two FMI 3.0 FMUs")
    a, b = _fmi3_at(ids[0], 0.0), _fmi3_at(ids[1], 0.0)
    try:
        ca, cb = a.slave.component, b.slave.component
        foreign = c_void_p()
        assert b.f["fmi3GetFMUState"](cb, byref(foreign)) == OK
        assert a.f["fmi3GetFMUState"](ca, byref(c_void_p(foreign.value))) == ERROR
        assert a.f["fmi3SetFMUState"](ca, foreign) == ERROR
        assert a.f["fmi3SerializedFMUStateSize"](ca, foreign, byref(c_size_t())) == ERROR
        assert a.f["fmi3SerializeFMUState"](ca, foreign, (ctypes.c_uint8 * 65536)(),
                                            65536) == ERROR
        assert a.f["fmi3FreeFMUState"](ca, byref(c_void_p(foreign.value))) == ERROR
        assert any("another model" in m for _, m in a.messages)
        assert b.f["fmi3FreeFMUState"](cb, byref(foreign)) == OK
    finally:
        a.slave.freeInstance()
        b.slave.freeInstance()
