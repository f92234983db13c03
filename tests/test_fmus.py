"""The FMUs (TMDCVT, MainStructure, CoupledRig in detail) — validity, physics against
independent oracles, FMU state, bad input, sources/ rebuild, reproducible packaging."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu, validate_model_description

from pyfmu_wrapper import fmus
from tests.reference import oracle

IDS = fmus.FMU_IDS


def coupled_run(inst: fmus.Instance, t_end: float, h: float, name: str = "x") -> np.ndarray:
    vr = inst.vr(name)
    n = int(round(t_end / h))
    out = np.empty(n + 1)
    out[0] = inst.fmu.getReal([vr])[0]
    for i in range(n):
        inst.fmu.doStep(i * h, h)
        out[i + 1] = inst.fmu.getReal([vr])[0]
    return out


@pytest.mark.parametrize("ident", IDS)
def test_fmpy_validation_has_no_problems(ident: str) -> None:
    path = fmus.fmu_path(ident)
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path), validate=False)
    assert validate_model_description(md, validate_variable_names=True,
                                      validate_model_structure=True) == []
    cs, me = md.coSimulation, md.modelExchange
    for iface in (cs, me):
        assert iface.modelIdentifier == ident
        assert iface.canGetAndSetFMUstate and iface.canSerializeFMUstate
        assert iface.providesDirectionalDerivative
    assert cs.canHandleVariableCommunicationStepSize


def test_model_structure_dependencies_are_exact() -> None:
    md = read_model_description(str(fmus.fmu_path("TMDCVT")))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["inertance"] == ["cvt_ratio"]
    assert deps["relative_force"] == sorted(["base_acceleration", "cvt_ratio",
                                             "relative_displacement", "relative_velocity"])
    md = read_model_description(str(fmus.fmu_path("MainStructure")))
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert "tmd_force" in deps["a"] and "tmd_force" not in deps["x"]
    assert deps["excitation_force"] == ["time"]


@pytest.mark.parametrize("ident,start", [
    ("TMDCVT", "cvt_ratio 1.2 base_acceleration 0.5"),
    ("MainStructure", "speed_rpm 200 crank_amplitude 0.02"),
    ("CoupledRig", "speed_rpm 220 cvt_ratio 1.3897"),
])
def test_fmpy_simulate_command_line(ident: str, start: str, tmp_path: Path) -> None:
    out = tmp_path / "out.csv"
    cmd = [sys.executable, "-m", "fmpy", "simulate", str(fmus.fmu_path(ident)),
           "--stop-time", "2", "--output-interval", "0.01", "--start-values", *start.split(),
           "--output-file", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert len(data) == 201
    assert np.all(np.isfinite(data.view((float, len(data.dtype.names)))))


@pytest.fixture(scope="module")
def rig_reference():
    """scipy Radau (rtol 1e-10) of eqs 12-13 over 10 s at 220 rpm, I = 7.2 kg."""
    r = oracle.ratio_for(7.2)
    f, jac = oracle.rig_rhs(220.0, r)
    from scipy.integrate import solve_ivp

    sol = solve_ivp(f, (0, 10.0), [0, 0, 0, 0], method="Radau", rtol=1e-10, atol=1e-13,
                    jac=jac, dense_output=True)
    assert sol.success
    return r, sol


@pytest.mark.slow
@pytest.mark.parametrize("h", [1e-3, 0.05])
def test_coupled_rig_matches_scipy_radau(rig_reference, h: float) -> None:
    r, sol = rig_reference
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 220.0})
        x = coupled_run(inst, 10.0, h)
    t = np.arange(len(x)) * h
    ref = sol.sol(t)[0]
    assert np.max(np.abs(ref)) > 0.01  # a real response, not a trivially small one
    assert np.max(np.abs(x - ref)) < 1e-6


@pytest.mark.slow
def test_coupled_rig_accurate_for_a_whole_period_step(rig_reference) -> None:
    r, sol = rig_reference
    h = 60.0 / 220.0  # one forcing period per communication step
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 220.0})
        x = coupled_run(inst, 36 * h, h)
    t = np.arange(len(x)) * h
    assert np.max(np.abs(x - sol.sol(t)[0])) < 1e-6


def test_tmdcvt_on_moving_base_matches_scipy() -> None:
    """TMDCVT alone, base acceleration a(t) = -X w^2 cos(w t) with input derivatives,
    against eq 13 integrated in absolute coordinates with the base motion prescribed."""
    X, s, I = 0.01, 210.0, 5.2
    w = oracle.omega(s)
    r = oracle.ratio_for(I)
    p = oracle.PAPER
    m, k, c, d, sig = p["m"], p["k"], oracle.damping(r), p["d"], p["sigma"]

    def f(t, z):
        y, vy = z
        x, vx, ax = X * math.cos(w * t), -X * w * math.sin(w * t), -X * w * w * math.cos(w * t)
        g = k * (x - y) + c * (vx - vy) + d * 2 / math.pi * math.atan(sig * (vx - vy))
        # eq 13: m y'' - I (x'' - y'') - g = 0
        return [vy, (g + I * ax) / (m + I)]

    from scipy.integrate import solve_ivp

    sol = solve_ivp(f, (0, 3.0), [X, 0.0], method="Radau", rtol=1e-10, atol=1e-13,
                    dense_output=True)
    h = 1e-3
    with fmus.Instance("TMDCVT") as inst:
        inst.initialize({"cvt_ratio": r, "base_acceleration": -X * w * w})
        vr_a, vr_u = inst.vr("base_acceleration"), inst.vr("relative_displacement")
        n = 3000
        u = np.empty(n + 1)
        u[0] = 0.0
        for i in range(n):
            t = i * h
            inst.fmu.setReal([vr_a], [-X * w * w * math.cos(w * t)])
            inst.fmu.setRealInputDerivatives([vr_a, vr_a], [1, 2],
                                             [X * w ** 3 * math.sin(w * t),
                                              X * w ** 4 * math.cos(w * t)])
            inst.fmu.doStep(t, h)
            u[i + 1] = inst.fmu.getReal([vr_u])[0]
    t = np.arange(n + 1) * h
    y_ref = sol.sol(t)[0]
    x_base = X * np.cos(w * t)
    assert np.max(np.abs(y_ref - x_base)) > 1e-3
    assert np.max(np.abs(u - (y_ref - x_base))) < 2e-7


def steady_amplitude(ident: str, values: dict, t_end: float, h: float = 0.01) -> float:
    """max |x| over the last forcing period of a plain run."""
    T = 60.0 / values["speed_rpm"]
    with fmus.Instance(ident) as inst:
        inst.initialize(values)
        x = coupled_run(inst, t_end, h / 10)
    t = np.arange(len(x)) * h / 10
    return float(np.max(np.abs(x[t >= t_end - T])))


def test_no_tmd_amplitude_matches_analytic() -> None:
    X, _ = oracle.linear_response(220.0, None)
    assert abs(abs(X) - 0.0858) < 5e-4  # MODEL_NOTES sanity value
    w = oracle.omega(220.0)
    amp = steady_amplitude("MainStructure", {"speed_rpm": 220.0, "x": X.real,
                                             "v": (1j * w * X).real}, 3.0)
    assert amp == pytest.approx(abs(X), rel=2e-4)


@pytest.mark.slow
def test_coupled_rig_steady_state_amplitude_matches_scipy_reference() -> None:
    """CoupledRig's steady-state amplitude at 220 rpm, I = 7.2 kg, default parameters, within
    1 % of the scipy Radau oracle's."""
    r = oracle.ratio_for(7.2)
    s = 220.0
    w, T = oracle.omega(s), 60.0 / s
    X, Y = oracle.linear_response(s, r)  # start near the orbit (d = 0 steady state)
    z0 = [X.real, (1j * w * X).real, Y.real, (1j * w * Y).real]
    t_end = 120 * T
    t_eval = np.linspace(t_end - T, t_end, 2001)
    sol = oracle.simulate_rig(s, r, t_end, t_eval, z0=z0, rtol=1e-9, atol=1e-12)
    ref = float(np.max(np.abs(sol.y[0])))
    amp = steady_amplitude("CoupledRig", {
        "speed_rpm": s, "cvt_ratio": r, "x": z0[0], "v": z0[1],
        "relative_displacement": z0[2] - z0[0], "relative_velocity": z0[3] - z0[1]}, t_end,
        h=T / 200)
    assert amp == pytest.approx(ref, rel=0.01)
    assert amp == pytest.approx(ref, rel=1e-4)  # in fact far closer than the 1 %


