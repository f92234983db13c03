"""Steady-state sweeps (speeds x CVT settings) on dask.distributed.

Pattern of fmpy's examples/parameter_variation.py: the grid is cut into task batches (one
CVT setting x a chunk of speeds); a task creates ONE FMU instance, computes its steady states
with fmi2Reset between runs, and frees it. By default a LocalCluster of ``n_workers``
single-threaded worker processes is started; ``scheduler="ADDRESS"`` runs on an existing
cluster (its workers must be able to import pyfmu_wrapper and find the FMUs).

Deterministic: every point starts from its own linear steady state (never from a neighbour's
result), so the numbers do not depend on batching, worker count or completion order; results
are put back by index. Results are written as CSV (one row per point) and JSON.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import frc as frc_mod

FIELDS = ("amplitude_m", "tmd_relative_amplitude_m", "periods", "converged", "residual",
          "error_estimate", "floquet_max")


@dataclass
class SweepResult:
    """A grid of steady states. Arrays have shape (n_settings, n_speeds); a setting is a
    CVT ratio [-] (with its inertance [kg]) or None for the structure without TMD."""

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
    params: dict[str, float] = field(default_factory=dict)
    path: str = "coupled"
    wall_s: float = math.nan
    n_workers: int = 0
    cpu_s: float = math.nan           # total process CPU time of the tasks (all workers)

    def to_csv(self, path: Path | str) -> Path:
        """One row per point: setting index, cvt_ratio, inertance_kg, speed_rpm, fields."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(("setting", "cvt_ratio", "inertance_kg", "speed_rpm") + FIELDS)
            for i, (r, I) in enumerate(zip(self.cvt_ratios, self.inertances_kg, strict=True)):
                for j, s in enumerate(self.speeds_rpm):
                    w.writerow([i, "" if r is None else repr(r), "" if I is None else repr(I),
                                repr(float(s))] + [_fmt(getattr(self, f)[i, j]) for f in FIELDS])
        return path

    def to_json(self, path: Path | str) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = {"speeds_rpm": self.speeds_rpm.tolist(), "cvt_ratios": self.cvt_ratios,
               "inertances_kg": self.inertances_kg, "params": self.params, "path": self.path,
               "wall_s": self.wall_s, "n_workers": self.n_workers, "cpu_s": self.cpu_s}
        for f in FIELDS:
            doc[f] = [[_json(v) for v in row] for row in getattr(self, f).tolist()]
        path.write_text(json.dumps(doc, indent=1))
        return path


def _fmt(v: Any) -> str:
    if isinstance(v, bool | np.bool_):
        return str(int(v))
    return repr(float(v))


def _json(v: Any) -> Any:
    if isinstance(v, bool):
        return v
    return None if not math.isfinite(v) else v


def run_batch(cvt_ratio: float | None, speeds_rpm: Sequence[float],
              params: Mapping[str, float] | None, kw: Mapping[str, Any]) -> list[tuple]:
    """One task: steady states of one setting at several speeds, with ONE FMU instance
    (reset between runs). Returns one tuple of FIELDS per speed."""
    pts = frc_mod.frc_points(speeds_rpm, cvt_ratio, params, **kw)
    return [tuple(getattr(p, f) for f in FIELDS) for p in pts]


def _run_batch_timed(cvt_ratio: float | None, speeds_rpm: Sequence[float],
                     params: Mapping[str, float] | None, kw: Mapping[str, Any]
                     ) -> tuple[list[tuple], float]:
    """run_batch plus the process CPU time it took on the worker [s]."""
    t0 = time.process_time()
    rows = run_batch(cvt_ratio, speeds_rpm, params, kw)
    return rows, time.process_time() - t0


def _client(scheduler: str | None, n_workers: int):
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0")
    return Client(cluster), cluster


