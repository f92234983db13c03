"""`frc`: one frequency response curve (CSV + JSON + PNG) for a CVT setting or without TMD."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import (
    add_execution,
    add_speed_grid,
    add_steady_outputs,
    check_execution,
    excitation_params,
    progress_setting,
    speed_grid,
)


def register(sub: argparse._SubParsersAction) -> None:
    from ..conventions import add_convention

    q = sub.add_parser("frc", help="one frequency response curve (steady states)")
    q.add_argument("--inertance", type=float, default=None,
                   help="inertance I [kg] (eq 10) (default: the structure without TMD)")
    add_speed_grid(q)
    add_execution(q, default_workers=0)
    add_steady_outputs(q, "out/frc")
    add_convention(q)
    q.add_argument("--method", choices=("continuation", "pointwise"), default="continuation",
                   help="one continued branch with stability and folds (serial), or an "
                        "independent shooting solve per speed (--workers/--scheduler apply)")
    q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import conventions, outputs, relations

    speeds = speed_grid(args.speeds)
    params = excitation_params(args.crank_amplitude)
    conv = conventions.from_args(args)
    params.update(conv.params())
    check_execution(args)
    r = None if args.inertance is None else relations.ratio_for_inertance(args.inertance)
    outputs.check_out_dir(args.out, args.overwrite)
    if args.method == "continuation":
        return _run_continuation(args, speeds, r, params, conv)
    curve = _curve(args, speeds, r, params)
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        _write(tmp, speeds, curve, r, params, args.path, conv)
    amp = curve["amplitude_m"]
    k = int(np.argmax(amp))
    print(f"max amplitude {amp[k]:.6g} m at {speeds[k]:g} rpm; wrote {args.out}")
    return 0


def _curve(args: argparse.Namespace, speeds, r: float | None, params: dict) -> dict:
    """amplitude_m, converged (arrays over speeds), inertance_kg and damping_Ns_m (the FMU's,
    None without TMD): serially along the curve, or on dask with --workers/--scheduler."""
    import numpy as np

    from ..analysis.frc import frc_points
    from ..analysis.sweep import Execution, SweepGrid, run_sweep

    progress = progress_setting(args)
    if args.workers == 0 and args.scheduler is None:
        pts = frc_points(speeds, r, params, path=args.path, progress=progress)
        return {"amplitude_m": np.array([p.amplitude_m for p in pts]),
                "converged": np.array([p.converged for p in pts]),
                "inertance_kg": None if r is None else pts[0].inertance_kg,
                "damping_Ns_m": None if r is None else pts[0].damping_Ns_m}
    grid = SweepGrid(speeds, cvt_ratios=None if r is None else [r], no_tmd=r is None)
    res = run_sweep(grid, params=params, path=args.path,
                    execution=Execution(n_workers=args.workers, scheduler=args.scheduler,
                                        progress=progress))
    return {"amplitude_m": res.amplitude_m[0], "converged": res.converged[0],
            "inertance_kg": res.inertances_kg[0], "damping_Ns_m": res.dampings_Ns_m[0]}


def _run_continuation(args: argparse.Namespace, speeds, r: float | None, params: dict,
                      conv) -> int:
    """frc.csv: one row per orbit at a requested speed (several where orbits coexist) with
    its stability and leading Floquet multipliers; branch.csv: the whole branch;
    frc.json: the same plus the folds and period doublings; frc.png: stable solid,
    unstable dashed."""
    import numpy as np

    from .. import branch_plots, conventions, outputs
    from ..analysis.continuation import ContinuationOptions, continue_frc

    res = continue_frc(speeds, r, params, path=args.path,
                       options=ContinuationOptions(sample_branch=True))
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        _write_rows(tmp / "frc.csv", res.points)
        _write_rows(tmp / "branch.csv", res.branch)
        conventions.write_csv_sidecar(tmp / "branch.csv", conv,
                                      {"rows": "every point of the continued branch"})
        first = res.first()
        doc = {"method": "continuation", "inertance_kg": None if r is None else
               res.inertance_kg, "damping_Ns_m": None if r is None else res.damping_Ns_m,
               "cvt_ratio": r, "params": params, "path": args.path,
               "speeds_rpm": speeds.tolist(),
               "amplitude_m": [p.amplitude_m for p in first],
               "stable": [p.stable for p in first],
               "multipliers_abs": [_leading(p) for p in first],
               "coexisting": [{"speed_rpm": p.parameter, "amplitude_m": p.amplitude_m,
                               "stable": p.stable} for p in res.points
                              if len(res.at(p.parameter)) > 1],
               "bifurcations": [{"kind": b.kind, "speed_rpm": b.parameter,
                                 "bracket_rpm": list(b.bracket),
                                 "amplitude_m": b.point.amplitude_m}
                                for b in res.bifurcations],
               "branch_points": len(res.branch), "periods": res.evaluations,
               "all_converged": res.complete}
        (tmp / "frc.json").write_text(outputs.json_text(conventions.stamp(doc, conv),
                                                        indent=1))
        setting = "without TMD" if r is None else \
            f"I = {res.inertance_kg:.4g} kg (r = {r:.4g})"
        branch_plots.branch_plot(tmp / "frc.png", res,
                                 title=f"FRC {setting}, {args.path} path; {conv.label}")
    amp = res.amplitude_m
    k = int(np.nanargmax(amp))
    print(f"max amplitude {amp[k]:.6g} m at {speeds[k]:g} rpm; {len(res.bifurcations)} "
          f"bifurcation(s); wrote {args.out}")
    return 0


def _leading(p, n: int = 3) -> list[float]:
    return [float(abs(m)) for m in p.multipliers[:n]]


def _write_rows(path: Path, points: list) -> None:
    import csv

    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("speed_rpm", "amplitude_m", "stable", "floquet_max", "mu1_abs",
                    "mu2_abs", "mu3_abs", "requested", "arclength"))
        for p in points:
            mu = _leading(p) + [float("nan")] * 3
            w.writerow([repr(p.parameter), repr(p.amplitude_m), int(p.stable),
                        repr(p.floquet_max), *map(repr, mu[:3]), int(p.requested),
                        repr(p.arclength)])


def _write(out: Path, speeds, curve: dict, r: float | None, params: dict, path: str,
           conv) -> None:
    import numpy as np

    from .. import conventions, outputs, plots

    amp = curve["amplitude_m"]
    np.savetxt(out / "frc.csv", np.column_stack([speeds, amp]), delimiter=",",
               header="speed_rpm,amplitude_m", comments="", fmt="%.10g")
    # the setting as the FMU applies it (its inertance and damping outputs)
    inertance = curve["inertance_kg"]
    doc = {"inertance_kg": inertance, "damping_Ns_m": curve["damping_Ns_m"],
           "cvt_ratio": r, "params": params, "path": path, "speeds_rpm": speeds.tolist(),
           "amplitude_m": amp.tolist(), "all_converged": bool(np.all(curve["converged"]))}
    (out / "frc.json").write_text(outputs.json_text(conventions.stamp(doc, conv), indent=1))
    setting = "without TMD" if r is None else f"I = {inertance:.4g} kg (r = {r:.4g})"
    plots.frc(out / "frc.png", {setting: (speeds, amp)},
              title=f"FRC {setting}, {path} path; {conv.label}")