def test_model_exchange_and_cosimulation_agree() -> None:
    r = oracle.ratio_for(4.2)
    common = dict(stop_time=2.0, output_interval=0.01, output=["x", "relative_displacement"],
                  start_values={"cvt_ratio": r, "speed_rpm": 230.0})
    cs = simulate_fmu(str(fmus.fmu_path("CoupledRig")), fmi_type="CoSimulation", step_size=0.01,
                      **common)
    me = simulate_fmu(str(fmus.fmu_path("CoupledRig")), fmi_type="ModelExchange",
                      relative_tolerance=1e-10, **common)
    assert np.allclose(cs["time"], me["time"])
    assert np.max(np.abs(cs["x"])) > 1e-3
    assert np.max(np.abs(cs["x"] - me["x"])) < 2e-6
    assert np.max(np.abs(cs["relative_displacement"] - me["relative_displacement"])) < 2e-6


def _trajectory(inst: fmus.Instance, i0: int, n: int, h: float) -> list[float]:
    """n steps from communication point i0 * h (points t0 + n h from integers)."""
    vrs = [inst.vr(n_) for n_ in ("x", "relative_displacement", "relative_force")]
    out = []
    for i in range(i0, i0 + n):
        inst.fmu.doStep(i * h, h)
        out.extend(inst.fmu.getReal(vrs))
    return out


