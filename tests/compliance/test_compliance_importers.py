"""Third-party importers: libcosim (libcosimpy), fmpy's simulate_ssp, `fmpy simulate`, the
FMI 3.0 variants against the FMI 2.0 build (fmpy validate, fmutool, identical results), and,
where they are installed, OMSimulator 3.0, fmusim and fmuCheck."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from compliance_common import FMI3_IDS, FMU_IDS, check, fmu_file
from fmpy import simulate_fmu
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv
from fmpy.validation import validate_fmu
from importers import coupled_rig_amplitude, libcosim_pair, libcosim_ssp
from test_compliance_validate import fmutool_check

from pyfmu_wrapper import fmus, relations

SPEEDS = (210.0, 220.0, 235.0)
INERTANCE = 7.2           # the SSP's setting
H_JACOBI = 5e-4           # libcosim macro step: Jacobi delay error < 0.4 % here (1e-3: 0.7 %)
T_END, WINDOW = 40.0, 5.0


def ssp_path() -> Path:
    p = fmus.build_dir() / "CoupledRig.ssp"
    assert p.exists(), f"{p} missing: python -m build_tools writes it"
    return p


@pytest.fixture(scope="module")
def reference() -> dict[float, float]:
    r = relations.ratio_for_inertance(INERTANCE)
    return {s: coupled_rig_amplitude(s, r, T_END, WINDOW) for s in SPEEDS}


@check("libcosim loads + simulates")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_libcosim_loads_and_simulates(fmu: str) -> None:
    from importers import libcosim_quiet
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    libcosim_quiet()
    ex = CosimExecution.from_step_size(step_size=1_000_000)
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu_file(fmu), instance_name="x"))
    assert idx == 0
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    assert ex.simulate_until(int(0.5e9))
    from fmpy import read_model_description

    md = read_model_description(fmu_file(fmu), validate=False)
    outs = [v.valueReference for v in md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    vals = obs.last_real_values(idx, outs)
    assert outs and all(np.isfinite(vals)), vals


@check("libcosim pair (API)")
@pytest.mark.parametrize("speed", SPEEDS)
def test_libcosim_pair_matches_coupled_rig(reference: dict[float, float], speed: float) -> None:
    r = relations.ratio_for_inertance(INERTANCE)
    amp = libcosim_pair(fmu_file("MainStructure"), fmu_file("TMDCVT"), speed, r, T_END,
                        H_JACOBI, WINDOW)
    assert amp == pytest.approx(reference[speed], rel=0.01), (amp, reference[speed])


@check("libcosim pair (SSP)")
@pytest.mark.parametrize("speed", SPEEDS)
def test_libcosim_ssp_matches_coupled_rig(reference: dict[float, float], tmp_path: Path,
                                          speed: float) -> None:
    with zipfile.ZipFile(ssp_path()) as z:
        z.extractall(tmp_path)
    amp = libcosim_ssp(str(tmp_path / "SystemStructure.ssd"),
                       None if speed == 220.0 else speed, T_END, H_JACOBI, WINDOW)
    assert amp == pytest.approx(reference[speed], rel=0.01), (amp, reference[speed])


@check("SSP schema + fmpy simulate_ssp")
def test_ssp_valid_and_fmpy_simulate_ssp(reference: dict[float, float], tmp_path: Path) -> None:
    read_ssd(str(ssp_path()), validate=True)  # raises on a schema violation
    with zipfile.ZipFile(ssp_path()) as z:
        z.extract("resources/CoupledRig.ssv", tmp_path)
    pset = read_ssv(str(tmp_path / "resources" / "CoupledRig.ssv"), validate=True)
    res = simulate_ssp(str(ssp_path()), stop_time=T_END, step_size=H_JACOBI,
                       parameter_set=pset)
    t, x = res["time"], res["rig.structure.x"] if "rig.structure.x" in res.dtype.names \
        else res["structure.x"]
    sel = t >= t[-1] - WINDOW
    amp = 0.5 * (x[sel].max() - x[sel].min())
    assert amp == pytest.approx(reference[220.0], rel=0.01), (amp, reference[220.0])


@check("fmpy simulate CLI")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_fmpy_simulate_cli_with_start_values(fmu: str, tmp_path: Path) -> None:
    out = tmp_path / "out.csv"
    start = {"TMDCVT": ["cvt_ratio", "1.5"], "CoupledRig": ["cvt_ratio", "1.5"],
             "MainStructure": ["speed_rpm", "220"]}.get(fmu, [])
    cmd = [sys.executable, "-m", "fmpy.cli", "simulate", fmu_file(fmu),
           "--stop-time", "1", "--output-file", str(out)]
    if start:
        cmd += ["--start-values", *start]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = np.genfromtxt(out, delimiter=",", names=True, dtype=None, encoding="utf-8")
    assert len(data) > 10
    numeric = [n for n in data.dtype.names if data.dtype[n].kind in "fi"]
    assert numeric and all(np.all(np.isfinite(data[n])) for n in numeric), numeric
    # the start value reached the model: an output echoes it
    echo = {"TMDCVT": "applied_cvt_ratio", "CoupledRig": "applied_cvt_ratio",
            "MainStructure": "current_speed_rpm"}.get(fmu)
    if echo and echo in data.dtype.names:
        assert data[echo][0] == pytest.approx(float(start[1])), data[echo][:3]


@check("FMI 3.0 validate + fmutool")
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_validates(fmu: str) -> None:
    assert validate_fmu(fmu_file(fmu, 3)) == []
    assert "compliant with FMI-3.0" in fmutool_check(fmu_file(fmu, 3))


# start values that make every model move (the controller: a displacement to filter)
FMI3_START = {"TMDCVT": {"cvt_ratio": 1.2, "base_acceleration": 0.7},
              "CoupledRig": {"cvt_ratio": 1.2}, "RigEffects": {"cvt_ratio": 1.2},
              "MainStructure": {"tmd_force": 3.0}, "CVTController": {"main_displacement": 0.01}}


@check("FMI 3.0 == FMI 2.0")
@pytest.mark.parametrize("kind", ["CoSimulation", "ModelExchange"])
@pytest.mark.parametrize("fmu", FMI3_IDS)
def test_fmi3_results_identical_to_fmi2(fmu: str, kind: str) -> None:
    """fmpy simulate of the FMI 3.0 and the FMI 2.0 FMU, both interfaces: CS bit for bit
    (same solver inside), ME with CVode to 1e-12 relative (the same right-hand side)."""
    kw = dict(stop_time=2.0, output_interval=1e-3, start_values=FMI3_START.get(fmu, {}),
              fmi_type=kind)
    if kind == "ModelExchange":
        kw["relative_tolerance"] = 1e-8
    a = simulate_fmu(fmu_file(fmu), **kw)
    b = simulate_fmu(fmu_file(fmu, 3), **kw)
    assert a.dtype.names == b.dtype.names and len(a) == len(b) >= 2001
    moving = 0
    for n in a.dtype.names:
        x, y = a[n].astype(float), b[n].astype(float)
        assert np.all(np.abs(x - y) <= 1e-12 * np.abs(x)), n
        moving += np.ptp(x) > 0
    assert moving >= 3, "too few outputs move for the comparison to mean anything"


@check("libcosim refuses FMI 3.0")
def test_libcosim_fmi3_guard() -> None:
    """libcosim cannot run FMI 3.0 (null slave, then a crash): our helpers refuse it before
    libcosim sees it, and a probe in a subprocess shows libcosim itself never simulates it."""
    with pytest.raises(ValueError, match="FMI 3.0"):
        libcosim_pair(fmu_file("MainStructure", 3), fmu_file("TMDCVT", 3), 220.0, 1.0, 0.01,
                      1e-3, 0.005)
    code = ("from libcosimpy.CosimExecution import CosimExecution\n"
            "from libcosimpy.CosimSlave import CosimLocalSlave\n"
            "ex = CosimExecution.from_step_size(step_size=1000000)\n"
            f"s = CosimLocalSlave(fmu_path={fmu_file('TMDCVT', 3)!r}, instance_name='x')\n"
            "i = ex.add_local_slave(s)\n"
            "ok = i >= 0 and ex.simulate_until(10000000)\n"
            "print('SIMULATED' if ok else 'REFUSED')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert "SIMULATED" not in proc.stdout, proc.stdout[-2000:]


@check("fmucontainer pair")
def test_fmucontainer_pair_matches_coupled_rig(reference: dict[float, float],
                                                tmp_path: Path) -> None:
    """MainStructure + TMDCVT packed into one container FMU by fmu-manipulation-toolbox,
    run by fmpy; cvt_ratio and speed_rpm are container inputs (set as start values)."""
    import json
    import shutil

    from test_compliance_validate import fmutool

    for ident in ("MainStructure", "TMDCVT"):
        shutil.copy(fmu_file(ident), tmp_path / f"{ident}.fmu")
    desc = {"name": "RigContainer.fmu", "step_size": H_JACOBI, "auto_link": False,
            "auto_input": False, "auto_output": False,
            "fmu": ["MainStructure.fmu", "TMDCVT.fmu"],
            "link": [["MainStructure.fmu", "a", "TMDCVT.fmu", "base_acceleration"],
                     ["TMDCVT.fmu", "relative_force", "MainStructure.fmu", "tmd_force"]],
            "input": [["cvt_ratio", "TMDCVT.fmu", "cvt_ratio"],
                      ["speed_rpm", "MainStructure.fmu", "speed_rpm"]],
            "output": [["MainStructure.fmu", "x", "x"]]}
    (tmp_path / "rig.json").write_text(json.dumps(desc))
    exe = str(Path(fmutool()).with_name("fmucontainer"))
    proc = subprocess.run([exe, "-container", "rig.json", "-fmu-directory", str(tmp_path)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    container = tmp_path / "RigContainer.fmu"
    assert proc.returncode == 0 and container.exists(), proc.stdout + proc.stderr
    r = relations.ratio_for_inertance(INERTANCE)
    for speed in SPEEDS:
        res = simulate_fmu(str(container), stop_time=T_END, step_size=1e-3,
                           output_interval=1e-3, output=["x"],
                           start_values={"cvt_ratio": r, "speed_rpm": speed})
        t, x = res["time"], res["x"]
        sel = t >= t[-1] - WINDOW
        amp = 0.5 * (x[sel].max() - x[sel].min())
        assert amp == pytest.approx(reference[speed], rel=0.01), (speed, amp, reference[speed])


# ---- native third-party importers: OMSimulator 3.0, fmusim, fmuCheck ------------------------
# None of them has a wheel; they are built from source (docs/compliance.md) and found through
# OMSIMULATOR_PREFIX (install prefix), FMUSIM and FMUCHECK (executables). Skipped when unset.

ALL_FMUS = [(i, 2) for i in FMU_IDS] + [(i, 3) for i in FMI3_IDS]

OMS_RUN = """
import sys
from OMSimulator import SSP, CRef
path, result, d = sys.argv[1:4]
if path.endswith(".ssp"):
    model = SSP(path, temp_dir=d)
