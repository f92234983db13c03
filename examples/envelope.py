"""The envelope (Fig 6): at each speed, the smallest main-mass amplitude over a grid of
inertances, i.e. the response when the CVT is always set to its best ratio. Runs on a dask
LocalCluster. Writes envelope.csv with envelope.json (its amplitude convention and the
extra points near the envelope's peaks), envelope_grid.csv/.json and envelope.png.

    python examples/envelope.py --n-inertances 200 --speeds 150 250 1 --workers 2 \
        [--convention as_printed|paper_scale]

The plotted curves add a fine speed grid (all inertances) between the grid neighbours of
each peak, so the peaks are drawn as computed rather than cut flat by the speed step.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pyfmu_wrapper import conventions, plots
from pyfmu_wrapper.analysis import frc, sweep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-inertances", type=int, default=200, help="grid over [2.4, 12] kg")
    ap.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                    metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")
    ap.add_argument("--crank-amplitude", type=float, default=None,
                    help="excitation amplitude A [m] set explicitly (not with --convention)")
    conventions.add_convention(ap)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("out/envelope"))
    args = ap.parse_args(argv)
    try:
        conv = conventions.from_args(args)
    except ValueError as exc:
        ap.error(str(exc))
    params = conv.params()
    first, last, step = args.speeds
    speeds = np.arange(first, last + 1e-9, step)
    grid_I = frc.inertance_grid(n=args.n_inertances)
    ex = sweep.Execution(n_workers=args.workers)
    res = sweep.run_sweep(sweep.SweepGrid(speeds, inertances_kg=grid_I, no_tmd=True),
                          params=params, execution=ex, out_dir=args.out, stem="envelope_grid")
    conventions.stamp_json_file(args.out / "envelope_grid.json", conv)
    env, env_I = frc.envelope(res.amplitude_m[1:], res.inertances_kg[1:])   # as applied
    np.savetxt(args.out / "envelope.csv",
               np.column_stack([speeds, res.amplitude_m[0], env, env_I]), delimiter=",",
               header="speed_rpm,no_tmd_m,envelope_m,envelope_inertance_kg", comments="",
               fmt="%.10g")
    # the same grid of inertances (and no TMD) at fine speeds around the peaks
    fine = np.unique(np.concatenate([plots.peak_speeds(speeds, env, points=21, max_peaks=2),
                                     plots.peak_speeds(speeds, res.amplitude_m[0],
                                                       points=21, max_peaks=1)]))
    refinement: dict = {"speeds_rpm": fine.tolist()}
    s_env, a_env, s_bare, a_bare = speeds, env, speeds, res.amplitude_m[0]
    if fine.size:
        extra = sweep.run_sweep(sweep.SweepGrid(fine, inertances_kg=grid_I, no_tmd=True),
                                params=params, execution=ex)
        fine_env, fine_I = frc.envelope(extra.amplitude_m[1:], extra.inertances_kg[1:])
        refinement.update(no_tmd_m=extra.amplitude_m[0], envelope_m=fine_env,
                          envelope_inertance_kg=fine_I)
        s_env, a_env = plots.merge_curve(speeds, env, fine, fine_env)
        s_bare, a_bare = plots.merge_curve(speeds, res.amplitude_m[0], fine,
                                           extra.amplitude_m[0])
    conventions.write_csv_sidecar(args.out / "envelope.csv", conv, {
        "n_inertances": int(grid_I.size), "inertance_range_kg": [grid_I[0], grid_I[-1]],
        "peak_refinement": refinement})
    plots.frc(args.out / "envelope.png",
              {"without TMD": (s_bare, a_bare),
               f"envelope over {grid_I.size} inertances": (s_env, a_env)},
              title=f"envelope (best CVT setting at each speed); {conv.label}", logy=True)
    print(f"{res.amplitude_m.size} steady states in {res.wall_s:.1f} s on {res.n_workers} "
          f"workers; all converged: {bool(res.converged.all())}; {conv.name}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
