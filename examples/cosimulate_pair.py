"""Co-simulate the TMD (TMDCVT FMU) with the main structure (MainStructure FMU) and plot x(t).

    python examples/cosimulate_pair.py --out out/example_pair [--speed-rpm 220]
        [--inertance 7.2] [--t-end 10] [--scheme iterative] [--convention as_printed]

Writes pair.png (main-mass displacement, co-simulation vs the exact CoupledRig, and their
difference), pair.csv and pair.json (the amplitude convention and the maximum difference).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pyfmu_wrapper import conventions, master, plots, relations


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="co-simulate MainStructure + TMDCVT")
    ap.add_argument("--out", type=Path, default=Path("out/example_pair"))
    ap.add_argument("--speed-rpm", type=float, default=220.0, help="servo speed s [rpm]")
    ap.add_argument("--inertance", type=float, default=7.2, help="inertance I [kg]")
    ap.add_argument("--t-end", type=float, default=10.0, help="simulated time [s]")
    ap.add_argument("--scheme", default=master.DEFAULT_SCHEME, choices=list(master.SCHEMES))
    conventions.add_convention(ap)
    args = ap.parse_args(argv)
    conv = conventions.from_args(args)

    r = relations.ratio_for_inertance(args.inertance)          # eq 10 inverted
    options = master.scheme_options(args.scheme)                # the scheme's default step
    h = options.h
    with master.CoSimPair(options, structure_params=conv.params()) as pair:
        pair.reset(args.speed_rpm, r)                       # from rest, t0 = 0
        co = pair.run(args.t_end)
    ref = master.simulate_coupled(args.speed_rpm, r, args.t_end, h, params=conv.params())

    args.out.mkdir(parents=True, exist_ok=True)
    np.savetxt(args.out / "pair.csv",
               np.column_stack([co["time"], co["x"], ref["x"], co["relative_force"]]),
               delimiter=",", header="time_s,x_cosim_m,x_coupledrig_m,relative_force_N",
               comments="")
    plots.comparison(args.out / "pair.png", co["time"], co["x"], ref["x"],
                     (f"co-simulation ({args.scheme}, h = {h:g} s)", "CoupledRig"),
                     ylabel="main mass x [m]",
                     title=f"s = {args.speed_rpm:g} rpm, I = {args.inertance:g} kg; "
                           f"{conv.label}", difference_label="x difference [m]")
    err = float(np.max(np.abs(co["x"] - ref["x"])))
    conventions.write_csv_sidecar(args.out / "pair.csv", conv, {
        "speed_rpm": args.speed_rpm, "inertance_kg": args.inertance, "cvt_ratio": r,
        "scheme": args.scheme, "communication_step_s": h, "max_abs_error_m": err})
    print(f"max |x_cosim - x_CoupledRig| = {err:.3e} m; wrote {args.out}/pair.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
