"""The FRC examples run end to end on small grids and write what they promise."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from tests.examples_run import run_example


def run(script: str, *args: str) -> str:
    return run_example(script, *args, timeout=120)


def test_one_frc(tmp_path):
    out = run("one_frc.py", "--inertance", "7.2", "--speeds", "200", "240", "10", "--out",
              str(tmp_path))
    assert "converged 5/5" in out
    data = np.loadtxt(tmp_path / "one_frc.csv", delimiter=",", skiprows=1)
    assert data.shape == (5, 3)
    k = list(data[:, 0]).index(220.0)
    assert data[k, 1] < data[k, 2] / 5          # the TMD reduces the response near resonance
    assert (tmp_path / "one_frc.png").stat().st_size > 1000


def test_envelope(tmp_path):
    out = run("envelope.py", "--n-inertances", "4", "--speeds", "210", "240", "15",
              "--workers", "1", "--out", str(tmp_path))
    assert "all converged: True" in out
    rows = list(csv.DictReader((tmp_path / "envelope.csv").open()))
    assert len(rows) == 3
    for r in rows:
        assert float(r["envelope_m"]) > 0
        assert 2.4 <= float(r["envelope_inertance_kg"]) <= 12.0
    assert json.loads((tmp_path / "envelope_grid.json").read_text())["n_workers"] == 1
    assert (tmp_path / "envelope.png").stat().st_size > 1000


@pytest.mark.slow
def test_dask_cluster_sweep(tmp_path):
    out = run("dask_cluster_sweep.py", "--workers", "2", "--speeds", "200", "240", "20",
              "--inertances", "4.2", "9.3", "--out", str(tmp_path))
    assert "started a LocalCluster at tcp://" in out
    assert "on 2 workers" in out and "all converged: True" in out
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert len(doc["amplitude_m"]) == 3 and len(doc["amplitude_m"][0]) == 3
