"""`frc`: one frequency response curve (CSV + JSON) for a CVT setting or without TMD."""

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
    q = sub.add_parser("frc", help="one frequency response curve (steady states)")
    q.add_argument("--inertance", type=float, default=None,
                   help="inertance I [kg] (eq 10) (default: the structure without TMD)")
    add_speed_grid(q)
    add_execution(q, default_workers=0)
    add_steady_outputs(q, "out/frc")
    q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import outputs, relations

    speeds = speed_grid(args.speeds)
    params = excitation_params(args.crank_amplitude)
    check_execution(args)
    r = None if args.inertance is None else relations.ratio_for_inertance(args.inertance)
    outputs.check_out_dir(args.out, args.overwrite)
    curve = _curve(args, speeds, r, params)
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        _write(tmp, speeds, curve, r, params, args.path)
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


def _write(out: Path, speeds, curve: dict, r: float | None, params: dict, path: str) -> None:
    import numpy as np

    from .. import outputs

    amp = curve["amplitude_m"]
    np.savetxt(out / "frc.csv", np.column_stack([speeds, amp]), delimiter=",",
               header="speed_rpm,amplitude_m", comments="", fmt="%.10g")
    # the setting as the FMU applies it (its inertance and damping outputs)
    doc = {"inertance_kg": curve["inertance_kg"], "damping_Ns_m": curve["damping_Ns_m"],
           "cvt_ratio": r, "params": params, "path": path, "speeds_rpm": speeds.tolist(),
           "amplitude_m": amp.tolist(), "all_converged": bool(np.all(curve["converged"]))}
    (out / "frc.json").write_text(outputs.json_text(doc, indent=1))
