"""`paper`: reproduce the paper's Figs 4-7 and its numbers (summary.json) into --out."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_execution, add_overwrite, check_execution, progress_setting


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's figures 4-7 and numbers")
    p.add_argument("--out", type=Path, default=Path("out/paper"), help="output folder")
    add_execution(p, serial=False)
    p.add_argument("--n-inertances", type=int, default=200,
                   help="number of inertances of the envelope grid over [2.4, 12] kg")
    p.add_argument("--speed-step", type=float, default=1.0,
                   help="speed step of the envelope grid over 150-250 rpm [rpm]")
    p.add_argument("--path", choices=("coupled", "cosim"), default="coupled",
                   help="CoupledRig (fast path) or the co-simulated pair for the grids")
    p.add_argument("--no-cosim-check", action="store_true",
                   help="skip recomputing the envelope minima through the co-simulated pair "
                        "(default: recompute them)")
    add_overwrite(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import limits, outputs
    from ..apps.paper import Settings, reproduce

    speeds = limits.speed_grid(150.0, 250.0, args.speed_step, option="--speed-step")
    frc_speeds = limits.speed_grid(150.0, 250.0, min(0.5, args.speed_step),
                                   option="--speed-step")
    check_execution(args, serial=False)
    if not 2 <= args.n_inertances <= limits.MAX_GRID_POINTS:
        raise ValueError(f"--n-inertances {args.n_inertances}: must be 2 .. "
                         f"{limits.MAX_GRID_POINTS}")
    if (args.n_inertances + 1) * speeds.size > limits.MAX_SWEEP_POINTS:
        n = (args.n_inertances + 1) * speeds.size
        raise ValueError(f"--n-inertances x --speed-step: {n} steady states, more than the "
                         f"maximum sweep size {limits.MAX_SWEEP_POINTS}")
    st = Settings(speeds_rpm=speeds, frc_speeds_rpm=frc_speeds,
                  n_inertances=args.n_inertances, n_workers=args.workers,
                  scheduler=args.scheduler, path=args.path, progress=progress_setting(args),
                  cosim_check=not args.no_cosim_check)
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        summary = reproduce(tmp, st)
    print(outputs.json_text(summary, indent=2))
    print(f"matched convention: {summary['matched_convention']}; wrote {args.out}")
    return 0
