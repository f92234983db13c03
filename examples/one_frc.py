"""One frequency response curve: main-mass amplitude vs servo speed for one CVT setting,
with the structure alone (eq 14) for comparison. Writes one_frc.csv (the requested grid),
one_frc.json (its amplitude convention and the extra points near the peaks) and one_frc.png.

    python examples/one_frc.py --inertance 7.2 --speeds 150 250 1 --out out/one_frc \
        [--convention as_printed|paper_scale]

The plotted curves add a fine grid between the grid neighbours of each peak, so the peaks
are drawn as computed rather than cut flat by the speed step.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pyfmu_wrapper import conventions, plots, relations
from pyfmu_wrapper.analysis import frc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inertance", type=float, default=7.2, help="inertance I [kg]")
    ap.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                    metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")
    ap.add_argument("--path", choices=("coupled", "cosim"), default="coupled",
                    help="CoupledRig or the co-simulated MainStructure + TMDCVT pair")
    ap.add_argument("--out", type=Path, default=Path("out/one_frc"))
    conventions.add_convention(ap)
    args = ap.parse_args(argv)
    conv = conventions.from_args(args)
    params = conv.params()
    first, last, step = args.speeds
    speeds = np.arange(first, last + 1e-9, step)
    r = relations.ratio_for_inertance(args.inertance)          # eq 10 inverted
    pts = frc.frc_points(speeds, r, params, path=args.path, progress=None)
    amp = np.array([p.amplitude_m for p in pts])
    bare = frc.frc(speeds, None, params)                   # eq 14, tmd_force = 0
    fine = plots.peak_speeds(speeds, amp)                  # smooth peaks in the plot
    fine_amp = frc.frc(fine, r, params, path=args.path) if fine.size else np.empty(0)
    fine_bare = plots.peak_speeds(speeds, bare)
    fine_bare_amp = frc.frc(fine_bare, None, params) if fine_bare.size else np.empty(0)
    args.out.mkdir(parents=True, exist_ok=True)
    np.savetxt(args.out / "one_frc.csv", np.column_stack([speeds, amp, bare]), delimiter=",",
               header="speed_rpm,amplitude_m,no_tmd_amplitude_m", comments="", fmt="%.10g")
    s_tmd, a_tmd = plots.merge_curve(speeds, amp, fine, fine_amp)
    s_bare, a_bare = plots.merge_curve(speeds, bare, fine_bare, fine_bare_amp)
    k = int(np.argmax(a_tmd))
    conventions.write_csv_sidecar(args.out / "one_frc.csv", conv, {
        "inertance_kg": args.inertance, "cvt_ratio": r, "path": args.path,
        "peak": {"speed_rpm": s_tmd[k], "amplitude_m": a_tmd[k]},
        "peak_refinement": {"speeds_rpm": fine, "amplitude_m": fine_amp,
                            "no_tmd_speeds_rpm": fine_bare, "no_tmd_amplitude_m": fine_bare_amp}})
    plots.frc(args.out / "one_frc.png",
              {"without TMD": (s_bare, a_bare),
               f"with TMD, I = {args.inertance:g} kg": (s_tmd, a_tmd)},
              title=f"FRC, I = {args.inertance:g} kg; {conv.label}", logy=True)
    k = int(np.argmin(amp))
    print(f"converged {sum(p.converged for p in pts)}/{len(pts)}; minimum {amp[k]:.4g} m at "
          f"{speeds[k]:g} rpm ({conv.name}); wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
