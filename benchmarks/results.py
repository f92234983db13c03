"""Where the benchmarks put their measured numbers: ``docs/results/<benchmark>.json``.

Each file holds the numbers of the last run together with what produced them: the
benchmark's name, the git commit of the checkout it ran on (``git rev-parse --short HEAD``),
whether that checkout had uncommitted changes to tracked files, the command line and the
machine (its CPU model and core count: CPU seconds measured on one machine are not those of
another, which is why the benchmarks also print ratios against a baseline of the same run). A
``--quick`` (smoke-size) run writes ``<benchmark>.quick.json`` instead, so that it never
replaces the numbers of a full run.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = ROOT / "docs" / "results"


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                             check=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def commit() -> str | None:
    """Short hash of the checked-out commit (None outside a git checkout)."""
    return _git("rev-parse", "--short", "HEAD")


def worktree_clean() -> bool | None:
    """Whether tracked files match the commit (None outside a git checkout)."""
    status = _git("status", "--porcelain", "--untracked-files=no")
    return None if status is None else status == ""


def command(name: str, argv: list[str] | None = None) -> str:
    """The command line as run from the repository root: ``python -m benchmarks.NAME ...``."""
    args = sys.argv[1:] if argv is None else argv
    return shlex.join(["python", "-m", f"benchmarks.{name}", *args])


def default_path(name: str, quick: bool = False) -> Path:
    """docs/results/NAME.json, or NAME.quick.json for a smoke-size run."""
    return RESULTS_DIR / f"{name}{'.quick' if quick else ''}.json"


def machine() -> dict[str, Any]:
    """The machine a benchmark runs on: CPU model (``/proc/cpuinfo``'s model name where
    there is one), logical cores, the 1-minute load average at the call (None where the
    platform has none) and the Python version."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load: float | None = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = None
    return {"cpu": cpu, "cores": os.cpu_count(), "load_average_1min": load,
            "python": platform.python_version()}


def _finite(obj: Any) -> Any:
    """NaN / inf -> None, so that the file is strict JSON."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Mapping):
        return {str(k): _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


def write(name: str, numbers: Mapping[str, Any], *, quick: bool = False,
          path: Path | None = None, argv: list[str] | None = None) -> Path:
    """Write ``numbers`` with the run's provenance (benchmark, commit, worktree_clean,
    command, machine) to ``path`` (default: :func:`default_path`); returns the path
    written."""
    meta = {"benchmark": name, "commit": commit(), "worktree_clean": worktree_clean(),
            "command": command(name, argv), "machine": machine()}
    clash = set(meta) & set(numbers)
    if clash:
        raise ValueError(f"numbers must not use the provenance keys {sorted(clash)}")
    path = default_path(name, quick) if path is None else Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_finite({**meta, **numbers}), indent=2) + "\n")
    print(f"wrote {path}")
    return path
