"""The scripts of examples/ run as a user runs them: a fresh interpreter, the script's path."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def example_process(script: str, *args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    """examples/<script> run with args, its output captured as text."""
    return subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True,
                          text=True, timeout=timeout)


def run_example(script: str, *args: str, timeout: float) -> str:
    """Standard output of examples/<script> run with args; the test fails, showing the end of
    standard error, unless the script exits 0."""
    proc = example_process(script, *args, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout
