"""`paper`: reproduce the paper's Figs 4-7 and its numbers (summary.json) into --out."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's figures 4-7 and numbers")
    p.add_argument("--out", type=Path, default=Path("out/paper"), help="output folder")
    p.add_argument("--workers", type=int, default=2, help="dask LocalCluster workers")
    p.add_argument("--scheduler", default=None,
                   help="address of an existing dask scheduler (instead of a LocalCluster)")
    p.add_argument("--n-inertances", type=int, default=200,
                   help="inertance grid of the envelope over [2.4, 12] kg")
    p.add_argument("--speed-step", type=float, default=1.0,
                   help="speed step of the envelope grid over 150-250 rpm [rpm]")
    p.add_argument("--path", choices=("coupled", "cosim"), default="coupled",
                   help="CoupledRig (fast path) or the co-simulated pair for the grids")
    p.add_argument("--no-cosim-check", action="store_true",
                   help="skip recomputing the envelope minima through the co-simulated pair")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..apps.paper import Settings, reproduce

    if args.speed_step <= 0:
        raise ValueError(f"--speed-step {args.speed_step} must be > 0")
    st = Settings(speeds_rpm=np.arange(150.0, 250.0 + 1e-9, args.speed_step),
                  frc_speeds_rpm=np.arange(150.0, 250.0 + 1e-9, min(0.5, args.speed_step)),
                  n_inertances=args.n_inertances, n_workers=args.workers,
                  scheduler=args.scheduler, path=args.path, progress=not args.quiet,
                  cosim_check=not args.no_cosim_check)
    summary = reproduce(args.out, st)
    print(json.dumps(summary, indent=2))
    print(f"matched convention: {summary['matched_convention']}; wrote {args.out}")
    return 0