def test_fmu_state_get_set_replays_bit_identically() -> None:
    r = oracle.ratio_for(9.3)
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 215.0})
        _trajectory(inst, 0, 50, 0.01)
        state = inst.fmu.getFMUstate()
        first = _trajectory(inst, 50, 100, 0.01)
        inst.fmu.setFMUstate(state)
        second = _trajectory(inst, 50, 100, 0.01)
        inst.fmu.freeFMUstate(state)
        assert first == second  # bit-identical
        blob = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    with fmus.Instance("CoupledRig") as fresh:
        fresh.initialize({"cvt_ratio": r, "speed_rpm": 215.0})
        restored = fresh.fmu.deSerializeFMUstate(blob)
        fresh.fmu.setFMUstate(restored)
        third = _trajectory(fresh, 150, 20, 0.01)
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({"cvt_ratio": r, "speed_rpm": 215.0})
        _trajectory(inst, 0, 150, 0.01)
        direct = _trajectory(inst, 150, 20, 0.01)
    assert third == direct


def test_ratio_outside_range_is_clamped_with_a_warning() -> None:
    with fmus.Instance("TMDCVT") as inst:
        inst.initialize({"cvt_ratio": 0.5283})
        i_min = inst.get("inertance")[0]
        assert i_min == pytest.approx(2.4, abs=1e-3)
        inst.set({"cvt_ratio": 3.0})
        assert any(s == "warning" and "cvt_ratio = 3" in m and "clamped to 1.893" in m
                   for s, _, m in inst.messages)
        assert inst.get("applied_cvt_ratio")[0] == 1.893
        assert inst.get("inertance")[0] == pytest.approx(oracle.inertance(1.893))


@pytest.mark.parametrize("ident,name", [("TMDCVT", "base_acceleration"), ("TMDCVT", "cvt_ratio"),
                                        ("MainStructure", "tmd_force")])
