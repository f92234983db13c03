"""Every verb's --help: the common options, every default stated with its value, no code names;
the execution options where steady states run on dask; --quiet prints nothing but errors."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pyfmu_wrapper import cli
from pyfmu_wrapper.cli import common

ROOT = Path(__file__).resolve().parents[1]
VERBS = tuple(cli.VERBS)
# the verbs that compute many steady states: the same --workers/--scheduler/--progress
DASK_VERBS = ("frc", "sweep", "paper")


def verb_parsers() -> dict[str, argparse.ArgumentParser]:
    ap = cli.parser()
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def help_text(verb: str) -> str:
    return verb_parsers()[verb].format_help()


def test_every_verb_is_registered_and_in_the_readme_table() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert set(verb_parsers()) == set(VERBS)
    for verb in VERBS:
        assert re.search(rf"^\| `{verb}\b", readme, re.M), f"{verb} missing in README's table"


@pytest.mark.parametrize("verb", VERBS)
def test_help_lists_the_common_options(verb: str) -> None:
    text = help_text(verb)
    for option in common.COMMON_OPTIONS:
        assert option in text, f"{verb} --help does not list {option}"
    if verb in DASK_VERBS:
        for option in common.EXECUTION_OPTIONS:
            assert option in text, f"{verb} --help does not list {option}"


@pytest.mark.parametrize("verb", VERBS)
def test_help_states_every_default(verb: str) -> None:
    """Each option that takes a value says its default; flags are off by default."""
    p = verb_parsers()[verb]
    fmt = p._get_formatter()
    missing = []
    for action in p._actions:
        if not action.option_strings or action.nargs == 0:
            continue  # positionals, --help and flags
        rendered = fmt._expand_help(action) if action.help else ""
        if "default" not in rendered:
            missing.append(action.option_strings[0])
    assert not missing, f"{verb}: options whose --help states no default: {missing}"


@pytest.mark.parametrize("verb", VERBS)
def test_help_shows_values_not_code_names(verb: str) -> None:
    text = help_text(verb)
    assert not re.search(r"\b(master|limits|fmus|relations)\.[A-Z_]{3,}", text), text


def test_help_defaults_match_the_fmus_and_the_master() -> None:
    """The default values quoted in the help texts are the FMU start values and the master's
    defaults (read from the variable tables and pyfmu_wrapper.master, not from the help)."""
    from pyfmu_wrapper import master

    def start(model: str, name: str) -> float:
        doc = tomllib.loads((ROOT / "fmu_src" / model / "variables.toml").read_text())
        return next(float(v["start"]) for v in doc["variables"] if v["name"] == name)

    def flat(verb: str) -> str:
        return " ".join(help_text(verb).split())

    assert f"the FMU's, {start('main_structure', 'crank_amplitude'):g})" in flat("frc")
    assert f"the FMU's, {start('cvt_controller', 'actuator_rate'):g})" in flat("runup")
    assert f"the FMU's, {start('tmd_cvt', 'cvt_ratio_max'):g})" in flat("linearise")
    rig = flat("rig")
    assert f"(default: {master.DEFAULT_SCHEME})" in rig
    for scheme, h in master.DEFAULT_STEP.items():
        assert f"{scheme} {h:g}" in rig


def test_build_offers_the_options_of_build_tools() -> None:
    from build_tools.__main__ import add_arguments

    ref = argparse.ArgumentParser()
    add_arguments(ref)
    wanted = {o for a in ref._actions for o in a.option_strings if o not in ("-h", "--help")}
    text = help_text("build")
    assert {"--docs", "--sanitize", "--no-fmi3"} <= wanted
    for option in wanted:
        assert option in text


def test_default_output_folders() -> None:
    for verb, out in (("runup", "out/runup"), ("diagnose", "out/diagnosis"),
                      ("frc", "out/frc"), ("sweep", "out/sweep"), ("rig", "out/rig"),
                      ("paper", "out/paper")):
        args = ["data.csv"] if verb == "diagnose" else []
        ns = verb_parsers()[verb].parse_args(args)
        assert ns.out == Path(out), verb


def test_progress_setting_follows_quiet_and_progress() -> None:
    p = verb_parsers()["sweep"]
    assert common.progress_setting(p.parse_args([])) is None
    assert common.progress_setting(p.parse_args(["--progress"])) is True
    assert common.progress_setting(p.parse_args(["--quiet"])) is False
    assert common.progress_setting(p.parse_args(["--quiet", "--progress"])) is False


def test_workers_text() -> None:
    assert common.workers_text(0) == "serially"
    assert common.workers_text(1) == "on 1 worker"
    assert common.workers_text(2) == "on 2 workers"


def test_quiet_prints_nothing(tmp_path: Path) -> None:
    """rig prints its summary; with --quiet nothing, and it writes the same files."""
    cmd = [sys.executable, "-m", "pyfmu_wrapper", "rig", "--t-end", "0.1"]
    loud = subprocess.run([*cmd, "--out", str(tmp_path / "loud")], capture_output=True,
                          text=True)
    quiet = subprocess.run([*cmd, "--out", str(tmp_path / "quiet"), "--quiet"],
                           capture_output=True, text=True)
    assert loud.returncode == quiet.returncode == 0, loud.stderr + quiet.stderr
    assert '"max_abs_error_m"' in loud.stdout
    assert quiet.stdout == "" and quiet.stderr == ""
    assert sorted(p.name for p in (tmp_path / "quiet").iterdir()) == \
        sorted(p.name for p in (tmp_path / "loud").iterdir()) != []


def test_quiet_keeps_errors() -> None:
    r = subprocess.run([sys.executable, "-m", "pyfmu_wrapper", "rig", "--t-end", "0",
                        "--quiet"], capture_output=True, text=True)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("error: --t-end 0")


def test_report_prints_value_plus_minus_stderr() -> None:
    """diagnose's report.md: the standard error to two significant digits, the value to the
    same decimal place, no unit for dimensionless parameters."""
    from pyfmu_wrapper.apps.diagnosis.report import plus_minus, with_uncertainty

    assert plus_minus(0.03065, 0.001) == "0.0307 ± 0.0010"
    assert plus_minus(0.03065, 0.00114) == "0.0307 ± 0.0011"
    assert plus_minus(98.47, 1.26) == "98.5 ± 1.3"
    assert plus_minus(1234.5, 37.0) == "1234 ± 37"
    assert plus_minus(0.5, float("nan")) == "0.5"
    assert with_uncertainty({"value": 0.03065, "stderr": 0.001, "unit": "1"}) == \
        "0.0307 ± 0.0010"
    assert with_uncertainty({"value": 98.47, "stderr": 1.26, "unit": "rad/s"}) == \
        "98.5 ± 1.3 rad/s"
