"""The provenance every benchmark result file carries: commit, command and the machine it
was measured on (absolute CPU seconds differ between machines)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from benchmarks import results


def test_a_result_file_names_the_machine_it_was_measured_on(tmp_path: Path) -> None:
    path = results.write("some_benchmark", {"seconds": 1.5}, path=tmp_path / "r.json",
                         argv=["--quick"])
    doc = json.loads(path.read_text())
    assert doc["seconds"] == 1.5
    assert doc["command"] == "python -m benchmarks.some_benchmark --quick"
    m = doc["machine"]
    assert m["cores"] == os.cpu_count()
    assert isinstance(m["cpu"], str) and m["cpu"].strip()
    assert m["load_average_1min"] is None or m["load_average_1min"] >= 0.0
    assert m["python"].count(".") == 2


def test_numbers_may_not_overwrite_the_provenance(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="machine"):
        results.write("some_benchmark", {"machine": "mine"}, path=tmp_path / "r.json")
    assert not (tmp_path / "r.json").exists()
