"""Frequency response curves (FRCs), the no-TMD FRC (eq 14) and the envelope (Fig 6).

An FRC is the steady-state main-mass amplitude (pyfmu_wrapper.analysis.steady_state) over a grid of
servo speeds s [rpm] at one CVT setting. The envelope is, at each speed, the minimum of the
FRCs over a grid of inertances I (200 values over [2.4, 12] kg in Fig 6): the amplitude of the
structure when the CVT is always set to the best ratio. Serial functions live here; the dask
version of the grid is pyfmu_wrapper.analysis.sweep.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from .. import fmus, limits, relations
from ..progress import progress as show_progress
from .steady_state import (
    CosimOptions,
    MethodName,
    PathName,
    SteadyState,
    SteadyStateOptions,
    steady_state,
)

PAPER_INERTANCE_RANGE_KG = (2.4, 12.0)
PAPER_ENVELOPE_POINTS = 200


def _params_with_defaults(params: Mapping[str, float] | None,
                          identifier: str = "CoupledRig") -> dict[str, float]:
    p = dict(fmus.info(identifier).parameters())
    p.update(params or {})
    return p


def validate_speeds(speeds_rpm: Iterable[float]) -> np.ndarray:
    """Speeds as a float array; ValueError naming ``speeds_rpm`` if empty, non-finite,
    not > 0 or outside limits.SPEED_RPM."""
    try:
        s = np.atleast_1d(np.asarray(list(speeds_rpm), dtype=float))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"speeds_rpm: not a list of numbers ({exc})") from None
    if s.size == 0:
        raise ValueError("speeds_rpm: empty grid (give at least one speed in rpm)")
    bad = s[~np.isfinite(s) | (s <= 0)]
    if bad.size:
        raise ValueError(f"speeds_rpm: every speed must be finite and > 0 rpm; got {bad[:5]}")
    out = s[(s < limits.SPEED_RPM.lo) | (s > limits.SPEED_RPM.hi)]
    if out.size:
        raise ValueError(f"speeds_rpm: {out[:5]} outside the valid range "
                         f"{limits.SPEED_RPM.text()}")
    return s


def validate_ratios(cvt_ratios: Iterable[float], params: Mapping[str, float] | None = None
                    ) -> np.ndarray:
    """CVT ratios as a float array; ValueError naming ``cvt_ratios`` if empty or outside
    [cvt_ratio_min, cvt_ratio_max]."""
    p = _params_with_defaults(params)
    r = np.atleast_1d(np.asarray(list(cvt_ratios), dtype=float))
    if r.size == 0:
        raise ValueError("cvt_ratios: empty grid")
    lo, hi = p["cvt_ratio_min"], p["cvt_ratio_max"]
    bad = r[~np.isfinite(r) | (r < lo - 1e-12) | (r > hi + 1e-12)]
    if bad.size:
        raise ValueError(f"cvt_ratios: {bad[:5]} outside [cvt_ratio_min, cvt_ratio_max] = "
                         f"[{lo}, {hi}]")
    return r


def ratios_for_inertances(inertances_kg: Iterable[float],
                          params: Mapping[str, float] | None = None) -> np.ndarray:
    """CVT ratios for inertances I [kg] (inverse of eq 10); ValueError naming
    ``inertances_kg`` if empty or not reachable within the CVT range."""
    I = np.atleast_1d(np.asarray(list(inertances_kg), dtype=float))
    if I.size == 0:
        raise ValueError("inertances_kg: empty grid")
    out = np.empty_like(I)
    for i, value in enumerate(I):
        try:
            out[i] = relations.ratio_for_inertance(float(value), params)
        except ValueError as exc:
            raise ValueError(f"inertances_kg: {exc}") from None
    return out


def inertance_grid(lo_kg: float = PAPER_INERTANCE_RANGE_KG[0],
                   hi_kg: float = PAPER_INERTANCE_RANGE_KG[1],
                   n: int = PAPER_ENVELOPE_POINTS) -> np.ndarray:
    """n equally spaced inertances over [lo, hi] kg (Fig 6: 200 over [2.4, 12])."""
    if n < 1:
        raise ValueError(f"n = {n} must be >= 1")
    return np.linspace(lo_kg, hi_kg, n)


def frc_label(cvt_ratio: float | None, params: Mapping[str, float] | None = None) -> str:
    """The progress label of one FRC: ``FRC I=7.2 kg (r=1.390)``, or ``FRC no TMD``."""
    if cvt_ratio is None:
        return "FRC no TMD"
    p = relations._tmd_defaults()
    p.update(params or {})
    return f"FRC I={relations.inertance_of(cvt_ratio, p):.3g} kg (r={cvt_ratio:.3f})"


def frc_points(speeds_rpm: Iterable[float], cvt_ratio: float | None,
               params: Mapping[str, float] | None = None, *,
               identifier: str | None = None, path: PathName = "coupled",
               method: MethodName = "newton", options: SteadyStateOptions | None = None,
               cosim: CosimOptions | None = None, instance: fmus.Instance | None = None,
               progress: bool | None = False) -> list[SteadyState]:
    """Steady states along one FRC (one FMU instance, reset between speeds; the arguments
    as for steady_state). cvt_ratio None: the no-TMD FRC (eq 14). progress: a bar as in
    pyfmu_wrapper.progress (None: on a terminal only)."""
    speeds = validate_speeds(speeds_rpm)
    if cvt_ratio is not None:
        validate_ratios([cvt_ratio], params)
    ident = "MainStructure" if cvt_ratio is None else identifier or "CoupledRig"
    own = None
    needs_instance = cvt_ratio is None or path == "coupled"
    if needs_instance and (instance is None or instance.info.md.modelName != ident):
        instance = own = fmus.Instance(ident)
    it: Iterable[float] = show_progress(speeds, desc=frc_label(cvt_ratio, params), unit="pt",
                                        enabled=progress)
    try:
        return [steady_state(float(s), cvt_ratio, params, identifier=identifier, path=path,
                             method=method, options=options, cosim=cosim,
                             instance=instance) for s in it]
    finally:
        if own is not None:
            own.free()


def frc(speeds_rpm: Iterable[float], cvt_ratio: float | None,
        params: Mapping[str, float] | None = None, *,
        identifier: str | None = None, path: PathName = "coupled",
        method: MethodName = "newton", options: SteadyStateOptions | None = None,
        cosim: CosimOptions | None = None) -> np.ndarray:
    """Main-mass amplitudes [m] along one FRC (see frc_points)."""
    pts = frc_points(speeds_rpm, cvt_ratio, params, identifier=identifier, path=path,
                     method=method, options=options, cosim=cosim)
    return np.array([p.amplitude_m for p in pts])


def envelope(amplitudes: np.ndarray, inertances_kg: Sequence[float]
             ) -> tuple[np.ndarray, np.ndarray]:
    """Envelope of a grid of FRCs: amplitudes has shape (n_inertances, n_speeds) [m].
    Returns (minimum amplitude per speed [m], the inertance achieving it [kg])."""
    a = np.asarray(amplitudes, dtype=float)
    I = np.asarray(inertances_kg, dtype=float)
    if a.ndim != 2 or a.shape[0] != I.size:
        raise ValueError(f"amplitudes: shape {a.shape} does not match {I.size} inertances")
    k = np.nanargmin(a, axis=0)
    return a[k, np.arange(a.shape[1])], I[k]


@dataclass(frozen=True)
class Resonance:
    """The FRC's maximum inside a speed bracket: speed [rpm], amplitude [m], and the
    number of steady states the search computed."""

    speed_rpm: float
    amplitude_m: float
    evaluations: int


def resonance(cvt_ratio: float | None = None, params: Mapping[str, float] | None = None, *,
              bracket_rpm: tuple[float, float] = (215.0, 235.0), xatol_rpm: float = 1e-3,
              identifier: str | None = None, path: PathName = "coupled",
              options: SteadyStateOptions | None = None, cosim: CosimOptions | None = None
              ) -> Resonance:
    """The maximum of the FRC inside ``bracket_rpm`` (bounded Brent search on steady-state
    amplitudes, to ``xatol_rpm``; the no-TMD peak when cvt_ratio is None)."""
    ident = "MainStructure" if cvt_ratio is None else identifier or "CoupledRig"
    inst = fmus.Instance(ident) if cvt_ratio is None or path == "coupled" else None

    def minus_amplitude(s: float) -> float:
        return -steady_state(s, cvt_ratio, params, identifier=identifier, path=path,
                             options=options, cosim=cosim, instance=inst).amplitude_m

    try:
        res = minimize_scalar(minus_amplitude, bounds=bracket_rpm, method="bounded",
                              options={"xatol": xatol_rpm})
    finally:
        if inst is not None:
            inst.free()
    if not math.isfinite(res.fun):
        raise RuntimeError(f"resonance search failed: {res.message}")
    return Resonance(float(res.x), float(-res.fun), int(res.nfev))
