"""Logs stay readable: progress bars only on a terminal (or when forced, then a few redraws),
labels that say what runs, a bar that ends at total/total, and a dask run that ends without
shutdown noise."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pytest

from pyfmu_wrapper import progress as pg
from pyfmu_wrapper import relations
from pyfmu_wrapper.analysis.frc import frc_label


def test_no_bar_off_a_terminal(monkeypatch) -> None:
    err = io.StringIO()                     # not a terminal
    monkeypatch.setattr(sys, "stderr", err)
    items = [1, 2, 3]
    assert pg.shown(None) is False
    assert pg.progress(items, desc="x") is items          # untouched, no bar
    bar = pg.progress_bar(10, desc="x")
    bar.update(5)
    bar.close()
    assert err.getvalue() == ""
    assert pg.progress(items, desc="x", enabled=False) is items


def test_forced_bar_off_a_terminal_redraws_rarely_and_ends_at_total(monkeypatch) -> None:
    err = io.StringIO()
    monkeypatch.setattr(sys, "stderr", err)
    n = 2000
    for i in pg.progress(range(n), desc="FRC no TMD", unit="pt", enabled=True):
        if i == n - 1:
            break                                         # a loop that leaves at its end
    text = err.getvalue()
    draws = [d for d in text.replace("\n", "\r").split("\r") if d.strip()]
    assert 1 <= len(draws) <= 3, draws                   # start and end, not 2000 lines
    assert f"{n}/{n}" in draws[-1] and f"{n - 1}/{n}" not in text
    assert sum(f"{n}/{n}" in d for d in draws) == 1      # 100 % once
    assert draws[-1].startswith("FRC no TMD")


def test_terminal_decides_when_not_forced(monkeypatch) -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.setattr(sys, "stderr", Tty())
    assert pg.shown(None) is True and pg.shown(False) is False


def test_frc_labels_name_the_setting() -> None:
    assert frc_label(None) == "FRC no TMD"
    r = relations.ratio_for_inertance(7.2)
    assert frc_label(r) == f"FRC I=7.2 kg (r={r:.3f})"
    assert frc_label(r) == "FRC I=7.2 kg (r=1.390)"


@pytest.mark.slow
def test_dask_sweep_ends_without_log_noise(tmp_path: Path) -> None:
    """Two worker processes start and shut down; stderr stays empty (no CommClosedError, no
    nanny warnings, no bars in a non-terminal log) and stdout is the one result line."""
    cmd = [sys.executable, "-m", "pyfmu_wrapper", "sweep", "--speeds", "200", "220", "10",
           "--inertances", "7.2", "--workers", "2", "--out", str(tmp_path / "s")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stderr == ""
    assert len(r.stdout.splitlines()) == 1 and "on 2 workers" in r.stdout


@pytest.mark.slow
def test_serial_sweep_says_serially(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "pyfmu_wrapper", "sweep", "--speeds", "200", "210", "10",
           "--inertances", "7.2", "--workers", "0", "--out", str(tmp_path / "s")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "serially" in r.stdout and "0 workers" not in r.stdout
