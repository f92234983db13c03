"""Bad input to every verb: one line ``error: ...`` naming the option (or file, line and
column), exit status 2, nothing written and no work started. CASES is the table of
docs/cli_errors.md (``python -m tests.test_cli_errors`` prints it; a test keeps the two
equal). Also: strict JSON, atomic result sets and --overwrite."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pyfmu_wrapper import cli, limits, outputs

GOOD_HEADER = "config,ratio,speed_rpm,amplitude_m\n"
GOOD_ROWS = "no_tmd,,200,0.02\ntmd,1.0,200,0.01\n"

# data files the cases name as {NAME}: file name -> bytes (a folder for a name ending in /)
DATA: dict[str, bytes] = {
    "folder/": b"",
    "big_field.csv": (GOOD_HEADER + "no_tmd,,200," + "1" * 140_000 + "\n").encode(),
    "latin1.csv": (GOOD_HEADER + GOOD_ROWS).encode() + "tmd,1.2,20\xb0,0.01\n".encode("latin-1"),
    "fast.csv": (GOOD_HEADER + GOOD_ROWS + "tmd,1.0,1e9,0.01\n").encode(),
    "huge_amplitude.csv": (GOOD_HEADER + GOOD_ROWS + "tmd,1.0,210,1e308\n").encode(),
    "sidecar.csv": (GOOD_HEADER + GOOD_ROWS).encode(),
    "sidecar.json": b'{"crank_amplitude": -0.02}',
    "good.csv": (GOOD_HEADER + GOOD_ROWS).encode(),
    "a_file.txt": b"not a folder",
    "full/old.csv": b"1,2\n",
    "plot.png": b"png",
}

# (verb and arguments with {NAME} for a DATA entry, the message the error line contains)
CASES: list[tuple[str, str]] = [
    ("rig --t-end 0", "--t-end 0: outside the valid range (0, 100000] s"),
    ("rig --t-end 1 --step 5", "--step 5: outside the valid range [1e-06, 1] s"),
    ("rig --t-end 0.5 --step 0.5", "--t-end 0.5 must be > --step 0.5"),
    ("rig --speed-rpm 1e9", "--speed-rpm 1e+09: outside the valid range [10, 2500] rpm"),
    ("rig --speed-rpm nan", "--speed-rpm nan: outside the valid range [10, 2500] rpm"),
    ("rig --out {a_file.txt}", "a_file.txt: exists and is not a folder"),
    ("rig --out {full/}", "full: folder is not empty; pass --overwrite to replace its outputs"),
    ("rig --out /nonexistent/rig", "--out /nonexistent/rig: parent folder /nonexistent does "
                                   "not exist"),
    ("frc --crank-amplitude -0.02", "--crank-amplitude -0.02: outside the valid range (0, 1) m"),
    ("frc --crank-amplitude nan", "--crank-amplitude nan: outside the valid range (0, 1) m"),
    ("frc --speeds 1e-6 1e-6 1", "--speeds FIRST 1e-06: outside the valid speeds_rpm range "
                                 "[10, 2500] rpm"),
    ("frc --speeds 1e-300 1e-300 1", "--speeds FIRST 1e-300: outside the valid speeds_rpm "
                                     "range [10, 2500] rpm"),
    ("frc --speeds nan 250 1", "--speeds FIRST nan: not a finite number"),
    ("frc --speeds 150 inf 1", "--speeds LAST inf: not a finite number"),
    ("frc --speeds 150 1e9 1", "--speeds LAST 1e+09: outside the valid speeds_rpm range"),
    ("frc --speeds 250 150 1", "--speeds: LAST 150 < FIRST 250"),
    ("frc --speeds 150 250 0", "--speeds STEP 0 must be > 0"),
    ("frc --speeds 200 201 1e-8", "--speeds 200 201 1e-08: 100000001 speeds, more than the "
                                  "maximum grid size 10000"),
    ("frc --out {full/}", "full: folder is not empty; pass --overwrite"),
    ("sweep --workers -1", "--workers -1: must be 0 (serial) .. 256 worker processes (a "
                           "cluster without workers never finishes)"),
    ("sweep --speeds 10 2500 0.25 --ratios 0.6 0.7 0.8 0.9 1 1.1 1.2 1.3 1.4 1.5 1.6",
     "--speeds x settings: 109571 steady states, more than the maximum sweep size 100000"),
    ("sweep --speeds 150 1e9 1", "--speeds LAST 1e+09: outside the valid speeds_rpm range"),
    ("sweep --crank-amplitude 1e308", "--crank-amplitude 1e+308: outside the valid range"),
    ("paper --workers 0", "--workers 0: must be 1 .. 256 worker processes"),
    ("paper --speed-step 0", "--speed-step STEP 0 must be > 0"),
    ("paper --speed-step 1e-4", "more than the maximum grid size 10000"),
    ("paper --n-inertances 1", "--n-inertances 1: must be 2 .. 10000"),
    ("paper --out {full/}", "full: folder is not empty; pass --overwrite"),
    ("linearise --plot /nonexistent/x.png", "--plot /nonexistent/x.png: parent folder "
                                            "/nonexistent does not exist"),
    ("linearise --plot {plot.png}", "plot.png exists; pass --overwrite to replace it"),
    ("linearise --plot {a_file.txt}", "the plot file must end in .png"),
    ("linearise --n-ratios 1", "--n-ratios 1: must be 2 .. 10000"),
    ("runup --out {a_file.txt}", "a_file.txt: exists and is not a folder"),
    ("runup --out {full/}", "full: folder is not empty; pass --overwrite"),
    ("runup --out /nonexistent/r", "parent folder /nonexistent does not exist"),
    ("runup --out {folder/} --lo 250 --hi 150", "--lo 250 must be < --hi 150"),
    ("runup --out {folder/} --lo 1e-6", "--lo 1e-06: outside the valid range [10, 2500] rpm"),
    ("runup --out {folder/} --h 0", "--h 0: outside the valid range [1e-06, 1] s"),
    ("runup --out {folder/} --duration inf", "--duration inf: outside the valid range"),
    ("runup --out {folder/} --energy-gate nan", "--energy-gate nan: must be a finite number > 0"),
    ("diagnose {folder/} --out {folder/}", "folder: is a folder, not a data file (CSV)"),
    ("diagnose {big_field.csv} --out {folder/}", "big_field.csv: line 2: field larger than "
                                                 "field limit"),
    ("diagnose {latin1.csv} --out {folder/}", "latin1.csv: line 4, column 11: byte 0xb0 is "
                                              "not UTF-8 text (save the file as UTF-8)"),
    ("diagnose {fast.csv} --out {folder/}", "fast.csv: line 4, column 'speed_rpm': 1e+09 is "
                                            "outside the valid range [10, 2500] rpm"),
    ("diagnose {huge_amplitude.csv} --out {folder/}", "huge_amplitude.csv: line 4, column "
     "'amplitude_m': 1e+308 is outside the valid range (0, 1) m"),
    ("diagnose {sidecar.csv} --out {folder/}", "sidecar.json: key 'crank_amplitude': -0.02 "
                                               "is outside the valid range (0, 1) m"),
    ("diagnose {good.csv} --out {a_file.txt}", "a_file.txt: exists and is not a folder"),
    ("diagnose {good.csv} --out {full/}", "full: folder is not empty; pass --overwrite"),
    ("diagnose {good.csv} --out {folder/} --workers -1", "--workers -1: must be 0 (serial)"),
]


def _make(tmp: Path) -> None:
    for name, content in DATA.items():
        p = tmp / name
        if name.endswith("/"):
            p.mkdir(parents=True, exist_ok=True)
            continue
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(content)


def _argv(template: str, tmp: Path) -> list[str]:
    args = template.split()
    for i, a in enumerate(args):
        if a.startswith("{") and a.endswith("}"):
            args[i] = str(tmp / a[1:-1].rstrip("/"))
    return args


def table() -> str:
    """The markdown table of docs/cli_errors.md."""
    rows = ["| input | `error: ...` (exit status 2) |", "|---|---|"]
    for template, msg in CASES:
        shown = template.replace("{", "").replace("}", "").replace("/ ", " ")
        cell = msg.replace("|", "\\|")
        rows.append(f"| `python -m pyfmu_wrapper {shown}` | {cell} |")
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("template,msg", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_error_line(template: str, msg: str, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    _make(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert cli.main(_argv(template, tmp_path)) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert lines[-1].startswith("error: ") and "Traceback" not in err, err
    assert msg in lines[-1], lines[-1]
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_docs_table_is_the_cases() -> None:
    doc = (Path(__file__).resolve().parent.parent / "docs" / "cli_errors.md").read_text()
    assert table() in doc, "regenerate the table: python -m tests.test_cli_errors"


def test_a_dying_worker_is_one_error_line(monkeypatch, capsys) -> None:
    from distributed.scheduler import KilledWorker

    from pyfmu_wrapper.analysis import sweep

    def die(*a, **kw):
        raise KilledWorker("run_batch-1", "tcp://127.0.0.1:1", 3)

    monkeypatch.setattr(sweep, "run_sweep", die)
    assert cli.main(["sweep", "--speeds", "200", "201", "1", "--out", "/tmp/unused"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: a dask worker died") and "--workers 0" in err


def test_a_bom_is_accepted(tmp_path: Path) -> None:
    from pyfmu_wrapper.apps.diagnosis import data

    f = tmp_path / "bom.csv"
    f.write_bytes(b"\xef\xbb\xbf" + (GOOD_HEADER + GOOD_ROWS).encode())
    ds = data.read_dataset(f)
    assert [p.config for p in ds.points] == ["no_tmd", "tmd"]


def test_strict_json_writes_null_for_non_finite() -> None:
    text = outputs.json_text({"a": float("inf"), "b": [np.nan, 1.0], "c": np.float64("-inf"),
                              "d": np.array([1.0, np.inf])})
    assert json.loads(text) == {"a": None, "b": [None, 1.0], "c": None, "d": [1.0, None]}
    assert "Infinity" not in text and "NaN" not in text


def test_a_failed_result_set_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(RuntimeError), outputs.staged_dir(out) as tmp:
        (tmp / "fig.png").write_bytes(b"png")
        raise RuntimeError("diagnosis.json failed")
    assert list(tmp_path.iterdir()) == []
    with outputs.staged_dir(out) as tmp:
        (tmp / "a.json").write_text("{}")
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert [p.name for p in out.iterdir()] == ["a.json"]


def test_existing_outputs_need_overwrite(tmp_path: Path, capsys) -> None:
    argv = ["frc", "--inertance", "7.2", "--speeds", "210", "220", "10", "--out",
            str(tmp_path / "frc")]
    assert cli.main(argv) == 0
    first = (tmp_path / "frc" / "frc.json").read_text()
    assert cli.main(argv) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert cli.main([*argv, "--overwrite"]) == 0
    assert (tmp_path / "frc" / "frc.json").read_text() == first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frc"]     # no staging folder left


@pytest.mark.parametrize("speed,params,word", [
    (1e-300, None, "speed_rpm = 1e-300 is outside the valid range [10, 2500] rpm"),
    (1e9, None, "speed_rpm = 1e+09 is outside"),
    (200.0, {"crank_amplitude": -0.02}, "crank_amplitude = -0.02 is outside the valid range"),
])
def test_the_python_api_checks_the_same_limits(speed, params, word) -> None:
    from pyfmu_wrapper.analysis import frc, steady_state

    with pytest.raises(ValueError, match=word.replace("+", r"\+").replace("[", r"\[")):
        steady_state.steady_state(speed, None, params)
    if params is None:
        with pytest.raises(ValueError, match="speeds_rpm"):
            frc.frc_points([200.0, speed], None)


def test_limits_state_the_paper_range() -> None:
    assert limits.SPEED_RPM.contains(150.0) and limits.SPEED_RPM.contains(250.0)
    assert not limits.AMPLITUDE_M.contains(0.0) and not limits.AMPLITUDE_M.contains(1.0)


if __name__ == "__main__":
    sys.stdout.write(table())
