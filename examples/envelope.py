"""The envelope (Fig 6): at each speed, the smallest main-mass amplitude over a grid of
inertances, i.e. the response when the CVT is always set to its best ratio. Runs on a dask
LocalCluster. Writes envelope.csv, envelope_grid.csv/.json and envelope.png.

    python examples/envelope.py --n-inertances 200 --speeds 150 250 1 --workers 2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pyfmu_wrapper.analysis import frc, sweep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-inertances", type=int, default=200, help="grid over [2.4, 12] kg")
    ap.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                    metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")
    ap.add_argument("--crank-amplitude", type=float, default=None,
                    help="excitation amplitude A [m] (paper's numbers: 0.014775 = A/2)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("out/envelope"))
    args = ap.parse_args(argv)
    first, last, step = args.speeds
    speeds = np.arange(first, last + 1e-9, step)
    params = {} if args.crank_amplitude is None else {"crank_amplitude": args.crank_amplitude}
    grid_I = frc.inertance_grid(n=args.n_inertances)
    res = sweep.run_sweep(sweep.SweepGrid(speeds, inertances_kg=grid_I, no_tmd=True),
                          params=params, execution=sweep.Execution(n_workers=args.workers),
                          out_dir=args.out, stem="envelope_grid")
    env, env_I = frc.envelope(res.amplitude_m[1:], res.inertances_kg[1:])   # as applied
    np.savetxt(args.out / "envelope.csv",
               np.column_stack([speeds, res.amplitude_m[0], env, env_I]), delimiter=",",
               header="speed_rpm,no_tmd_m,envelope_m,envelope_inertance_kg", comments="",
               fmt="%.10g")
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogy(speeds, res.amplitude_m[0], "k-", label="without TMD")
    ax.semilogy(speeds, env, "r--", label=f"envelope over {grid_I.size} inertances")
    ax.set_xlabel("s [rpm]")
    ax.set_ylabel("amplitude of x [m]")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "envelope.png", dpi=110)
    print(f"{res.amplitude_m.size} steady states in {res.wall_s:.1f} s on {res.n_workers} "
          f"workers; all converged: {bool(res.converged.all())}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