def test_non_finite_input_is_an_error_with_a_log_message(ident: str, name: str) -> None:
    with fmus.Instance(ident) as inst:
        inst.initialize({})
        before = inst.get(name)[0]
        with pytest.raises(FMICallException):
            inst.fmu.setReal([inst.vr(name)], [float("nan")])
        assert any(s == "error" and name in m and "not finite" in m for s, _, m in inst.messages)
        assert inst.get(name)[0] == before  # nothing corrupted
        inst.fmu.doStep(0.0, 0.01)  # still usable


@pytest.mark.parametrize("ident,name,value", [
    ("TMDCVT", "tmd_mass", 0.0), ("TMDCVT", "tmd_stiffness", -1.0),
    ("TMDCVT", "pinion_diameter", 0.0), ("CoupledRig", "tmd_mass", 0.0),
    ("MainStructure", "main_mass", 0.0), ("CoupledRig", "main_stiffness", 0.0),
])
def test_invalid_parameter_is_named_at_exit_initialization(ident: str, name: str,
                                                           value: float) -> None:
    with fmus.Instance(ident) as inst:
        inst.fmu.setupExperiment(startTime=0.0)
        try:
            inst.set({name: value})  # the table's min = 0 may already refuse negatives
        except FMICallException:
            assert any(name in m for s, _, m in inst.messages if s == "error")
            return
        inst.fmu.enterInitializationMode()
        with pytest.raises(FMICallException):
            inst.fmu.exitInitializationMode()
        assert any(s == "error" and name in m for s, _, m in inst.messages)


def test_ratio_range_inverted_is_an_error() -> None:
    with fmus.Instance("TMDCVT") as inst:
        inst.fmu.setupExperiment(startTime=0.0)
        inst.set({"cvt_ratio_min": 2.0, "cvt_ratio_max": 1.0})
        inst.fmu.enterInitializationMode()
        with pytest.raises(FMICallException):
            inst.fmu.exitInitializationMode()
        assert any("cvt_ratio_min" in m for s, _, m in inst.messages if s == "error")


def test_bad_do_step_arguments_are_errors() -> None:
    with fmus.Instance("CoupledRig") as inst:
        inst.initialize({})
        for t, h, what in [(0.0, 0.0, "communicationStepSize"),
                           (0.0, -1e-3, "communicationStepSize"),
                           (0.5, 1e-3, "currentCommunicationPoint"),
                           (0.0, float("nan"), "communicationStepSize")]:
            with pytest.raises(FMICallException):
                inst.fmu.doStep(t, h)
            assert what in inst.messages[-1][2]
        inst.fmu.doStep(0.0, 1e-3)  # the instance was not corrupted


def test_unknown_guid_is_refused() -> None:
    from fmpy.fmi2 import FMU2Slave

    fi = fmus.info("TMDCVT")
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}",
                    unzipDirectory=str(fi.unzipdir), modelIdentifier="TMDCVT", instanceName="x")
    with pytest.raises(Exception, match="instantiate"):
        fmu.instantiate()
    fmu.freeLibrary()


def test_ratio_change_keeps_generalized_momentum() -> None:
    """Between steps r changes: (m + I) u' is continuous on a fixed base (Lagrange)."""
    p = oracle.PAPER
    with fmus.Instance("TMDCVT") as inst:
        inst.initialize({"cvt_ratio": 0.8, "friction_force": 0.0,
                         "relative_displacement": 0.01})
        for i in range(20):
            inst.fmu.doStep(i * 1e-3, 1e-3)
        w0, i0 = inst.get("relative_velocity", "inertance")
        inst.set({"cvt_ratio": 1.6})
        inst.fmu.doStep(0.02, 1e-9)
        w1, i1 = inst.get("relative_velocity", "inertance")
    assert i1 > i0 * 1.5
    assert (p["m"] + i1) * w1 == pytest.approx((p["m"] + i0) * w0, rel=1e-6)


