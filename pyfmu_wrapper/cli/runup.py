"""``python -m pyfmu_wrapper runup --out DIR``: run-up and run-down with the CVTController."""

from __future__ import annotations

import argparse
from pathlib import Path

from .common import add_output_control, add_overwrite, progress_setting


def register(sub: argparse._SubParsersAction) -> None:
    from ..conventions import add_convention

    p = sub.add_parser(
        "runup", help="run-up/run-down 150 <-> 250 rpm: no TMD vs best fixed ratio vs the "
                      "CVTController (plots + runup.json)",
        description="Co-simulates MainStructure + TMDCVT + CVTController through a run-up and "
                    "a run-down of the servo speed and compares no TMD, the best fixed CVT "
                    "ratio and the automatic controller (pyfmu_wrapper.apps.runup).")
    p.add_argument("--out", type=Path, default=Path("out/runup"), help="output folder")
    p.add_argument("--duration", type=float, default=60.0,
                   help="ramp duration [s] of each direction (default 60)")
    p.add_argument("--lo", type=float, default=150.0, help="low speed [rpm] (default 150)")
    p.add_argument("--hi", type=float, default=250.0, help="high speed [rpm] (default 250)")
    p.add_argument("--hold", type=float, default=5.0,
                   help="constant speed before the ramp [s] (default 5)")
    p.add_argument("--tail", type=float, default=5.0,
                   help="constant speed after the ramp [s] (default 5)")
    p.add_argument("--h", type=float, default=5e-3,
                   help="communication step [s] (default 5e-3; see docs/controller.md)")
    p.add_argument("--actuator-rate", type=float, default=None,
                   help="CVTController actuator_rate [1/s] (default: the FMU's, 1)")
    p.add_argument("--energy-gate", type=float, default=None, metavar="FRACTION",
                   help="use the measured TMD relative velocity: lower the ratio only while "
                        "|u'| < FRACTION of its amplitude (energy_gate_fraction), at "
                        "actuator_rate_decrease 0.5/s (measured best: 0.1; default: off, "
                        "the controller does not read u')")
    add_output_control(p)
    add_convention(p)
    add_overwrite(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .. import conventions, limits, outputs
    from ..apps import runup

    limits.check("--lo", args.lo, limits.SPEED_RPM)
    limits.check("--hi", args.hi, limits.SPEED_RPM)
    if args.lo >= args.hi:
        raise ValueError(f"--lo {args.lo:g} must be < --hi {args.hi:g}")
    limits.check("--duration", args.duration, limits.DURATION_S)
    limits.check("--hold", args.hold, limits.HOLD_S)
    limits.check("--tail", args.tail, limits.HOLD_S)
    limits.check_time(args.hold + args.duration + args.tail, args.h,
                      "--hold + --duration + --tail", "--h")
    for option, v in (("--actuator-rate", args.actuator_rate),
                      ("--energy-gate", args.energy_gate)):
        if v is not None and not (v > 0 and v < float("inf")):
            raise ValueError(f"{option} {v:g}: must be a finite number > 0")
    outputs.check_out_dir(args.out, args.overwrite)
    ctrl: dict[str, float] = {}
    if args.actuator_rate is not None:
        ctrl["actuator_rate"] = args.actuator_rate
    if args.energy_gate is not None:
        ctrl.update(energy_gate_fraction=args.energy_gate, actuator_rate_decrease=0.5)
    scenarios = runup.scenario_pair(args.duration, args.h, ctrl, args.lo, args.hi,
                                    args.hold, args.tail)
    conv = conventions.from_args(args)
    scenarios = {d: replace(sc, structure_params=conv.params()) for d, sc in scenarios.items()}
    results, runs = runup.run_all(scenarios, progress=progress_setting(args))
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        paths = [args.out / p.relative_to(tmp)
                 for p in runup.write_outputs(tmp, results, runs, scenarios["up"],
                                                   convention=conv)]
    for d in results:
        r = results[d]
        print(f"run-{d}: peak no TMD {r['no_tmd']['peak_m'] * 1e3:.2f} mm, best fixed "
              f"(r = {r['best_fixed']['cvt_ratio']:.4f}) {r['best_fixed']['peak_m'] * 1e3:.2f} "
              f"mm, controller {r['adaptive']['peak_m'] * 1e3:.2f} mm "
              f"(x{r['peak_reduction_vs_best_fixed']:.3f} lower than best fixed)")
    print(outputs.json_text({d: results[d]["adaptive"] for d in results}))
    for p in paths:
        print(f"wrote {p}")
    return 0
