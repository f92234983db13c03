"""Compliance suite: collects each check's outcome per FMU and prints a summary table at
the end of the pytest run (check -> result per FMU). The outcome travels in the test report's
user_properties, so the table is complete when pytest-xdist runs the tests in worker
processes (the reports reach the controller, which prints the summary)."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

_RESULTS: dict[tuple[str, str], list[str]] = defaultdict(list)


@pytest.fixture(scope="session")
def asan_build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """ASan+UBSan FMUs built from the current sources (checks that --sanitize works), shared
    by the sanitizer tests of every module."""
    # under pytest-xdist every worker has a session of its own: the first builds into the
    # run's shared temporary folder, under a lock, and the others use that build
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent
    out = root / "asan"
    with open(root / "asan.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "built").exists():
            proc = subprocess.run([sys.executable, "-m", "build_tools", "--out", str(out),
                                   "--sanitize"], capture_output=True, text=True,
                                  cwd=Path(__file__).resolve().parents[2])
            assert proc.returncode == 0, proc.stdout + proc.stderr
            (out / "built").touch()
    return out


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "compliance_check(name): row of the summary table")


def _fmu_of(item: pytest.Item) -> str:
    params = getattr(getattr(item, "callspec", None), "params", {})
    for key in ("fmu", "ident"):
        if key in params:
            return str(params[key])
    if "pair" in params:                # "A<-B": B's state handed to A, a check of A
        return str(params["pair"]).split("<-")[0]
    return str(getattr(getattr(item, "cls", None), "fmu_id", "all"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    rep = outcome.get_result()
    marker = item.get_closest_marker("compliance_check")
    if marker is None:
        return
    if rep.when == "call" or (rep.when == "setup" and not rep.passed):
        result = "skipped" if rep.skipped else ("passed" if rep.passed else "FAILED")
        rep.user_properties.append(("compliance", (marker.args[0], _fmu_of(item), result)))


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    for key, value in report.user_properties:
        if key == "compliance":
            check, fmu, result = value
            _RESULTS[(check, fmu)].append(result)


def pytest_terminal_summary(terminalreporter, exitstatus: int) -> None:
    if not _RESULTS:
        return
    checks = sorted({c for c, _ in _RESULTS}, key=lambda c: list(_RESULTS).index(
        next(k for k in _RESULTS if k[0] == c)))
    columns = sorted({f for _, f in _RESULTS})
    width = max(len(c) for c in checks) + 2
    cell = max(16, max(len(f) for f in columns) + 2)
    tr = terminalreporter
    tr.section("FMU compliance summary")
    tr.write_line("check".ljust(width) + "".join(f.ljust(cell) for f in columns))
    for c in checks:
        cells = []
        for f in columns:
            res = _RESULTS.get((c, f))
            if not res:
                cells.append("-")
            elif "FAILED" in res:
                cells.append(f"FAIL {res.count('FAILED')}/{len(res)}")
            elif "skipped" in res:
                cells.append(f"SKIP {res.count('skipped')}/{len(res)}")
            else:
                cells.append(f"pass {len(res)}")
        tr.write_line(c.ljust(width) + "".join(x.ljust(cell) for x in cells))