def run_sweep(speeds_rpm: Iterable[float], *, cvt_ratios: Iterable[float] | None = None,
              inertances_kg: Iterable[float] | None = None, no_tmd: bool = False,
              params: Mapping[str, float] | None = None, path: str = "coupled",
              identifier: str = "CoupledRig", scheduler: str | None = None,
              n_workers: int = 2, batch_speeds: int = 64, progress: bool = True,
              out_dir: Path | str | None = None, stem: str = "sweep",
              client: Any = None, **kw: Any) -> SweepResult:
    """Steady-state amplitudes over speeds_rpm [rpm] x settings, on dask.

    Settings: ``cvt_ratios`` [-] or ``inertances_kg`` [kg] (converted by eq 10), plus the
    structure without TMD first when ``no_tmd``. ``n_workers=0`` runs serially in this
    process (no dask). ``client``: an existing dask Client to reuse. ``kw`` go to
    steady_state (rtol, cosim_h, ...). With ``out_dir`` writes <stem>.csv and <stem>.json.
    Bad requests raise ValueError naming the field (speeds_rpm, cvt_ratios, inertances_kg).
    """
    speeds = frc_mod.validate_speeds(speeds_rpm)
    if cvt_ratios is not None and inertances_kg is not None:
        raise ValueError("cvt_ratios, inertances_kg: give one of them, not both")
    ratios: list[float | None] = []
    inertias: list[float | None] = []
    if no_tmd:
        ratios.append(None)
        inertias.append(None)
    p = frc_mod._params_with_defaults(params, identifier)
    if inertances_kg is not None:
        I = list(np.atleast_1d(np.asarray(list(inertances_kg), dtype=float)))
        r = frc_mod.ratios_for_inertances(I, params)
        ratios += [float(v) for v in r]
        inertias += [float(v) for v in I]
    elif cvt_ratios is not None:
        r = frc_mod.validate_ratios(cvt_ratios, params)
        from ..relations import inertance_of

        ratios += [float(v) for v in r]
        inertias += [inertance_of(float(v), p) for v in r]
    if not ratios:
        raise ValueError("cvt_ratios, inertances_kg: empty grid (and no_tmd is False)")
    if batch_speeds < 1:
        raise ValueError(f"batch_speeds = {batch_speeds} must be >= 1")
    kw = dict(kw, path=path, identifier=identifier)

    batches = [(i, j0, speeds[j0:j0 + batch_speeds].tolist())
               for i in range(len(ratios)) for j0 in range(0, speeds.size, batch_speeds)]
    shape = (len(ratios), speeds.size)
    out = {f: np.full(shape, np.nan) for f in FIELDS}
    out["converged"] = np.zeros(shape, dtype=bool)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=shape[0] * shape[1], desc=f"steady states ({path})", unit="pt")

    cpu = [0.0]

    def store(i: int, j0: int, result: tuple[list[tuple], float]) -> None:
        rows, cpu_s = result
        cpu[0] += cpu_s
        for dj, row in enumerate(rows):
            for f, v in zip(FIELDS, row, strict=True):
                out[f][i, j0 + dj] = v
        if bar is not None:
            bar.update(len(rows))

    t0 = time.perf_counter()
    workers = n_workers
    try:
        if n_workers == 0 and client is None and scheduler is None:
            for i, j0, sp in batches:
                store(i, j0, _run_batch_timed(ratios[i], sp, params, kw))
        else:
            from dask.distributed import as_completed

            own_client, cluster = (client, None) if client is not None else \
                _client(scheduler, n_workers)
            try:
                workers = len(own_client.scheduler_info().get("workers", {})) or n_workers
                futures = {}
                for i, j0, sp in batches:
                    fut = own_client.submit(_run_batch_timed, ratios[i], sp, params, kw,
                                            pure=False)
                    futures[fut] = (i, j0)
                for fut in as_completed(list(futures)):
                    i, j0 = futures[fut]
                    store(i, j0, fut.result())
            finally:
                if client is None:
                    own_client.close()
                    if cluster is not None:
                        cluster.close()
    finally:
        if bar is not None:
            bar.close()
    res = SweepResult(speeds_rpm=speeds, cvt_ratios=ratios, inertances_kg=inertias,
                      params=dict(params or {}), path=path,
                      wall_s=time.perf_counter() - t0, n_workers=workers, cpu_s=cpu[0],
                      **out)
    if out_dir is not None:
        res.to_csv(Path(out_dir) / f"{stem}.csv")
        res.to_json(Path(out_dir) / f"{stem}.json")
    return res
