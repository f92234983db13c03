"""Shared helpers of the compliance suite: the FMUs under test and the summary marker."""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import pytest

from pyfmu_wrapper import fmus

F = TypeVar("F", bound=Callable[..., object])


def _fmus_in_build() -> tuple[str, ...]:
    """Every FMI 2.0 FMU in build/fmus (built first if missing)."""
    fmus.ensure_built()
    extras = [fmus.build_dir() / "fmus" / "fmi3" / f"{i}.fmu" for i in fmus.FMU_IDS]
    if not all(p.exists() for p in [*extras, fmus.build_dir() / "CoupledRig.ssp"]):
        # FMI 3.0 variants and the SSP come from the same build (python -m build_tools)
        from build_tools.__main__ import main as build_main

        assert build_main(["--out", str(fmus.build_dir())]) == 0, "python -m build_tools failed"
    found = sorted(p.stem for p in (fmus.build_dir() / "fmus").glob("*.fmu"))
    return tuple(found) or fmus.FMU_IDS


FMU_IDS = _fmus_in_build()
# every model also has an FMI 3.0 variant (Model Exchange + Co-Simulation)
FMI3_IDS = tuple(i for i in FMU_IDS if (fmus.build_dir() / "fmus" / "fmi3" / f"{i}.fmu").exists())


def check(name: str) -> Callable[[F], F]:
    """Mark a test as part of the named check in the summary table."""
    return pytest.mark.compliance_check(name)


def fmu_file(identifier: str, fmi_version: int = 2) -> str:
    """Path of an FMU in build/fmus (fmus/fmi3 for FMI 3.0) as a string fmus.info accepts."""
    sub = "fmus" if fmi_version == 2 else "fmus/fmi3"
    return str(fmus.build_dir() / sub / f"{identifier}.fmu")