def test_sources_rebuild_with_fmpy_compile(tmp_path: Path) -> None:
    src = fmus.fmu_path("CoupledRig")
    copy = tmp_path / "CoupledRig.fmu"
    shutil.copy(src, copy)
    # drop the shipped binary so the simulation must use the rebuilt one
    stripped = tmp_path / "stripped.fmu"
    with zipfile.ZipFile(copy) as zin, zipfile.ZipFile(stripped, "w") as zout:
        names = zin.namelist()
        assert any(n.startswith("sources/") and n.endswith(".c") for n in names)
        for n in names:
            if not n.startswith("binaries/"):
                zout.writestr(n, zin.read(n))
    proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", str(stripped)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    opts = dict(stop_time=1.0, step_size=0.01, output=["x"],
                start_values={"cvt_ratio": 1.2, "speed_rpm": 225.0})
    a = simulate_fmu(str(src), **opts)
    b = simulate_fmu(str(stripped), **opts)
    assert np.max(np.abs(a["x"])) > 1e-3
    assert np.allclose(a["x"], b["x"], rtol=0, atol=1e-12)


def test_packaging_is_reproducible(tmp_path: Path) -> None:
    from build_tools import package, tables

    t = tables.load(tables.FMU_SRC / "tmd_cvt")
    a = package.package(t, tmp_path / "a", tmp_path / "a" / "fmus", "test")
    b = package.package(t, tmp_path / "b", tmp_path / "b" / "fmus", "test")
    with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
        assert za.namelist() == zb.namelist()
        for n in za.namelist():
            if not n.startswith("binaries/"):  # paths of the build dir may enter binaries
                assert za.read(n) == zb.read(n), n


def test_generated_variable_tables_are_up_to_date() -> None:
    """README.md and docs/variables.md hold the tables generated from variables.toml."""
    from build_tools import docs, tables

    models = tables.all_models()
    readme = (tables.ROOT / "README.md").read_text()
    assert docs.readme_block(models) in readme
    for m in models:
        assert f"### {m.identifier}" in readme


def test_runup_speed_profile_integrates_the_crank_phase() -> None:
    """MainStructure with a linear run-up 150 -> 250 rpm over 4 s starting at 0.5 s, against
    eq 14 with phi(t) = integral of s(t) pi/30 dt evaluated by quadrature."""
    from scipy.integrate import quad, solve_ivp

    p = oracle.PAPER
    s0, s1, t0, D = 150.0, 250.0, 0.5, 4.0

    def speed(t: float) -> float:
        return s0 if t <= t0 else s1 if t >= t0 + D else s0 + (s1 - s0) * (t - t0) / D

    def phase(t: float) -> float:
        return quad(lambda tau: speed(tau) * math.pi / 30, 0, t, points=[t0, t0 + D],
                    limit=200)[0]

    def f(t, z):
        return [z[1], (p["K"] * p["A"] * math.cos(phase(t)) - 7 * p["K"] * z[0]
                       - p["C"] * z[1]) / p["M"]]

    h = 0.01
    t = np.arange(0, 601) * h
    sol = solve_ivp(f, (0, 6.0), [0, 0], t_eval=t, rtol=1e-10, atol=1e-12, max_step=0.01)
    with fmus.Instance("MainStructure") as inst:
        inst.initialize({"speed_rpm": s0, "speed_end_rpm": s1, "runup_start_time": t0,
                         "runup_duration": D})
        vr_x, vr_s = inst.vr("x"), inst.vr("current_speed_rpm")
        x, s = [0.0], [inst.fmu.getReal([vr_s])[0]]
        for i in range(600):
            inst.fmu.doStep(i * h, h)
            x.append(inst.fmu.getReal([vr_x])[0])
            s.append(inst.fmu.getReal([vr_s])[0])
    assert np.allclose(s, [speed(tt) for tt in t], rtol=0, atol=1e-9)
    assert np.max(np.abs(sol.y[0])) > 0.01
    assert np.max(np.abs(np.array(x) - sol.y[0])) < 1e-7


def test_extracted_fmus_are_removed_at_exit() -> None:
    """A process that loads FMUs leaves no extraction directory behind."""
    code = ("from pyfmu_wrapper import fmus\n"
            "print(fmus.info('TMDCVT').unzipdir)\n"
            "print(fmus.info('RigEffects').unzipdir)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert len(out) == 2
    assert not any(Path(d).exists() for d in out)
