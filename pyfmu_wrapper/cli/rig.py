"""`rig`: co-simulate MainStructure + TMDCVT for one setting, compare with CoupledRig,
write time series (CSV) and a plot (PNG) into --out."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_overwrite


def register(sub: argparse._SubParsersAction) -> None:
    from ..conventions import add_convention
    from ..master import DEFAULT_SCHEME, DEFAULT_STEP

    steps = ", ".join(f"{k} {v:g}" for k, v in DEFAULT_STEP.items())
    p = sub.add_parser("rig", help="co-simulate the TMD with the main structure (one setting)")
    p.add_argument("--speed-rpm", type=float, default=220.0, help="servo speed s [rpm]")
    p.add_argument("--inertance", type=float, default=7.2, help="inertance I [kg] (eq 10)")
    p.add_argument("--t-end", type=float, default=20.0, help="simulated time [s]")
    p.add_argument("--step", type=float, default=None,
                   help=f"communication step [s] (default: the scheme's: {steps})")
    p.add_argument("--scheme", default=None, choices=tuple(DEFAULT_STEP),
                   help=f"coupling scheme (default: {DEFAULT_SCHEME})")
    p.add_argument("--out", type=Path, default=Path("out/rig"), help="output folder")
    add_convention(p)
    add_overwrite(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import limits, master, outputs, relations

    limits.check("--speed-rpm", args.speed_rpm, limits.SPEED_RPM)
    r = relations.ratio_for_inertance(args.inertance)
    options = master.scheme_options(args.scheme, h=args.step)  # None: the defaults
    limits.check_time(args.t_end, options.h)
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        summary = _write(tmp, args, options, r)
    print(outputs.json_text(summary))
    return 0


def _write(out: Path, args: argparse.Namespace, options, r: float) -> dict:
    import numpy as np

    from .. import conventions, master, outputs, plots

    scheme, h = options.scheme, options.h
    conv = conventions.from_args(args)
    co = master.cosimulate(speed_rpm=args.speed_rpm, cvt_ratio=r, t_end=args.t_end,
                           options=options, structure_params=conv.params())
    ref = master.simulate_coupled(speed_rpm=args.speed_rpm, cvt_ratio=r, t_end=args.t_end, h=h,
                                  params=conv.params())
    err = float(np.max(np.abs(co["x"] - ref["x"])))
    header = "time,x_cosim,x_coupled,relative_force_cosim"
    data = np.column_stack([co["time"], co["x"], ref["x"], co["relative_force"]])
    np.savetxt(out / "rig.csv", data, delimiter=",", header=header, comments="")
    plots.comparison(out / "rig.png", co["time"], co["x"], ref["x"],
                     (f"co-simulation ({scheme})", "CoupledRig"), ylabel="main mass x [m]",
                     title=f"s = {args.speed_rpm:g} rpm, I = {args.inertance:g} kg; "
                           f"{conv.label}", difference_label="x difference [m]")
    summary = {**conv.fields(), "speed_rpm": args.speed_rpm, "inertance_kg": args.inertance,
               "cvt_ratio": r, "scheme": scheme, "max_abs_error_m": err, "communication_step_s": h}
    (out / "rig.json").write_text(outputs.json_text(summary, indent=2))
    return summary
