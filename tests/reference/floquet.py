"""Oracle for Floquet multipliers: the eigenvalues of a central-difference monodromy of an
FMU's period map at solver_rtol 1e-12 (pyfmu_wrapper.analysis.period_map.central_monodromy),
independent of the variational equations the continuation reports."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis.period_map import FmuPeriodMap, central_monodromy, state_names


@dataclass(frozen=True)
class CentralMonodromy:
    """The monodromy (rows and columns in ``states`` order) and its eigenvalues."""

    monodromy: np.ndarray
    states: list[str]
    multipliers: np.ndarray


def central_difference_multipliers(identifier: str, speed_rpm: float,
                                   fixed: Mapping[str, float],
                                   state: Mapping[str, float]) -> CentralMonodromy:
    """The monodromy and multipliers of the orbit from ``state`` (by name) of
    ``identifier`` at ``speed_rpm`` with parameters/inputs ``fixed``; asserts that the state
    is an orbit of the tight map (an orbit of the rtol 1e-8 map is one of the rtol 1e-12 map
    to ~1e-8)."""
    inst = fmus.Instance(identifier)
    try:
        pm = FmuPeriodMap(inst, speed_rpm, {**fixed, "solver_rtol": 1e-12},
                          state_names(identifier))
        z = np.array([state[s] for s in pm.states])
        np.testing.assert_allclose(pm(z), z, rtol=0, atol=1e-7 * np.max(np.abs(z)))
        M = central_monodromy(pm, z, np.maximum(np.abs(z), 1e-3 * np.max(np.abs(z))))
    finally:
        inst.free()
    return CentralMonodromy(M, list(pm.states), np.linalg.eigvals(M))
