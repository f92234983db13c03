"""The amplitude convention: one switch on every verb and example, simulated (not rescaled),
and stated by every output (JSON field, same-stem JSON next to every CSV, plot title)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pyfmu_wrapper import cli, conventions, plots, relations
from pyfmu_wrapper.analysis import frc
from tests import examples_run

A = 0.02955                        # eq 14 as printed, independent of the module's constant
LABEL = {"as_printed": "A as printed (0.02955 m)", "paper_scale": "(0.014775 m)"}


def stated(doc: dict, name: str) -> None:
    assert doc["convention"] == name
    assert doc["crank_amplitude_m"] == pytest.approx(A if name == "as_printed" else A / 2,
                                                     rel=1e-15)
    assert doc["convention_description"]


def csv_states(csv_path: Path, name: str) -> None:
    """The rule for CSVs: NAME.json next to NAME.csv carries the convention fields."""
    assert csv_path.stat().st_size > 0
    stated(json.loads(csv_path.with_suffix(".json").read_text()), name)
    assert conventions.read_csv_convention(csv_path) == name


def png_states(png: Path, name: str) -> None:
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert LABEL[name] in plots.png_title(png)


def test_the_two_conventions_and_the_default():
    assert conventions.resolve(None) is conventions.CONVENTIONS["as_printed"]
    assert conventions.get("as_printed").crank_amplitude_m == A
    assert conventions.get("paper_scale").crank_amplitude_m == A / 2
    assert conventions.get("paper_scale").params() == {"crank_amplitude": A / 2}
    custom = conventions.resolve(None, 0.01)
    assert custom.name == "custom" and custom.params() == {"crank_amplitude": 0.01}
    assert "0.01 m" in custom.label


@pytest.mark.parametrize("call, words", [
    (lambda: conventions.resolve("paper_scale", 0.01), ("convention", "crank_amplitude")),
    (lambda: conventions.from_params("as_printed", {"crank_amplitude": A}),
     ("convention", "crank_amplitude")),
    (lambda: conventions.get("half"), ("convention", "'half'", "as_printed")),
    (lambda: conventions.resolve(None, -1.0), ("crank_amplitude",)),
])
def test_bad_requests_name_the_fields(call, words):
    with pytest.raises(ValueError) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg and all(w in msg for w in words)


def test_cli_refuses_a_convention_with_an_explicit_amplitude(tmp_path, capsys):
    rc = cli.main(["frc", "--convention", "paper_scale", "--crank-amplitude", "0.01",
                   "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and "--convention paper_scale" in err and "--crank-amplitude 0.01" in err
    assert not (tmp_path / "x").exists()


def test_help_names_the_default():
    text = cli.parser()._subparsers._group_actions[0].choices["frc"].format_help()
    assert "--convention" in text and "as_printed" in text and "default" in text


def test_frc_verb_states_the_convention_and_writes_a_png(tmp_path):
    for name in ("as_printed", "paper_scale"):
        out = tmp_path / name
        assert cli.main(["frc", "--inertance", "7.2", "--speeds", "190", "230", "10",
                         "--convention", name, "--out", str(out)]) == 0
        stated(json.loads((out / "frc.json").read_text()), name)
        csv_states(out / "frc.csv", name)
        png_states(out / "frc.png", name)
        import matplotlib.image

        img = matplotlib.image.imread(out / "frc.png")
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
    # omitted: as_printed, the FMU default
    assert cli.main(["frc", "--speeds", "200", "220", "10", "--out", str(tmp_path / "d")]) == 0
    stated(json.loads((tmp_path / "d" / "frc.json").read_text()), "as_printed")


def test_paper_scale_is_close_to_half_but_not_exactly(tmp_path):
    """Dry friction (d = 11 N) makes the response nonlinear in A: at the FRC's peak the
    as_printed amplitude is close to twice the paper_scale one, not exactly twice; in the
    friction-dominated valley (220-230 rpm) the factor falls well below 2. Without friction
    the equations are linear and the factor is 2 to solver precision (the oracle that the
    two runs really use A and A/2)."""
    docs = {}
    for name in ("as_printed", "paper_scale"):
        out = tmp_path / name
        assert cli.main(["frc", "--inertance", "7.2", "--speeds", "190", "230", "10",
                         "--convention", name, "--out", str(out)]) == 0
        docs[name] = json.loads((out / "frc.json").read_text())
    full = np.array(docs["as_printed"]["amplitude_m"])
    half = np.array(docs["paper_scale"]["amplitude_m"])
    ratio = full / half
    k = int(np.argmax(full))
    assert 0.01 < abs(ratio[k] - 2.0) < 0.2
    assert np.all((ratio > 1.0) & (ratio < 2.5))
    assert ratio.min() < 1.8                     # far from a rescaling off the peak
    r = relations.ratio_for_inertance(7.2)
    speeds = docs["as_printed"]["speeds_rpm"]
    lin = [frc.frc(speeds, r, {"crank_amplitude": a, "friction_force": 0.0})
           for a in (A, A / 2)]
    np.testing.assert_allclose(lin[0] / lin[1], 2.0, rtol=1e-5)


def test_sweep_and_rig_state_the_convention(tmp_path):
    out = tmp_path / "sweep"
    assert cli.main(["sweep", "--speeds", "210", "230", "20", "--inertances", "7.2",
                     "--no-tmd", "--workers", "0", "--convention", "paper_scale",
                     "--out", str(out)]) == 0
    doc = json.loads((out / "sweep.json").read_text())
    stated(doc, "paper_scale")
    assert doc["params"]["crank_amplitude"] == A / 2
    csv_states(out / "sweep.csv", "paper_scale")
    rig = tmp_path / "rig"
    assert cli.main(["rig", "--t-end", "0.5", "--convention", "paper_scale",
                     "--out", str(rig)]) == 0
    stated(json.loads((rig / "rig.json").read_text()), "paper_scale")
    csv_states(rig / "rig.csv", "paper_scale")
    png_states(rig / "rig.png", "paper_scale")
    assert "x difference" not in plots.png_title(rig / "rig.png")   # titles, not labels
    assert "max |difference|" in plots.png_title(rig / "rig.png")


def test_the_convention_reaches_the_simulation_of_rig(tmp_path):
    """The co-simulation runs with the convention's amplitude: from rest, x under
    as_printed is close to twice x under paper_scale (not exactly: dry friction)."""
    x = {}
    for name in ("as_printed", "paper_scale"):
        out = tmp_path / name
        assert cli.main(["rig", "--t-end", "0.5", "--convention", name,
                         "--out", str(out)]) == 0
        x[name] = np.loadtxt(out / "rig.csv", delimiter=",", skiprows=1)[:, 1]
    q = np.max(np.abs(x["as_printed"])) / np.max(np.abs(x["paper_scale"]))
    assert 1e-3 < abs(q - 2.0) < 0.3


def test_runup_verb_states_the_convention(tmp_path):
    out = tmp_path / "runup"
    assert cli.main(["runup", "--out", str(out), "--duration", "2", "--hold", "0.5",
                     "--tail", "0.5", "--lo", "215", "--hi", "225", "--quiet",
                     "--convention", "paper_scale"]) == 0
    for name in ("runup.json", "runup_details.json"):
        stated(json.loads((out / name).read_text()), "paper_scale")
    details = json.loads((out / "runup_details.json").read_text())
    assert details["scenario"]["structure_params"] == {"crank_amplitude": A / 2}
    for d in ("up", "down"):
        csv_states(out / f"runup_{d}.csv", "paper_scale")
    for name in ("runup_displacement.png", "runup_ratio.png"):
        png_states(out / name, "paper_scale")
    assert "run-up" in plots.png_title(out / "runup_displacement.png")


def run_example(script: str, *args: str) -> str:
    return examples_run.run_example(script, *args, timeout=300)


def test_one_frc_example_states_the_convention_and_refines_its_peak(tmp_path):
    run_example("one_frc.py", "--inertance", "7.2", "--speeds", "190", "204", "2",
                "--convention", "paper_scale", "--out", str(tmp_path))
    csv_states(tmp_path / "one_frc.csv", "paper_scale")
    png_states(tmp_path / "one_frc.png", "paper_scale")
    doc = json.loads((tmp_path / "one_frc.json").read_text())
    grid = np.loadtxt(tmp_path / "one_frc.csv", delimiter=",", skiprows=1)
    fine = np.array(doc["peak_refinement"]["speeds_rpm"])
    k = int(np.argmax(grid[:, 1]))
    assert fine.size > 10 and grid[k - 1, 0] < fine.min() and fine.max() < grid[k + 1, 0]
    # the drawn peak is the refined one: at least the grid's maximum, found off the grid
    assert doc["peak"]["amplitude_m"] >= grid[k, 1]
    res = frc.resonance(relations.ratio_for_inertance(7.2), {"crank_amplitude": A / 2},
                        bracket_rpm=(grid[k - 1, 0], grid[k + 1, 0]))
    assert doc["peak"]["speed_rpm"] == pytest.approx(res.speed_rpm, abs=0.2)
    assert doc["peak"]["amplitude_m"] == pytest.approx(res.amplitude_m, rel=2e-3)


def test_pair_example_states_the_convention(tmp_path):
    run_example("cosimulate_pair.py", "--t-end", "0.3", "--convention", "paper_scale",
                "--out", str(tmp_path))
    csv_states(tmp_path / "pair.csv", "paper_scale")
    png_states(tmp_path / "pair.png", "paper_scale")


def test_envelope_example_refuses_both_options(tmp_path):
    proc = examples_run.example_process("envelope.py", "--convention", "as_printed",
                                        "--crank-amplitude", "0.01", "--out", str(tmp_path),
                                        timeout=120)
    assert proc.returncode != 0
    assert "--convention as_printed and --crank-amplitude 0.01" in proc.stderr


@pytest.mark.slow
def test_envelope_and_runup_examples_state_the_convention(tmp_path):
    run_example("envelope.py", "--n-inertances", "3", "--speeds", "190", "200", "5",
                "--workers", "1", "--convention", "paper_scale", "--out", str(tmp_path / "e"))
    csv_states(tmp_path / "e" / "envelope.csv", "paper_scale")
    stated(json.loads((tmp_path / "e" / "envelope_grid.json").read_text()), "paper_scale")
    png_states(tmp_path / "e" / "envelope.png", "paper_scale")
    run_example("runup.py", "--duration", "2", "--convention", "paper_scale",
                "--out", str(tmp_path / "r"))
    csv_states(tmp_path / "r" / "example_runup.csv", "paper_scale")
    png_states(tmp_path / "r" / "example_runup.png", "paper_scale")


@pytest.mark.slow
def test_paper_outputs_state_the_figures_convention(tmp_path):
    from pyfmu_wrapper.apps import paper

    st = paper.Settings(speeds_rpm=np.array([200.0, 225.0, 250.0]),
                        frc_speeds_rpm=np.array([200.0, 225.0, 250.0]), n_inertances=4,
                        n_workers=1, progress=False, cosim_check=False)
    paper.reproduce(tmp_path, st)
    details = json.loads((tmp_path / "details.json").read_text())
    name = details["figures_convention"]
    stated(details, name)
    for stem in ("fig4_no_tmd", "fig5_six_frcs", "fig6_envelope", "fig7_widened"):
        csv_states(tmp_path / f"{stem}.csv", name)
        png_states(tmp_path / f"{stem}.png", name)
    csv_states(tmp_path / "envelope_grid.csv", name)
    cols = json.loads((tmp_path / "fig4_no_tmd.json").read_text())["columns"]
    assert cols["no_tmd_as_printed_m"]["convention"] == "as_printed"
    assert cols["no_tmd_paper_scale_m"]["crank_amplitude_m"] == A / 2
