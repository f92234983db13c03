"""One frequency response curve: main-mass amplitude vs servo speed for one CVT setting,
with the structure alone (eq 14) for comparison. Writes one_frc.csv and one_frc.png.

    python examples/one_frc.py --inertance 7.2 --speeds 150 250 1 --out out/one_frc
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pyfmu_wrapper import relations
from pyfmu_wrapper.analysis import frc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--inertance", type=float, default=7.2, help="inertance I [kg]")
    ap.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                    metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")
    ap.add_argument("--path", choices=("coupled", "cosim"), default="coupled",
                    help="CoupledRig or the co-simulated MainStructure + TMDCVT pair")
    ap.add_argument("--out", type=Path, default=Path("out/one_frc"))
    args = ap.parse_args(argv)
    first, last, step = args.speeds
    speeds = np.arange(first, last + 1e-9, step)
    r = relations.ratio_for_inertance(args.inertance)          # eq 10 inverted
    pts = frc.frc_points(speeds, r, path=args.path, progress=None)
    amp = np.array([p.amplitude_m for p in pts])
    bare = frc.frc(speeds, None)                           # eq 14, tmd_force = 0
    args.out.mkdir(parents=True, exist_ok=True)
    np.savetxt(args.out / "one_frc.csv", np.column_stack([speeds, amp, bare]), delimiter=",",
               header="speed_rpm,amplitude_m,no_tmd_amplitude_m", comments="", fmt="%.10g")
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(speeds, bare, "k-", label="without TMD")
    ax.semilogy(speeds, amp, "r-", label=f"with TMD, I = {args.inertance:g} kg")
    ax.set_xlabel("s [rpm]")
    ax.set_ylabel("amplitude of x [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "one_frc.png", dpi=110)
    k = int(np.argmin(amp))
    print(f"converged {sum(p.converged for p in pts)}/{len(pts)}; minimum {amp[k]:.4g} m at "
          f"{speeds[k]:g} rpm; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
