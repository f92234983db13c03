"""`frc`: one frequency response curve (CSV + JSON + PNG) for a CVT setting or without TMD."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_speed_grid, add_steady_outputs, excitation_params, speed_grid


def register(sub: argparse._SubParsersAction) -> None:
    from ..conventions import add_convention

    q = sub.add_parser("frc", help="one frequency response curve (steady states)")
    q.add_argument("--inertance", type=float, default=None,
                   help="inertance I [kg] (eq 10); omit for the structure without TMD")
    add_speed_grid(q)
    add_steady_outputs(q, "out/frc")
    add_convention(q)
    q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import conventions, outputs, relations
    from ..analysis.frc import frc_points

    speeds = speed_grid(args.speeds)
    params = excitation_params(args.crank_amplitude)
    conv = conventions.from_args(args)
    params.update(conv.params())
    r = None if args.inertance is None else relations.ratio_for_inertance(args.inertance)
    outputs.check_out_dir(args.out, args.overwrite)
    pts = frc_points(speeds, r, params, path=args.path, progress=True)
    amp = np.array([p.amplitude_m for p in pts])
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        _write(tmp, speeds, amp, pts, r, params, args.path, conv)
    k = int(np.argmax(amp))
    print(f"max amplitude {amp[k]:.6g} m at {speeds[k]:g} rpm; wrote {args.out}")
    return 0


def _write(out: Path, speeds, amp, pts: list, r: float | None, params: dict,
           path: str, conv) -> None:
    import numpy as np

    from .. import conventions, outputs, plots

    np.savetxt(out / "frc.csv", np.column_stack([speeds, amp]), delimiter=",",
               header="speed_rpm,amplitude_m", comments="", fmt="%.10g")
    # the setting as the FMU applies it (its inertance and damping outputs)
    inertance, damping = (None, None) if r is None else \
        (pts[0].inertance_kg, pts[0].damping_Ns_m)
    doc = {"inertance_kg": inertance, "damping_Ns_m": damping, "cvt_ratio": r,
           "params": params, "path": path, "speeds_rpm": speeds.tolist(),
           "amplitude_m": amp.tolist(),
           "all_converged": all(p.converged for p in pts)}
    (out / "frc.json").write_text(outputs.json_text(conventions.stamp(doc, conv), indent=1))
    setting = "without TMD" if r is None else f"I = {inertance:.4g} kg (r = {r:.4g})"
    plots.frc(out / "frc.png", {setting: (speeds, amp)},
              title=f"FRC {setting}, {path} path; {conv.label}")
