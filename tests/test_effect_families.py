"""The effect families of the RigEffects FMU (docs/diagnosis.md, "The effect library"): the
shape parameters of each effect against independent oracles (CoupledRig with an equivalent
parameter, the closed-form laws evaluated here, an impact integrated here), the analytic
state Jacobian of every shape term against central differences of the FMU's own right-hand
side, and one-line errors naming each bad parameter (also in a deserialized FMU state).

The analytic Jacobian is what the FMU's Rosenbrock solver uses; it is not an FMI output, so
the module compiles a probe build of RigEffects that exports ``model_rhs`` next to the FMI
functions (same sources and flags, one extra translation unit)."""

from __future__ import annotations

import ctypes
import math
import struct
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy.integrate import solve_ivp

from build_tools import package, tables
from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis import steady_state as ss

NS = 8
CORE = ("x", "v", "relative_displacement", "relative_velocity")
OUTPUTS = ("a", "relative_force", "y", "inertance", "damping", "true_cvt_ratio")
STATE_SCALE = np.array([0.05, 1.0, 0.02, 0.5, 0.02, 0.5, 0.02, 0.5])
CONTACT = {"backlash_contact_stiffness": 2e5, "backlash_smoothing": 1.5e-4}
I_1, I_2, D_P = 0.00572, 0.01046, 0.06   # the FMU defaults (paper Sec 3), read back below

PROBE_C = r"""
#include "fmu_common.h"
__attribute__((visibility("default")))
void probe_rhs(void *comp, double t, const double *x, double *dx, double *J) {
    model_rhs((const ModelInstance *)comp, t, x, dx, J, NULL);
}
"""


@pytest.fixture(scope="module")
def probe_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """RigEffects.fmu with a library that also exports probe_rhs (the analytic Jacobian)."""
    out = tmp_path_factory.mktemp("probe")
    table = next(t for t in tables.all_models() if t.identifier == "RigEffects")
    gen = out / "gen"
    package.generate(table, gen)
    (out / "probe.c").write_text(PROBE_C)
    files = package.model_files(table)
    incs = sorted({str(f.parent) for f in files} | {str(gen), str(package.fmi_header_dir())})
    lib = out / f"RigEffects{package.shared_lib_suffix()}"
    cmd = ["gcc", *package.CFLAGS, "-shared", *[f"-I{d}" for d in incs],
           *[str(f) for f in files if f.suffix == ".c"], str(gen / "model_vars.c"),
           str(out / "probe.c"), "-o", str(lib), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    fmu = out / "RigEffects.fmu"
    with zipfile.ZipFile(fmus.fmu_path("RigEffects")) as src, zipfile.ZipFile(fmu, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename.startswith("binaries/") and item.filename.endswith(lib.suffix):
                data = lib.read_bytes()
            dst.writestr(item, data)
    return fmu


def _me(identifier: str, params: dict, ratio: float) -> fmus.Instance:
    inst = fmus.Instance(identifier, kind="ME")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set({**params, "cvt_ratio": ratio})
    inst.call(inst.fmu.enterInitializationMode)
    inst.call(inst.fmu.exitInitializationMode)
    inst.fmu.enterContinuousTimeMode()
    return inst


def _derivatives(inst: fmus.Instance, n: int, t: float, z: np.ndarray) -> np.ndarray:
    inst.fmu.setTime(t)
    full = (ctypes.c_double * n)(*z[:n], *([0.0] * (n - len(z[:n]))))
    inst.fmu.setContinuousStates(full, n)
    der = (ctypes.c_double * n)()
    inst.fmu.getDerivatives(der, n)
    return np.array(der)


@dataclass
class Rhs:
    """The probe's right-hand side f(z) at one time and its analytic Jacobian df/dz."""

    f: np.ndarray
    J: np.ndarray


def _probe(inst: fmus.Instance, t: float, z: np.ndarray, jacobian: bool = True) -> Rhs:
    fn = inst.fmu.dll.probe_rhs
    fn.restype = None
    fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(ctypes.c_double),
                   ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double)]
    x = (ctypes.c_double * NS)(*z)
    dx = (ctypes.c_double * NS)()
    J = (ctypes.c_double * (NS * NS))() if jacobian else None
    fn(inst.fmu.component, t, x, dx, J)
    return Rhs(np.array(dx), np.array(J).reshape(NS, NS) if jacobian else np.zeros((NS, NS)))


