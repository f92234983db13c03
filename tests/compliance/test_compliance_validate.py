"""Static checks of every FMU: fmpy's validation and fmu-manipulation-toolbox's checker."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from compliance_common import FMU_IDS, check, fmu_file
from fmpy import read_model_description
from fmpy.validation import validate_fmu


@check("fmpy validate")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_fmpy_validate(fmu: str) -> None:
    problems = validate_fmu(fmu_file(fmu))
    assert problems == [], problems


def fmutool() -> str:
    exe = Path(sys.executable).parent / "fmutool"
    found = str(exe) if exe.exists() else shutil.which("fmutool")
    assert found, ("fmutool not installed: pip install fmu-manipulation-toolbox "
                   "(pinned in pyproject.toml [test])")
    return found


def fmutool_check(path: str) -> str:
    proc = subprocess.run([fmutool(), "-input", path, "-check"], capture_output=True,
                          text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "ERROR" not in out.upper().replace("NO SEMANTIC ERROR", ""), out
    return out


@check("fmutool -check")
@pytest.mark.parametrize("fmu", FMU_IDS)
def test_fmutool_check(fmu: str) -> None:
    out = fmutool_check(fmu_file(fmu))
    version = read_model_description(fmu_file(fmu), validate=False).fmiVersion
    assert f"compliant with FMI-{version}" in out, out
