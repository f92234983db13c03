"""A sweep on a dask cluster. With --scheduler ADDRESS it runs on an existing cluster (start
one with `dask scheduler` and `dask worker ADDRESS --nthreads 1` on machines that have this
package installed); without it, it starts a LocalCluster here, prints its address and connects
to it by that address exactly as it would to a remote one. Writes sweep.csv and sweep.json
(which states the amplitude convention, --convention as_printed|paper_scale).

    python examples/dask_cluster_sweep.py --scheduler tcp://127.0.0.1:8786
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from pyfmu_wrapper import conventions, dask_cluster, fmus
from pyfmu_wrapper.analysis import sweep


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scheduler", default=None, help="address of a running dask scheduler")
    ap.add_argument("--workers", type=int, default=2, help="LocalCluster size without one")
    ap.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 2.0),
                    metavar=("FIRST", "LAST", "STEP"), help="speed grid [rpm]")
    ap.add_argument("--inertances", type=float, nargs="+",
                    default=list(fmus.PAPER_INERTANCES_KG), help="CVT settings as I [kg]")
    ap.add_argument("--out", type=Path, default=Path("out/dask_sweep"))
    conventions.add_convention(ap)
    args = ap.parse_args(argv)
    conv = conventions.from_args(args)
    first, last, step = args.speeds
    speeds = np.arange(first, last + 1e-9, step)
    cluster = None
    address = args.scheduler
    if address is None:
        from dask.distributed import LocalCluster

        cluster = LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        address = cluster.scheduler_address
        print(f"started a LocalCluster at {address}")
    try:
        res = sweep.run_sweep(sweep.SweepGrid(speeds, inertances_kg=args.inertances,
                                              no_tmd=True),
                              params=conv.params(),
                              execution=sweep.Execution(scheduler=address), out_dir=args.out,
                              stem="sweep")
    finally:
        if cluster is not None:
            with dask_cluster.quiet_shutdown():
                cluster.close()
    conventions.stamp_json_file(args.out / "sweep.json", conv)
    print(f"{res.amplitude_m.size} steady states on {res.n_workers} workers in "
          f"{res.wall_s:.1f} s; all converged: {bool(res.converged.all())}; {conv.name}; "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
