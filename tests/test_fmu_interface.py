"""The FMUs as files an importer loads: fmpy validation, exact ModelStructure dependencies,
the fmpy command line, sources/ that rebuild, reproducible packaging, generated docs that
match the variable tables, the GUID check, and extracted copies removed at exit."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu, validate_model_description

from pyfmu_wrapper import fmus

IDS = fmus.FMU_IDS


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


def test_unknown_guid_is_refused() -> None:
    from fmpy.fmi2 import FMU2Slave

    fi = fmus.info("TMDCVT")
    fmu = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}",
                    unzipDirectory=str(fi.unzipdir), modelIdentifier="TMDCVT", instanceName="x")
    with pytest.raises(Exception, match="instantiate"):
        fmu.instantiate()
    fmu.freeLibrary()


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


def test_extracted_fmus_are_removed_at_exit() -> None:
    """A process that loads FMUs leaves no extraction directory behind."""
    code = ("from pyfmu_wrapper import fmus\n"
            "print(fmus.info('TMDCVT').unzipdir)\n"
            "print(fmus.info('RigEffects').unzipdir)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert len(out) == 2
    assert not any(Path(d).exists() for d in out)


def test_info_follows_the_build_folder_setting(monkeypatch: pytest.MonkeyPatch,
                                               tmp_path: Path) -> None:
    """fmus.info keeps each FMU's resolved path, but per PYFMU_BUILD_DIR: setting it points
    info at that folder's FMU, unsetting it back at the default one."""
    default = fmus.info("TMDCVT")
    assert fmus.info("TMDCVT") is default
    (tmp_path / "fmus").mkdir()
    shutil.copy(default.path, tmp_path / "fmus" / "TMDCVT.fmu")
    monkeypatch.setenv("PYFMU_BUILD_DIR", str(tmp_path))
    moved = fmus.info("TMDCVT")
    assert moved.path == (tmp_path / "fmus" / "TMDCVT.fmu").resolve()
    assert moved.unzipdir != default.unzipdir
    monkeypatch.delenv("PYFMU_BUILD_DIR")
    assert fmus.info("TMDCVT") is default
