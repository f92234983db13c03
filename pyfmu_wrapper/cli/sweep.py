"""`sweep`: steady states over speeds x CVT settings on dask (CSV + JSON)."""

from __future__ import annotations

import argparse

from .common import add_speed_grid, add_steady_outputs, excitation_params, speed_grid


def register(sub: argparse._SubParsersAction) -> None:
    from ..conventions import add_convention

    w = sub.add_parser("sweep", help="steady states over speeds x CVT settings on dask")
    add_speed_grid(w)
    g = w.add_mutually_exclusive_group()
    g.add_argument("--inertances", type=float, nargs="+", default=None,
                   help="CVT settings as inertances I [kg] (default: the paper's six)")
    g.add_argument("--ratios", type=float, nargs="+", default=None, help="CVT ratios r [-]")
    w.add_argument("--no-tmd", action="store_true", help="add the structure without TMD")
    w.add_argument("--workers", type=int, default=2,
                   help="LocalCluster workers (0: serial, no dask)")
    w.add_argument("--scheduler", default=None, help="address of an existing dask scheduler")
    add_steady_outputs(w, "out/sweep")
    add_convention(w)
    w.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import conventions, fmus, limits, outputs
    from ..analysis.sweep import Execution, SweepGrid, run_sweep

    speeds = speed_grid(args.speeds)
    params = excitation_params(args.crank_amplitude)
    conv = conventions.from_args(args)
    params.update(conv.params())
    limits.check_workers("--workers", args.workers)
    if args.ratios is not None:
        grid = SweepGrid(speeds, cvt_ratios=args.ratios, no_tmd=args.no_tmd)
    else:
        grid = SweepGrid(speeds, inertances_kg=args.inertances or fmus.PAPER_INERTANCES_KG,
                         no_tmd=args.no_tmd)
    n = len(grid.settings(params)) * speeds.size
    if n > limits.MAX_SWEEP_POINTS:
        raise ValueError(f"--speeds x settings: {n} steady states, more than the maximum "
                         f"sweep size {limits.MAX_SWEEP_POINTS}")
    outputs.check_out_dir(args.out, args.overwrite)
    res = run_sweep(grid, params=params, path=args.path,
                    execution=Execution(n_workers=args.workers, scheduler=args.scheduler))
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        res.to_csv(tmp / "sweep.csv")
        res.to_json(tmp / "sweep.json")
        conventions.stamp_json_file(tmp / "sweep.json", conv)   # also states sweep.csv's
    print(f"{res.amplitude_m.size} steady states in {res.wall_s:.1f} s on {res.n_workers} "
          f"workers; all converged: {bool(res.converged.all())}; wrote {args.out}/sweep.csv, "
          "sweep.json")
    return 0 if res.converged.all() else 1