else:
    name = path.rsplit("/", 1)[-1][:-4]
    model = SSP(temp_dir=d)
    model.addResource(path, new_name=f"resources/{name}.fmu")
    model.addComponent(CRef("default", name), f"resources/{name}.fmu")
inst = model.instantiate()
inst.setResultFile(result)
inst.setStopTime(2.0)
inst.initialize()
inst.simulate()
inst.terminate()
inst.delete()
"""


def _tool(var: str) -> str:
    import os

    value = os.environ.get(var)
    if not value:
        pytest.skip(f"{var} not set (a native importer built from source)")
    return value


def _csv_rows(path: Path) -> int:
    return max(0, len(path.read_text().splitlines()) - 1) if path.exists() else 0


@check("OMSimulator 3.0")
@pytest.mark.parametrize("ident,version", [*ALL_FMUS, ("CoupledRig.ssp", 0)])
def test_omsimulator_runs_without_errors(ident: str, version: int, tmp_path: Path) -> None:
    """One FMU (or the SSP) per process: no `error:` line in the log, a result with rows."""
    import os

    prefix = Path(_tool("OMSIMULATOR_PREFIX"))
    path = str(ssp_path()) if version == 0 else fmu_file(ident, version)
    env = {**os.environ, "PYTHONPATH": str(prefix / "lib" / "x86_64-linux-gnu")}
    result = tmp_path / "result.csv"
    proc = subprocess.run([sys.executable, "-c", OMS_RUN, path, str(result), str(tmp_path)],
                          capture_output=True, text=True, timeout=600, env=env)
    log = proc.stdout + proc.stderr
    errors = [line for line in log.splitlines() if "error:" in line]
    assert proc.returncode == 0 and not errors, (len(errors), log[-3000:])
    assert _csv_rows(result) > 1000


@check("fmusim")
@pytest.mark.parametrize("ident,version", ALL_FMUS)
def test_fmusim_matches_fmpy(ident: str, version: int, tmp_path: Path) -> None:
    """CS and ME (CVode) of both FMI versions: no error, finite values, CS identical to
    fmpy's CS run."""
    import csv

    from fmpy import read_model_description

    exe = _tool("FMUSIM")
    path = fmu_file(ident, version)
    md = read_model_description(path)
    outs = [v.name for v in md.modelVariables
            if v.causality == "output" and v.type in ("Real", "Float64")]
    ref = simulate_fmu(path, stop_time=2.0, step_size=1e-3, output_interval=1e-3, output=outs)
    for kind in ("cs", "me"):
        out = tmp_path / f"{kind}.csv"
        cmd = [exe, "--interface-type", kind, "--stop-time", "2", "--output-interval", "1e-3",
               "--output-file", str(out), "--log-level", "warning"]
        proc = subprocess.run([*cmd, *(["--solver", "cvode"] if kind == "me" else []), path],
                              capture_output=True, text=True, timeout=600)
        log = proc.stdout + proc.stderr
        assert proc.returncode == 0 and "error" not in log.lower(), log[-3000:]
        rows = list(csv.reader(out.read_text().splitlines()))
        head = [h.strip('"') for h in rows[0]]
        data = np.array([[float(x) for x in r] for r in rows[1:]])
        assert np.all(np.isfinite(data))
        if kind == "cs":
            for n in outs:
                y = data[:, head.index(n)]
                assert np.allclose(y, ref[n], rtol=1e-9, atol=1e-12), n


@check("fmuCheck")
@pytest.mark.parametrize("ident", FMU_IDS)
@pytest.mark.parametrize("kind", ["me", "cs"])
def test_fmucheck_reports_no_errors(ident: str, kind: str, tmp_path: Path) -> None:
    """fmuCheck exits 0 even with errors: count its [ERROR]/[FATAL] lines; all variables
    (-f) stay finite."""
    exe = _tool("FMUCHECK")
    out, log = tmp_path / "out.csv", tmp_path / "log.txt"
    (tmp_path / "unzip").mkdir()
    proc = subprocess.run([exe, "-k", kind, "-f", "-s", "2", "-h", "1e-3", "-l", "3", "-o",
                           str(out), "-e", str(log), "-t", str(tmp_path / "unzip"),
                           fmu_file(ident)], capture_output=True, text=True, timeout=600)
    text = proc.stdout + proc.stderr + (log.read_text() if log.exists() else "")
    bad = [line for line in text.splitlines() if "[ERROR]" in line or "[FATAL]" in line]
    assert not bad, bad[:20]
    assert _csv_rows(out) > 100 and "nan" not in out.read_text().lower()
