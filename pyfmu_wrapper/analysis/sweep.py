"""Steady-state sweeps (speeds x CVT settings) on dask.distributed.

Pattern of fmpy's examples/parameter_variation.py: the grid is cut into task batches (one
CVT setting x a chunk of speeds); a task creates ONE FMU instance, computes its steady states
with fmi2Reset between runs, and frees it. The grid is a :class:`SweepGrid`, where and how
it runs an :class:`Execution`: by default a LocalCluster of ``n_workers`` single-threaded
worker processes is started; ``scheduler="ADDRESS"`` runs on an existing cluster (its
workers must be able to import pyfmu_wrapper and find the FMUs).

Deterministic: every point starts from its own linear steady state (never from a neighbour's
result), so the numbers do not depend on batching, worker count or completion order; results
are put back by index. The inertance and damping of each setting are the FMU's outputs
(SteadyState.inertance_kg, damping_Ns_m). Results are written as CSV (one row per point)
and JSON.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import dask_cluster
from ..outputs import json_text
from ..progress import progress_bar
from . import frc as frc_mod
from .steady_state import CosimOptions, PathName, SteadyStateOptions

FIELDS = ("amplitude_m", "tmd_relative_amplitude_m", "periods", "converged", "residual",
          "error_estimate", "floquet_max")
# what a task returns per point: FIELDS and the FMU's inertance [kg] and damping [N s/m]
ROW = FIELDS + ("inertance_kg", "damping_Ns_m")


@dataclass
class SweepResult:
    """A grid of steady states. Arrays have shape (n_settings, n_speeds); a setting is a
    CVT ratio [-] or None for the structure without TMD. ``inertances_kg`` [kg] and
    ``dampings_Ns_m`` [N s/m] of a setting are the FMU's outputs (None without TMD)."""

    speeds_rpm: np.ndarray
    cvt_ratios: list[float | None]
    inertances_kg: list[float | None]
    amplitude_m: np.ndarray
    tmd_relative_amplitude_m: np.ndarray
    periods: np.ndarray
    converged: np.ndarray
    residual: np.ndarray
    error_estimate: np.ndarray
    floquet_max: np.ndarray
    dampings_Ns_m: list[float | None] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    path: str = "coupled"
    wall_s: float = math.nan
    n_workers: int = 0
    cpu_s: float = math.nan           # total process CPU time of the tasks (all workers)

    def to_csv(self, path: Path | str) -> Path:
        """One row per point: setting index, cvt_ratio, inertance_kg, damping_Ns_m,
        speed_rpm, FIELDS."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        dampings = self.dampings_Ns_m or [None] * len(self.cvt_ratios)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(("setting", "cvt_ratio", "inertance_kg", "damping_Ns_m", "speed_rpm")
                       + FIELDS)
            for i, setting in enumerate(zip(self.cvt_ratios, self.inertances_kg, dampings,
                                            strict=True)):
                labels = ["" if v is None else repr(v) for v in setting]
                for j, s in enumerate(self.speeds_rpm):
                    w.writerow([i, *labels, repr(float(s))]
                               + [_fmt(getattr(self, f)[i, j]) for f in FIELDS])
        return path

    def to_json(self, path: Path | str) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = {"speeds_rpm": self.speeds_rpm.tolist(), "cvt_ratios": self.cvt_ratios,
               "inertances_kg": self.inertances_kg, "dampings_Ns_m": self.dampings_Ns_m,
               "params": self.params, "path": self.path,
               "wall_s": self.wall_s, "n_workers": self.n_workers, "cpu_s": self.cpu_s}
        for f in FIELDS:
            doc[f] = [[_json(v) for v in row] for row in getattr(self, f).tolist()]
        path.write_text(json_text(doc, indent=1))
        return path


def _fmt(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return str(int(v))
    return repr(float(v))


def _json(v: Any) -> Any:
    if isinstance(v, bool):
        return v
    return None if not math.isfinite(v) else v


@dataclass(frozen=True)
class SweepGrid:
    """Speeds [rpm] x CVT settings: ``cvt_ratios`` [-] or ``inertances_kg`` [kg] (converted
    to the ratios the FMU is given by eq 10 inverted), plus the structure without TMD first
    when ``no_tmd``."""

    speeds_rpm: Sequence[float]
    cvt_ratios: Sequence[float] | None = None
    inertances_kg: Sequence[float] | None = None
    no_tmd: bool = False

    def settings(self, params: Mapping[str, float] | None = None) -> list[float | None]:
        """The CVT ratio of every setting (None: no TMD). ValueError naming the field
        (cvt_ratios, inertances_kg) for an empty or unreachable request."""
        if self.cvt_ratios is not None and self.inertances_kg is not None:
            raise ValueError("cvt_ratios, inertances_kg: give one of them, not both")
        ratios: list[float | None] = [None] if self.no_tmd else []
        if self.inertances_kg is not None:
            ratios += [float(v) for v in frc_mod.ratios_for_inertances(self.inertances_kg,
                                                                        params)]
        elif self.cvt_ratios is not None:
            ratios += [float(v) for v in frc_mod.validate_ratios(self.cvt_ratios, params)]
        if not ratios:
            raise ValueError("cvt_ratios, inertances_kg: empty grid (and no_tmd is False)")
        return ratios


@dataclass(frozen=True)
class Execution:
    """Where and how the sweep runs: a LocalCluster of ``n_workers`` single-threaded worker
    processes (0: serially in this process, no dask), or the cluster at ``scheduler``, or an
    existing dask ``client``; tasks of ``batch_speeds`` speeds of one setting; a progress
    bar with ``progress`` (pyfmu_wrapper.progress: None = on a terminal only)."""

    scheduler: str | None = None
    n_workers: int = 2
    batch_speeds: int = 64
    progress: bool | None = None
    client: Any = None

    def __post_init__(self) -> None:
        if self.batch_speeds < 1:
            raise ValueError(f"batch_speeds = {self.batch_speeds} must be >= 1")
        if self.n_workers < 0:
            raise ValueError(f"n_workers = {self.n_workers} must be >= 0")


def run_batch(cvt_ratio: float | None, speeds_rpm: Sequence[float],
              params: Mapping[str, float] | None, *, identifier: str | None = None,
              path: PathName = "coupled", options: SteadyStateOptions | None = None,
              cosim: CosimOptions | None = None, method: str = "pointwise") -> list[tuple]:
    """One task: steady states of one setting at several speeds, with ONE FMU instance
    (reset between runs). Returns one tuple of ROW per speed. The no-TMD setting is
    MainStructure whatever ``identifier`` names. method "pointwise": an independent
    shooting solve per speed; "continuation": one continued branch over the batch's speeds
    (analysis.continuation; the first orbit at each speed, ``periods`` the branch's period
    integrations per speed, residual and error_estimate nan, converged = the branch
    reached both ends); a speed the branch does not reach is solved point-wise."""
    ident = None if cvt_ratio is None else identifier
    if method == "continuation":
        from .continuation import continue_frc

        try:
            res = continue_frc(speeds_rpm, cvt_ratio, params, identifier=ident, path=path,
                               cosim=cosim)
        except RuntimeError:                  # no start orbit: every speed point-wise
            return run_batch(cvt_ratio, speeds_rpm, params, identifier=identifier,
                             path=path, options=options, cosim=cosim)
        first = {p.parameter: p for p in res.first()}
        per = res.evaluations / max(len(speeds_rpm), 1)
        missing = [float(s) for s in speeds_rpm if float(s) not in first]
        # speeds the branch did not reach (it stopped early): point-wise shooting
        solo = dict(zip(missing, frc_mod.frc_points(
            missing, cvt_ratio, params, identifier=ident, path=path, options=options,
            cosim=cosim), strict=True)) if missing else {}
        rows = []
        for s in speeds_rpm:
            p = first.get(float(s))
            if p is None:
                q = solo[float(s)]
                rows.append(tuple(getattr(q, f) for f in ROW))
            else:
                rows.append((p.amplitude_m, p.tmd_relative_amplitude_m, per, res.complete,
                             math.nan, math.nan, p.floquet_max, res.inertance_kg,
                             res.damping_Ns_m))
        return rows
    if method != "pointwise":
        raise ValueError(f"method = {method!r} must be 'pointwise' or 'continuation'")
    pts = frc_mod.frc_points(speeds_rpm, cvt_ratio, params, identifier=ident,
                             path=path, options=options, cosim=cosim)
    return [tuple(getattr(p, f) for f in ROW) for p in pts]


def _run_batch_timed(cvt_ratio: float | None, speeds_rpm: Sequence[float],
                     params: Mapping[str, float] | None, kw: Mapping[str, Any]
                     ) -> tuple[list[tuple], float]:
    """run_batch plus the process CPU time it took on the worker [s]."""
    t0 = time.process_time()
    rows = run_batch(cvt_ratio, speeds_rpm, params, **kw)
    return rows, time.process_time() - t0


Batch = tuple[int, int, list[float]]        # setting index, first speed index, speeds
Store = Callable[[int, int, tuple[list[tuple], float]], None]


def _execute(batches: Sequence[Batch], ratios: Sequence[float | None],
             params: Mapping[str, float] | None, kw: Mapping[str, Any], ex: Execution,
             store: Store) -> int:
    """Run the batches serially or on dask, storing each result; returns the worker count."""
    if ex.n_workers == 0 and ex.client is None and ex.scheduler is None:
        for i, j0, sp in batches:
            store(i, j0, _run_batch_timed(ratios[i], sp, params, kw))
        return 0
    from dask.distributed import as_completed

    client, cluster = (ex.client, None) if ex.client is not None else \
        dask_cluster.start(ex.n_workers, ex.scheduler)
    try:
        workers = len(client.scheduler_info().get("workers", {})) or ex.n_workers
        futures = {client.submit(_run_batch_timed, ratios[i], sp, params, kw, pure=False):
                   (i, j0) for i, j0, sp in batches}
        for fut in as_completed(list(futures)):
            store(*futures[fut], fut.result())
    finally:
        if ex.client is None:
            dask_cluster.stop(client, cluster)
    return workers


def run_sweep(grid: SweepGrid, *, params: Mapping[str, float] | None = None,
              identifier: str | None = None, path: PathName = "coupled",
              options: SteadyStateOptions | None = None, cosim: CosimOptions | None = None,
              execution: Execution | None = None, out_dir: Path | str | None = None,
              stem: str = "sweep", method: str = "pointwise") -> SweepResult:
    """Steady-state amplitudes over the speeds x settings of ``grid``, on dask
    (``execution``; default a LocalCluster of 2 workers).

    identifier, path, options, cosim: as for steady_state (identifier: the FMU of the TMD
    settings; the no-TMD setting is MainStructure). The inertance and damping of every
    setting are the FMU's outputs. method: "pointwise" or "continuation" (run_batch; with
    continuation give batch_speeds >= the number of speeds so that each setting is one
    branch). With ``out_dir`` writes <stem>.csv and <stem>.json.
    Bad requests raise ValueError naming the field (speeds_rpm, cvt_ratios, inertances_kg).
    """
    ex = execution or Execution()
    speeds = frc_mod.validate_speeds(grid.speeds_rpm)
    ratios = grid.settings(params)
    if method not in ("pointwise", "continuation"):
        raise ValueError(f"method = {method!r} must be 'pointwise' or 'continuation'")
    kw = {"identifier": identifier, "path": path, "options": options, "cosim": cosim,
          "method": method}
    b = ex.batch_speeds
    batches = [(i, j0, speeds[j0:j0 + b].tolist())
               for i in range(len(ratios)) for j0 in range(0, speeds.size, b)]
    shape = (len(ratios), speeds.size)
    out = {f: np.full(shape, np.nan) for f in ROW}
    out["converged"] = np.zeros(shape, dtype=bool)
    bar = progress_bar(shape[0] * shape[1], unit="pt", enabled=ex.progress,
                       desc=f"sweep {shape[0]} settings x {shape[1]} speeds ({path})")
    cpu = [0.0]

    def store(i: int, j0: int, result: tuple[list[tuple], float]) -> None:
        rows, cpu_s = result
        cpu[0] += cpu_s
        for dj, row in enumerate(rows):
            for f, v in zip(ROW, row, strict=True):
                out[f][i, j0 + dj] = v
        bar.update(len(rows))

    t0 = time.perf_counter()
    try:
        workers = _execute(batches, ratios, params, kw, ex, store)
    finally:
        bar.close()

    def per_setting(name: str) -> list[float | None]:
        return [None if r is None else float(out[name][i, 0]) for i, r in enumerate(ratios)]

    res = SweepResult(speeds_rpm=speeds, cvt_ratios=ratios,
                      inertances_kg=per_setting("inertance_kg"),
                      dampings_Ns_m=per_setting("damping_Ns_m"), params=dict(params or {}),
                      path=path, wall_s=time.perf_counter() - t0, n_workers=workers,
                      cpu_s=cpu[0], **{f: out[f] for f in FIELDS})
    if out_dir is not None:
        res.to_csv(Path(out_dir) / f"{stem}.csv")
        res.to_json(Path(out_dir) / f"{stem}.json")
    return res
