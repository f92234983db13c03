"""FRCs, the envelope, bad sweep requests and the dask sweep's determinism."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from pyfmu_wrapper.analysis import frc, sweep
from pyfmu_wrapper.apps import paper
from tests.reference import oracle

SERIAL = sweep.Execution(n_workers=0, progress=False)


def test_no_tmd_resonance_matches_the_analytic_peak():
    p = oracle.PAPER
    M, K, C = p["M"], p["K"], p["C"]
    wn = math.sqrt(7 * K / M)
    zeta = C / (2 * math.sqrt(7 * K * M))
    w_peak = wn * math.sqrt(1 - 2 * zeta ** 2)
    peak = frc.resonance(None)
    s, amp = peak.speed_rpm, peak.amplitude_m
    assert s == pytest.approx(w_peak * 30 / math.pi, abs=0.01)
    assert amp == pytest.approx(abs(oracle.linear_response(s, None)[0]), rel=3e-3)


def test_frc_linear_matches_analytic_curve():
    r = oracle.ratio_for(5.2)
    speeds = np.linspace(150, 250, 11)
    amp = frc.frc(speeds, r, {"friction_force": 0.0})
    ref = np.array([abs(oracle.linear_response(s, r)[0]) for s in speeds])
    np.testing.assert_allclose(amp, ref, rtol=3e-3)


def test_envelope_picks_the_minimum_and_its_inertance():
    a = np.array([[3.0, 1.0, 5.0], [2.0, 4.0, 0.5], [9.0, 9.0, 9.0]])
    env, I = frc.envelope(a, [2.4, 7.2, 12.0])
    np.testing.assert_array_equal(env, [2.0, 1.0, 0.5])
    np.testing.assert_array_equal(I, [7.2, 2.4, 7.2])
    with pytest.raises(ValueError, match="amplitudes"):
        frc.envelope(a, [1.0, 2.0])


def test_envelope_is_below_every_frc_and_below_no_tmd_near_resonance():
    I = frc.inertance_grid(n=5)
    res = sweep.run_sweep(sweep.SweepGrid([215.0, 225.5, 235.0], inertances_kg=I, no_tmd=True),
                          execution=SERIAL)
    env, env_I = frc.envelope(res.amplitude_m[1:], I)
    assert np.all(env[None, :] <= res.amplitude_m[1:])
    assert np.all(env < res.amplitude_m[0])           # the TMD helps around the resonance
    assert set(env_I) <= set(I)


@pytest.mark.parametrize("kw,field", [
    (dict(speeds_rpm=[], inertances_kg=[7.2]), "speeds_rpm"),
    (dict(speeds_rpm=[220.0, 0.0], inertances_kg=[7.2]), "speeds_rpm"),
    (dict(speeds_rpm=[-10.0], inertances_kg=[7.2]), "speeds_rpm"),
    (dict(speeds_rpm=[220.0], cvt_ratios=[2.0]), "cvt_ratios"),
    (dict(speeds_rpm=[220.0], cvt_ratios=[]), "cvt_ratios"),
    (dict(speeds_rpm=[220.0], inertances_kg=[13.0]), "inertances_kg"),
    (dict(speeds_rpm=[220.0], inertances_kg=[]), "inertances_kg"),
    (dict(speeds_rpm=[220.0]), "cvt_ratios, inertances_kg"),
])
def test_bad_sweep_request_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        sweep.run_sweep(sweep.SweepGrid(**kw), execution=SERIAL)


@pytest.mark.parametrize("speeds,ratio,field", [
    ([], 1.0, "speeds_rpm"), ([0.0], 1.0, "speeds_rpm"), ([220.0], 5.0, "cvt_ratios")])
def test_bad_frc_request_names_the_field(speeds, ratio, field):
    with pytest.raises(ValueError, match=field):
        frc.frc(speeds, ratio)


def test_widened_range_accepts_19_5_kg_only_when_widened():
    with pytest.raises(ValueError, match="inertances_kg"):
        frc.ratios_for_inertances([19.5])
    r = frc.ratios_for_inertances([19.5], {"cvt_ratio_max": paper.widened_cvt_ratio_max()})
    assert oracle.inertance(float(r[0])) == pytest.approx(19.5, rel=1e-9)


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0")
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def test_dask_sweep_is_deterministic(client, tmp_path):
    speeds = [180.0, 200.0, 220.0, 240.0]
    I = [2.4, 7.2, 12.0]
    grid = sweep.SweepGrid(speeds, inertances_kg=I, no_tmd=True)
    a = sweep.run_sweep(grid, execution=sweep.Execution(client=client, batch_speeds=1),
                        out_dir=tmp_path, stem="a")
    b = sweep.run_sweep(grid, execution=sweep.Execution(client=client, batch_speeds=3,
                                                        progress=False))
    c = sweep.run_sweep(grid, execution=SERIAL)
    assert a.n_workers == 2
    for f in sweep.FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    np.testing.assert_array_equal(a.amplitude_m, c.amplitude_m)
    assert a.converged.all()
    # the files hold the same numbers
    rows = list(csv.DictReader((tmp_path / "a.csv").open()))
    assert len(rows) == 4 * 4
    got = {(int(r["setting"]), float(r["speed_rpm"])): float(r["amplitude_m"]) for r in rows}
    assert got[(2, 220.0)] == a.amplitude_m[2, 2]
    doc = json.loads((tmp_path / "a.json").read_text())
    assert doc["amplitude_m"] == a.amplitude_m.tolist()
    assert doc["inertances_kg"][0] is None and doc["inertances_kg"][2] == 7.2


def test_sweep_settings_are_the_fmus_inertance_and_damping():
    r = [oracle.ratio_for(2.4), 1.2]
    res = sweep.run_sweep(sweep.SweepGrid([220.0], cvt_ratios=r, no_tmd=True), execution=SERIAL)
    assert res.cvt_ratios == [None, *r]
    assert res.inertances_kg[0] is None and res.dampings_Ns_m[0] is None
    for i, ratio in enumerate(r, start=1):
        assert res.inertances_kg[i] == pytest.approx(oracle.inertance(ratio), rel=1e-12)
        assert res.dampings_Ns_m[i] == pytest.approx(oracle.damping(ratio), rel=1e-12)


def test_frc_verb_writes_csv_and_json(tmp_path, capsys):
    from pyfmu_wrapper import cli

    assert cli.main(["frc", "--inertance", "7.2", "--speeds", "210", "230", "10", "--out",
                     str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "frc.json").read_text())
    assert doc["speeds_rpm"] == [210.0, 220.0, 230.0] and doc["all_converged"]
    data = np.loadtxt(tmp_path / "frc.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 1], doc["amplitude_m"], rtol=1e-9)
    assert cli.main(["frc", "--inertance", "30", "--out", str(tmp_path)]) == 2
    assert "inertance 30" in capsys.readouterr().err


def test_sweep_through_the_cosimulated_pair_matches_coupledrig():
    grid = sweep.SweepGrid([200.0, 230.0], inertances_kg=[4.2, 9.3], no_tmd=True)
    co = sweep.run_sweep(grid, path="cosim", execution=SERIAL)
    ref = sweep.run_sweep(grid, execution=SERIAL)
    assert co.path == "cosim" and co.converged.all()
    np.testing.assert_allclose(co.amplitude_m, ref.amplitude_m, rtol=1e-3)
    np.testing.assert_array_equal(co.amplitude_m[0], ref.amplitude_m[0])   # no TMD: same FMU


def test_sweep_verb_and_its_bad_requests(tmp_path, capsys):
    from pyfmu_wrapper import cli

    assert cli.main(["sweep", "--speeds", "210", "230", "20", "--inertances", "7.2",
                     "--no-tmd", "--workers", "0", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["inertances_kg"] == [None, 7.2] and len(doc["amplitude_m"][1]) == 2
    assert cli.main(["sweep", "--ratios", "9", "--workers", "0", "--out", str(tmp_path)]) == 2
    assert "cvt_ratios" in capsys.readouterr().err
    assert cli.main(["sweep", "--speeds", "-5", "5", "5", "--workers", "0",
                     "--out", str(tmp_path)]) == 2
    assert "speeds_rpm" in capsys.readouterr().err
