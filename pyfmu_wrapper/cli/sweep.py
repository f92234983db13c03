"""`sweep`: steady states over speeds x CVT settings on dask (CSV + JSON)."""

from __future__ import annotations

import argparse

from .common import (
    add_execution,
    add_speed_grid,
    add_steady_outputs,
    check_execution,
    excitation_params,
    progress_setting,
    speed_grid,
    workers_text,
)


def register(sub: argparse._SubParsersAction) -> None:
    from ..conventions import add_convention
    from ..fmus import PAPER_INERTANCES_KG

    w = sub.add_parser("sweep", help="steady states over speeds x CVT settings on dask")
    add_speed_grid(w)
    g = w.add_mutually_exclusive_group()
    g.add_argument("--inertances", type=float, nargs="+", default=None,
                   help="CVT settings as inertances I [kg] (default: the paper's six, "
                        f"{' '.join(f'{i:g}' for i in PAPER_INERTANCES_KG)})")
    g.add_argument("--ratios", type=float, nargs="+", default=None,
                   help="CVT settings as ratios r [-] (default: use --inertances)")
    w.add_argument("--no-tmd", action="store_true",
                   help="add the structure without TMD (default: TMD settings only)")
    add_execution(w)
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
    check_execution(args)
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
                    execution=Execution(n_workers=args.workers, scheduler=args.scheduler,
                                        progress=progress_setting(args)))
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        res.to_csv(tmp / "sweep.csv")
        res.to_json(tmp / "sweep.json")
        conventions.stamp_json_file(tmp / "sweep.json", conv)   # also states sweep.csv's
    print(f"{res.amplitude_m.size} steady states in {res.wall_s:.1f} s "
          f"{workers_text(res.n_workers)}; all converged: {bool(res.converged.all())}; "
          f"wrote {args.out}/sweep.csv, sweep.json")
    return 0 if res.converged.all() else 1
