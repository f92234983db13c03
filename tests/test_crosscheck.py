"""The FMI cross-check export (build_tools/crosscheck.py): the layout passes fmpy's
cross-check validation (validate_repo: test FMUs and import results), the CSVs follow the
rules, the reference results carry the inputs through the model, and the import check
fails on a wrong reference."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from fmpy.cross_check import validate_result
from fmpy.cross_check.validate_vendor_repo import read_csv, validate_repo, validate_test_fmu

from build_tools import crosscheck
from build_tools.__main__ import VERSION
from build_tools.package import platform_dir
from pyfmu_wrapper import fmus

SHORT = {k: crosscheck.RefOptions(o.start_time, 2.0, o.step_size, o.rel_tol,
                                  o.output_interval) for k, o in crosscheck.OPTIONS.items()}


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> crosscheck.CrossCheckExport:
    fmus.ensure_built()
    out = tmp_path_factory.mktemp("xc")
    return crosscheck.export(fmus.build_dir() / "fmus", out, VERSION,
                             fmucheck=os.environ.get("FMUCHECK"), options=SHORT)


@pytest.mark.slow  # the export simulates every FMU twice per interface
def test_layout_and_fmpy_validation(exported: crosscheck.CrossCheckExport) -> None:
    platforms = {m.platform for m in exported.models}
    assert platform_dir() in platforms
    n = len(fmus.FMU_IDS) * 2 * len(platforms)
    assert len(exported.models) == n
    fmu_count, result_count, problems = validate_repo(str(exported.root))
    assert problems == []
    assert fmu_count == result_count == n
    for m in exported.models:
        rel = m.directory.relative_to(exported.root)
        assert rel.parts == ("fmus", "2.0", m.fmi_type, m.platform, crosscheck.TOOL_NAME,
                             VERSION, m.model)
        assert validate_test_fmu(str(m.directory)) == []
        names = {p.name for p in m.directory.iterdir()}
        expected = {f"{m.model}.fmu", f"{m.model}_ref.csv", f"{m.model}_ref.opt",
                    f"{m.model}_cc.sh", "ReadMe.txt"}
        assert expected <= names, names
        assert (f"{m.model}_in.csv" in names) == bool(m.inputs)
        if os.environ.get("FMUCHECK") and m.platform == platform_dir():
            assert m.compliance_errors == 0, (m.model, m.fmi_type)
            assert {f"{m.model}_cc.log", f"{m.model}_cc.csv"} <= names
        else:
            assert m.compliance_errors is None
        assert m.import_problem is None, m
        assert {p.name for p in m.result_directory.iterdir()} == {
            "passed", "ReadMe.txt", f"{m.model}_out.csv"}


@pytest.mark.slow  # the export simulates every FMU twice per interface
def test_csv_rules(exported: crosscheck.CrossCheckExport) -> None:
    for m in exported.models:
        for f in m.directory.glob("*.csv"):
            assert f.stat().st_size < 1_000_000, f
            header, *rows = f.read_text().splitlines()
            cols = header.split(",")
            assert cols[0] == '"time"' and all(c[0] == c[-1] == '"' for c in cols), header
            assert all(len(r.split(",")) == len(cols) for r in rows), f
        ref = read_csv(str(m.directory / f"{m.model}_ref.csv"))
        t = ref["time"]
        assert t[0] == SHORT[m.fmi_type].start_time and t[-1] == SHORT[m.fmi_type].stop_time
        assert np.all(np.diff(t) > 0), "one row per output time"
        assert 1 <= len(ref.dtype.names) - 1 <= crosscheck.MAX_REF_VARIABLES


@pytest.mark.slow  # the export simulates every FMU twice per interface
def test_reference_carries_the_inputs(exported: crosscheck.CrossCheckExport) -> None:
    """Independent of the solver: the applied ratio of the rig models is the ratio input of
    _in.csv (within its clamping range), MainStructure moves under its force input."""
    by = {(m.model, m.fmi_type): m for m in exported.models}
    for kind in ("cs", "me"):
        for model in ("TMDCVT", "CoupledRig"):
            d = by[(model, kind)].directory
            inp = read_csv(str(d / f"{model}_in.csv"))
            ref = read_csv(str(d / f"{model}_ref.csv"))
            expected = np.interp(ref["time"], inp["time"], inp["cvt_ratio"])
            # CS holds the input over a communication step: one step of the ramp
            slope = np.max(np.abs(np.diff(inp["cvt_ratio"]) / np.diff(inp["time"])))
            tol = slope * SHORT[kind].output_interval * 1.01 + 1e-12
            assert np.max(np.abs(ref["applied_cvt_ratio"] - expected)) <= tol, (model, kind)
            assert np.ptp(ref["applied_cvt_ratio"]) > 0.05
        ref = read_csv(str(by[("MainStructure", kind)].directory / "MainStructure_ref.csv"))
        assert np.all(np.isfinite(ref["x"])) and np.ptp(ref["x"]) > 0


@pytest.mark.slow  # the export simulates every FMU twice per interface
def test_import_check_detects_a_wrong_reference(
        exported: crosscheck.CrossCheckExport) -> None:
    m = next(m for m in exported.models if m.model == "CoupledRig" and m.fmi_type == "cs")
    ref = read_csv(str(m.directory / "CoupledRig_ref.csv"))
    out = read_csv(str(m.result_directory / "CoupledRig_out.csv"))
    opts = SHORT["cs"]
    assert validate_result(out, ref, opts.start_time, opts.stop_time) is None
    wrong = ref.copy()
    wrong["x"] = 2.0 * wrong["x"] + 1e-3
    assert "x" in validate_result(out, wrong, opts.start_time, opts.stop_time)


def test_fmi3_is_refused(tmp_path: Path) -> None:
    fmus.ensure_built()
    fmi3 = fmus.build_dir() / "fmus" / "fmi3"
    if not any(fmi3.glob("*.fmu")):
        from build_tools.__main__ import main as build_main

        assert build_main(["--out", str(fmus.build_dir())]) == 0
    with pytest.raises(ValueError, match="fmiVersion 3.0"):
        crosscheck.export(fmi3, tmp_path, VERSION, models=["TMDCVT"])


def test_unknown_model_names_the_field(tmp_path: Path) -> None:
    fmus.ensure_built()
    with pytest.raises(ValueError, match="^models: no FMU Nope"):
        crosscheck.export(fmus.build_dir() / "fmus", tmp_path, VERSION, models=["Nope"])


@pytest.mark.slow  # compiles one model
def test_cli_cross_check(tmp_path: Path) -> None:
    from build_tools.__main__ import main

    xc = tmp_path / "xc"
    assert main(["--out", str(tmp_path / "build"), "--only", "MainStructure", "--no-fmi3",
                 "--cross-check", str(xc)]) == 0
    _, _, problems = validate_repo(str(xc))
    assert problems == []
    found = {p.relative_to(xc).parts[:3] for p in xc.glob("fmus/*/*/*/*/*/MainStructure")}
    assert found == {("fmus", "2.0", "cs"), ("fmus", "2.0", "me")}


def test_cli_refuses_cross_check_of_the_sanitizer_build(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture) -> None:
    from build_tools.__main__ import main

    assert main(["--sanitize", "--cross-check", str(tmp_path)]) == 2
    assert "--cross-check exports the regular FMUs" in capsys.readouterr().err