def _fd_jacobian(inst: fmus.Instance, t: float, z: np.ndarray) -> np.ndarray:
    J = np.zeros((NS, NS))
    for j in range(NS):
        h = 1e-7 * (1e-3 + abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (_probe(inst, t, zp, False).f - _probe(inst, t, zm, False).f) / (2 * h)
    return J


# -- defaults ----------------------------------------------------------------------------

@pytest.mark.parametrize("ratio", [0.5283, 1.893])
def test_defaults_are_coupled_rig_bitwise(ratio: float) -> None:
    """All effects off, every shape parameter at its default: derivatives and outputs are
    CoupledRig's exactly (the nominal branch performs CoupledRig's operations)."""
    params = {"speed_rpm": 215.0}
    a, b = _me("CoupledRig", params, ratio), _me("RigEffects", params, ratio)
    rng = np.random.default_rng(8)
    try:
        for _ in range(30):
            z = rng.normal(size=4) * STATE_SCALE[:4]
            t = float(rng.uniform(0, 5))
            da, db = _derivatives(a, 4, t, z), _derivatives(b, NS, t, z)
            assert np.array_equal(db[:4], da)
            assert np.array_equal(b.get(*OUTPUTS[:5]), a.get(*OUTPUTS[:5]))
    finally:
        a.free()
        b.free()


# -- analytic Jacobian of every shape term -------------------------------------------------

JACOBIAN_CASES = {
    "belt exponent + damping": {"belt_mode_frequency": 70.0, "belt_ratio_exponent": 0.6,
                                "belt_damping_ratio": 0.08},
    "backlash + damped belt": {"backlash_half_gap": 5e-4, **CONTACT,
                               "belt_mode_frequency": 90.0, "belt_ratio_exponent": 1.3,
                               "belt_damping_ratio": 0.15},
    "restitution, rigid belt": {"backlash_half_gap": 5e-4, **CONTACT,
                                "backlash_restitution": 0.4},
    "restitution, elastic belt": {"backlash_half_gap": 5e-4, **CONTACT,
                                  "backlash_restitution": 0.7, "belt_mode_frequency": 80.0},
    "stribeck + viscous support": {"support_friction_force": 8.0,
                                   "support_friction_velocity": 0.02,
                                   "support_friction_static_ratio": 1.6,
                                   "support_friction_stribeck_velocity": 0.3,
                                   "support_friction_viscous": 12.0},
    "quadratic + softening spring": {"tmd_spring_quadratic": 0.003,
                                     "tmd_spring_hardening": -1.2e-4},
    "spring on the shaft branch": {"tmd_spring_quadratic": -0.01, "tmd_spring_hardening": 0.001,
                                   "belt_mode_frequency": 60.0, "belt_damping_ratio": 0.05},
    "ratio bias + belt": {"ratio_bias": 0.12, "ratio_offset": -0.02,
                          "belt_mode_frequency": 75.0, "belt_ratio_exponent": 1.0},
}
# the same cases with the shape parameters at their defaults: the terms must change J
SHAPE_PARAMS = ("belt_ratio_exponent", "belt_damping_ratio", "backlash_restitution",
              "support_friction_static_ratio", "support_friction_stribeck_velocity",
              "support_friction_viscous", "tmd_spring_quadratic", "tmd_spring_hardening",
              "ratio_bias")


@pytest.mark.parametrize("case", list(JACOBIAN_CASES))
def test_analytic_jacobian_matches_central_difference(probe_fmu: Path, case: str) -> None:
    """The solver's state Jacobian with each shape term on equals a central difference of the
    right-hand side (smooth laws: the TMD's 1e5 s/m friction sharpness is set to 0 here so
    the differences resolve the shape terms), and the shape term visibly changes it."""
    params = {"friction_force": 0.0, "damping_model": 1, **JACOBIAN_CASES[case]}
    base = {k: v for k, v in params.items() if k not in SHAPE_PARAMS}
    rng = np.random.default_rng(list(JACOBIAN_CASES).index(case))
    inst, ref = _me(str(probe_fmu), params, 1.3), _me(str(probe_fmu), base, 1.3)
    try:
        changed = 0.0
        for _ in range(6):
            z = rng.normal(size=NS) * STATE_SCALE
            z[4] = z[2] + rng.normal() * 6e-4     # rack and pinion near contact
            t = float(rng.uniform(0, 3))
            J = _probe(inst, t, z).J
            J_fd = _fd_jacobian(inst, t, z)
            scale = np.max(np.abs(J_fd), axis=1, keepdims=True)
            assert np.all(np.abs(J - J_fd) <= 1e-6 * np.abs(J_fd) + 1e-7 * scale), case
            changed = max(changed, float(np.max(np.abs(J - _probe(ref, t, z).J) / scale)))
        assert changed > 1e-4, f"{case}: the shape terms do not change the Jacobian"
    finally:
        inst.free()
        ref.free()


# -- physics oracles -------------------------------------------------------------------

def test_viscous_support_friction_is_main_damping() -> None:
    """support_friction_viscous c_s is CoupledRig with main damping C + c_s."""
    c_s, r = 35.0, 1.1
    rig = fmus.info("CoupledRig").start("main_damping")
    a = _me("CoupledRig", {"main_damping": rig + c_s}, r)
    b = _me("RigEffects", {"support_friction_viscous": c_s}, r)
    rng = np.random.default_rng(3)
    try:
        for _ in range(20):
            z = rng.normal(size=4) * STATE_SCALE[:4]
            t = float(rng.uniform(0, 5))
            assert np.allclose(_derivatives(b, NS, t, z)[:4], _derivatives(a, 4, t, z),
                               rtol=1e-10, atol=1e-12)
    finally:
        a.free()
        b.free()


def test_support_friction_law_with_stribeck_rise() -> None:
    """Without TMD, M (a_0 - a) is the support friction force: it follows
    (2/pi) atan(v/v_s) [F_s + (F_st - F_s) exp(-(v/v_st)^2)] + c_s v evaluated here."""
    F_s, ratio, v_s, v_st, c_s = 6.0, 1.8, 2e-3, 0.05, 4.0
    p = {"tmd_attached": False, "support_friction_force": F_s, "support_friction_velocity": v_s,
         "support_friction_static_ratio": ratio, "support_friction_stribeck_velocity": v_st,
         "support_friction_viscous": c_s}
    M = fmus.info("RigEffects").start("main_mass")
    a = _me("RigEffects", p, 1.0)
    a0 = _me("RigEffects", {"tmd_attached": False}, 1.0)
    try:
        for v in (-0.4, -0.06, -0.01, -1e-3, 2e-4, 0.004, 0.03, 0.07, 0.5):
            z = np.array([0.01, v, 0, 0, 0, 0, 0, 0])
            force = M * (_derivatives(a0, NS, 0.2, z)[1] - _derivatives(a, NS, 0.2, z)[1])
            law = (2 / math.pi) * math.atan(v / v_s) * (
                F_s + (ratio - 1) * F_s * math.exp(-(v / v_st) ** 2)) + c_s * v
            assert math.isclose(force, law, rel_tol=1e-9, abs_tol=1e-9)
    finally:
        a.free()
        a0.free()


def test_spring_terms_are_a_linear_spring_of_the_local_stiffness() -> None:
    """At a state with TMD travel u the spring force k u (1 + h2 u/U + h3 (u/U)^2) equals that
    of CoupledRig with stiffness k (1 + h2 u/U + h3 (u/U)^2) (U = 0.01 m): same derivatives."""
    h2, h3, r = 0.004, -1e-4, 1.4
    k = fmus.info("CoupledRig").start("tmd_stiffness")
    b = _me("RigEffects", {"tmd_spring_quadratic": h2, "tmd_spring_hardening": h3}, r)
    try:
        for u in (-0.3, -0.08, 0.004, 0.1, 0.35):
            z = np.array([0.01, 0.2, u, -0.3])
            x = u / 0.01
            a = _me("CoupledRig", {"tmd_stiffness": k * (1 + h2 * x + h3 * x * x)}, r)
            try:
                assert np.allclose(_derivatives(b, NS, 0.7, z)[:4], _derivatives(a, 4, 0.7, z),
                                   rtol=1e-10, atol=1e-12)
            finally:
                a.free()
    finally:
        b.free()


def test_ratio_bias_is_coupled_rig_at_biased_ratio() -> None:
    """ratio_bias beta at set ratio r (with ratio_offset delta) is the nominal rig at
    r (1 + delta) + beta, and true_cvt_ratio reports it."""
    r, delta, beta = 1.2, 0.03, -0.15
    a = _me("CoupledRig", {}, r * (1 + delta) + beta)
    b = _me("RigEffects", {"ratio_offset": delta, "ratio_bias": beta}, r)
    try:
        z = np.array([0.01, -0.2, 0.004, 0.3])
        assert np.allclose(_derivatives(b, NS, 0.3, z)[:4], _derivatives(a, 4, 0.3, z),
                           rtol=1e-12)
        assert math.isclose(b.get("true_cvt_ratio")[0], r * (1 + delta) + beta, rel_tol=1e-15)
        assert math.isclose(b.get("inertance")[0], a.get("inertance")[0], rel_tol=1e-14)
    finally:
        a.free()
        b.free()


def _belt_params(omega: float, alpha: float) -> dict:
    return {"belt_mode_frequency": omega, "belt_ratio_exponent": alpha}


@pytest.mark.parametrize("r,alpha,zeta", [(0.6, 2.0, 0.0), (1.7, 2.0, 0.2), (0.7, 0.5, 0.1),
                                           (1.5, 1.2, 0.35)])
def test_driven_shaft_follows_the_belt_law(r: float, alpha: float, zeta: float) -> None:
    """Belt only: the flywheel acceleration is (F_b - c_b q2')/I_b with the belt force
    F_b = k_b (u - q2) + c_bd (u' - q2'), evaluated here from the laws:
    k_b = (I_2/d_p^2) omega_b^2 r^alpha, c_bd = 2 zeta sqrt(k_b I_b), I_b = r^2 I_2/d_p^2,
    c_b = c_I I_b (fitted damping)."""
    omega = 70.0
    c_I = fmus.info("RigEffects").start("c_I")
    I_b = r * r * I_2 / D_P**2
    k_b = I_2 / D_P**2 * omega**2 * r**alpha
    c_bd = 2 * zeta * math.sqrt(k_b * I_b)
    inst = _me("RigEffects", {"belt_mode_frequency": omega, "belt_ratio_exponent": alpha,
                              "belt_damping_ratio": zeta}, r)
    rng = np.random.default_rng(9)
    try:
        for _ in range(10):
            z = rng.normal(size=NS) * STATE_SCALE
            z[4:6] = 0.0
            u, w, q2, p2 = z[2], z[3], z[6], z[7]
            law = (k_b * (u - q2) + c_bd * (w - p2) - c_I * I_b * p2) / I_b
            assert math.isclose(_derivatives(inst, NS, 0.1, z)[7], law, rel_tol=1e-11,
                                abs_tol=1e-9 * abs(k_b * 0.02 / I_b))
    finally:
        inst.free()


@pytest.mark.parametrize("r0,r1", [(1.2, 0.7), (0.8, 1.7)])
def test_belt_exponent_zero_matches_todays_law_at_one_ratio(r0: float, r1: float) -> None:
    """alpha = 0 with omega_b' = omega_b r0 gives the driven-shaft belt stiffness (alpha = 2) at r0:
    the same derivatives there, different ones at another ratio."""
    omega = 80.0
    rng = np.random.default_rng(4)
    z = rng.normal(size=NS) * STATE_SCALE
    z[4:6] = 0.0                       # no backlash: the inerter DOF is at rest
    for r, same in ((r0, True), (r1, False)):
        a = _me("RigEffects", _belt_params(omega, 2.0), r)
        b = _me("RigEffects", _belt_params(omega * r0, 0.0), r)
        try:
            da, db = _derivatives(a, NS, 0.4, z), _derivatives(b, NS, 0.4, z)
            assert np.allclose(da, db, rtol=1e-12, atol=1e-12) == same
        finally:
            a.free()
            b.free()


def test_belt_exponent_zero_steady_state() -> None:
    """The same as a steady state: alpha = 0 with omega_b r0 has the alpha = 2 amplitude at r0
    (solver tolerance) and a different one at another ratio (> 1 %)."""
    omega, r0, r1, speed = 60.0, 1.2, 1.8, 200.0
    kw = dict(identifier="RigEffects", options=ss.SteadyStateOptions(rtol=1e-7))
    amp = {}
    for r in (r0, r1):
        amp[r] = [ss.steady_state(speed, r, p, **kw).amplitude_m
                  for p in (_belt_params(omega, 2.0), _belt_params(omega * r0, 0.0))]
    assert math.isclose(amp[r0][0], amp[r0][1], rel_tol=1e-5)
    assert abs(math.log(amp[r1][1] / amp[r1][0])) > 0.01


def _effective_mass(params: dict, r: float) -> float:
    m = fmus.info("RigEffects").start("tmd_mass")
    Ip = I_1 / D_P**2 + (0.0 if params.get("belt_mode_frequency", 0.0) > 0 else
                         r * r * I_2 / D_P**2)
    return m * Ip / (m + Ip)


def _impact_restitution(c: float, k: float, m: float) -> float:
    """Restitution of a linear spring-dashpot impact, integrated: m s'' = -k s - c s' from
    s = 0, s' = 1 until the contact opens (s back to 0)."""
    def opened(_t: float, y: np.ndarray) -> float:
        return y[0]
    opened.terminal, opened.direction = True, -1
    sol = solve_ivp(lambda _t, y: [y[1], -(k * y[0] + c * y[1]) / m],
                    (0, 100 * math.sqrt(m / k)), [0.0, 1.0], events=opened, rtol=1e-11,
                    atol=1e-14)
    return -float(sol.y_events[0][0][1]) if len(sol.y_events[0]) else 0.0


@pytest.mark.parametrize("e,belt", [(0.3, 0.0), (0.8, 0.0), (0.55, 80.0), (1.0, 0.0)])
def test_restitution_sets_the_contact_damping(e: float, belt: float) -> None:
    """backlash_restitution e is the FMU with the contact damping c_c that makes an impact of
    the contact stiffness on the effective mass rebound with e (integrated here)."""
    r = 1.5
    base = {"backlash_half_gap": 5e-4, **CONTACT, "belt_mode_frequency": belt}
    k_c, m_eff = CONTACT["backlash_contact_stiffness"], _effective_mass(base, r)
    assert (I_1, I_2, D_P) == tuple(fmus.info("RigEffects").start(n) for n in
                                    ("inertia_drive", "inertia_driven", "pinion_diameter"))
    # c_c from e by bisection on the integrated impact (e falls as c rises)
    lo, hi = 0.0, 2.0 * math.sqrt(k_c * m_eff)
    for _ in range(60 if e < 1.0 else 0):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _impact_restitution(mid, k_c, m_eff) > e else (lo, mid)
    c_c = 0.5 * (lo + hi) if e < 1.0 else 0.0
    a = _me("RigEffects", {**base, "backlash_contact_damping": c_c}, r)
    b = _me("RigEffects", {**base, "backlash_restitution": e}, r)
    rng = np.random.default_rng(6)
    try:
        for _ in range(10):
            z = rng.normal(size=NS) * STATE_SCALE
            z[4] = z[2] + rng.normal() * 6e-4
            t = float(rng.uniform(0, 3))
            assert np.allclose(_derivatives(b, NS, t, z), _derivatives(a, NS, t, z),
                               rtol=1e-7, atol=1e-9)
    finally:
        a.free()
        b.free()


# -- bad values ------------------------------------------------------------------------

BAD = [
    ("belt_ratio_exponent", {"belt_ratio_exponent": 2.5}),
    ("belt_ratio_exponent", {"belt_ratio_exponent": -0.1}),
    ("belt_damping_ratio", {"belt_damping_ratio": -0.2}),
    ("backlash_restitution", {"backlash_restitution": 1.2}),
    ("backlash_restitution", {"backlash_restitution": 0.5, "backlash_contact_damping": 100.0}),
    ("support_friction_viscous", {"support_friction_viscous": -1.0}),
    ("support_friction_static_ratio", {"support_friction_static_ratio": 0.9}),
    ("support_friction_stribeck_velocity", {"support_friction_stribeck_velocity": 0.0}),
    ("tmd_spring_quadratic", {"tmd_spring_quadratic": 0.2}),
    ("tmd_spring_hardening", {"tmd_spring_hardening": -0.02}),
    ("ratio_bias", {"ratio_bias": -0.6}),
]


@pytest.mark.parametrize("name,params", BAD)
def test_bad_value_is_an_error_naming_the_parameter(name: str, params: dict) -> None:
    """A bad value (out of range, or in conflict with another parameter) fails setting or
    initialization with one error line that names the parameter."""
    inst = fmus.Instance("RigEffects", kind="ME")
    try:
        with pytest.raises(fmus.FmuError) as exc:
            inst.fmu.setupExperiment(startTime=0.0)
            inst.set(params)
            inst.call(inst.fmu.enterInitializationMode)
            inst.call(inst.fmu.exitInitializationMode)
        errors = inst.messages.errors()
        assert errors and name in errors[-1] and "\n" not in errors[-1], errors
        assert name in str(exc.value)
    finally:
        inst.fmu.freeInstance()


@pytest.mark.parametrize("name,good,bad", [
    ("support_friction_stribeck_velocity", 0.0123, 0.0),
    ("support_friction_static_ratio", 1.25, 0.75),
    ("tmd_spring_quadratic", 0.00371, 0.4),
    ("backlash_restitution", 0.625, 1.5),
])
def test_deserialized_state_with_bad_parameter_is_rejected(name: str, good: float,
                                                           bad: float) -> None:
    """An FMU state whose bytes hold a bad effect parameter is refused by
    fmi2DeSerializeFMUstate with an error naming the parameter; the good bytes load."""
    inst = fmus.Instance("RigEffects", kind="CS")
    try:
        inst.initialize({name: good})
        blob = bytes(inst.fmu.serializeFMUstate(inst.fmu.getFMUstate()))
        packed = struct.pack("=d", good)
        assert blob.count(packed) == 1
        state = inst.fmu.deSerializeFMUstate(blob)
        inst.fmu.freeFMUstate(state)
        broken = blob.replace(packed, struct.pack("=d", bad))
        with pytest.raises(FMICallException):
            inst.fmu.deSerializeFMUstate(broken)
        assert name in inst.messages.errors()[-1]
    finally:
        inst.free()


def test_probe_library_is_the_fmu() -> None:
    """The probe build compiles the FMU's own sources (nothing else but probe.c): the FMU's
    modelDescription lists the same sources the probe compiles."""
    table = next(t for t in tables.all_models() if t.identifier == "RigEffects")
    names = {p.name for p in package.model_files(table) if p.suffix == ".c"}
    with zipfile.ZipFile(fmus.fmu_path("RigEffects")) as z:
        shipped = {Path(n).name for n in z.namelist() if n.startswith("sources/")
                   and n.endswith(".c")}
    assert names | {"model_vars.c"} == shipped
