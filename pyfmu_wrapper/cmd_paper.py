"""`paper`: reproduce the paper's Figs 4-7 and its numbers (summary.json) into --out;
`frc`: one FRC (CSV + JSON) for a CVT setting or without TMD;
`sweep`: steady states over speeds x settings on dask (CSV + JSON)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    if "paper" in sub.choices:        # listed 3 times in cli.VERBS (paper, frc, sweep)
        return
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
    p.set_defaults(func=run_paper)

    q = sub.add_parser("frc", help="one frequency response curve (steady states)")
    q.add_argument("--inertance", type=float, default=None,
                   help="inertance I [kg] (eq 10); omit for the structure without TMD")
    q.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                   metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")
    q.add_argument("--crank-amplitude", type=float, default=None,
                   help="crank amplitude A [m] (default: the FMU's, 0.02955)")
    q.add_argument("--path", choices=("coupled", "cosim"), default="coupled")
    q.add_argument("--out", type=Path, default=Path("out/frc"), help="output folder")
    q.set_defaults(func=run_frc)

    w = sub.add_parser("sweep", help="steady states over speeds x CVT settings on dask")
    w.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                   metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")
    g = w.add_mutually_exclusive_group()
    g.add_argument("--inertances", type=float, nargs="+", default=None,
                   help="CVT settings as inertances I [kg] (default: the paper's six)")
    g.add_argument("--ratios", type=float, nargs="+", default=None, help="CVT ratios r [-]")
    w.add_argument("--no-tmd", action="store_true", help="add the structure without TMD")
    w.add_argument("--crank-amplitude", type=float, default=None, help="A [m]")
    w.add_argument("--path", choices=("coupled", "cosim"), default="coupled")
    w.add_argument("--workers", type=int, default=2,
                   help="LocalCluster workers (0: serial, no dask)")
    w.add_argument("--scheduler", default=None, help="address of an existing dask scheduler")
    w.add_argument("--out", type=Path, default=Path("out/sweep"), help="output folder")
    w.set_defaults(func=run_sweep_verb)


def run_paper(args: argparse.Namespace) -> int:
    import numpy as np

    from .paper import Settings, reproduce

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


def run_frc(args: argparse.Namespace) -> int:
    import numpy as np

    from . import fmus
    from .frc import frc_points

    first, last, step = args.speeds
    if step <= 0:
        raise ValueError(f"--speeds STEP {step} must be > 0")
    speeds = np.arange(first, last + 1e-9 * abs(step), step)
    params = {} if args.crank_amplitude is None else {"crank_amplitude": args.crank_amplitude}
    r = None if args.inertance is None else fmus.ratio_for_inertance(args.inertance)
    pts = frc_points(speeds, r, params, path=args.path, progress=True)
    args.out.mkdir(parents=True, exist_ok=True)
    amp = np.array([p.amplitude_m for p in pts])
    np.savetxt(args.out / "frc.csv", np.column_stack([speeds, amp]), delimiter=",",
               header="speed_rpm,amplitude_m", comments="", fmt="%.10g")
    doc = {"inertance_kg": args.inertance, "cvt_ratio": r, "params": params,
           "path": args.path, "speeds_rpm": speeds.tolist(), "amplitude_m": amp.tolist(),
           "all_converged": all(p.converged for p in pts)}
    (args.out / "frc.json").write_text(json.dumps(doc, indent=1))
    k = int(np.argmax(amp))
    print(f"max amplitude {amp[k]:.6g} m at {speeds[k]:g} rpm; wrote {args.out}")
    return 0


def run_sweep_verb(args: argparse.Namespace) -> int:
    import numpy as np

    from . import fmus
    from .sweep import run_sweep

    first, last, step = args.speeds
    if step <= 0:
        raise ValueError(f"--speeds STEP {step} must be > 0")
    speeds = np.arange(first, last + 1e-9 * abs(step), step)
    params = {} if args.crank_amplitude is None else {"crank_amplitude": args.crank_amplitude}
    settings = {"cvt_ratios": args.ratios} if args.ratios is not None else {
        "inertances_kg": args.inertances or list(fmus.PAPER_INERTANCES_KG)}
    res = run_sweep(speeds, no_tmd=args.no_tmd, params=params, path=args.path,
                    n_workers=args.workers, scheduler=args.scheduler, out_dir=args.out,
                    **settings)
    print(f"{res.amplitude_m.size} steady states in {res.wall_s:.1f} s on {res.n_workers} "
          f"workers; all converged: {bool(res.converged.all())}; wrote {args.out}/sweep.csv, "
          "sweep.json")
    return 0 if res.converged.all() else 1
