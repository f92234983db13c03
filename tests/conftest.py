"""Shared fixtures: the FMUs are built once per test run into build/ (or PYFMU_BUILD_DIR)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session", autouse=True)
def built_fmus() -> None:
    from pyfmu_wrapper import fmus

    fmus.ensure_built()
