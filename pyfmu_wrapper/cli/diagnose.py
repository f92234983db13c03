"""``python -m pyfmu_wrapper diagnose DATA.csv --out DIR``: the sim-to-real gap diagnosis."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from .common import add_output_control, add_overwrite, progress_setting


def register(sub: argparse._SubParsersAction) -> None:
    ap = sub.add_parser("diagnose", help="diagnose the sim-to-real gap of rig data",
                        description="Where the nominal model misses the data, which "
                        "unmodelled effect explains it (held-out), and how far the gap "
                        "shrinks. Writes DIR/diagnosis.json and DIR/report.md (+ PNG).")
    ap.add_argument("data", type=Path, help="CSV: config,ratio,speed_rpm,amplitude_m")
    ap.add_argument("--out", type=Path, default=Path("out/diagnosis"), help="output folder")
    ap.add_argument("--workers", type=int, default=2,
                    help="dask LocalCluster worker processes (0 = serially, without dask; "
                         "default: 2)")
    add_output_control(ap)
    add_overwrite(ap)
    ap.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import limits, outputs
    from ..apps.diagnosis import report
    from ..apps.diagnosis.data import read_dataset

    t0 = time.perf_counter()
    limits.check_workers("--workers", args.workers)
    read_dataset(args.data)       # a malformed file is reported before anything runs
    outputs.check_out_dir(args.out, args.overwrite)
    with outputs.staged_dir(args.out, args.overwrite) as tmp:
        js = report.run(args.data, tmp, workers=args.workers,
                        progress=progress_setting(args))
    v = js["verdict"]
    print(f"verdict: {v['effect']} (confidence {v['confidence']:.2f})  held-out RMS log "
          f"{js['gap']['rms_log']:.4f} -> "
          f"{v['heldout_rms_log_after']:.4f} (noise floor {js['noise_floor_rms_log']:.4f})")
    print(f"wrote {args.out / 'diagnosis.json'} and {args.out / 'report.md'} "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0
