"""Speed of the sim-to-real gap diagnosis on one paper-sized dataset.

    python -m benchmarks.diagnosis_speed [--workers 2] [--effect ratio_offset --magnitude 0.03]
        [--seed 7] [--results FILE]

Makes a paper-shaped dataset with the independent emulator (tests/reference/rig_emulator.py;
its time is printed separately, it is not part of the diagnosis), then times the full
diagnosis (all five candidates, dask LocalCluster with --workers processes, cluster start-up
included) and, as a baseline measured in the same run, the nominal-model evaluation alone
(serial, in this process: its wall and CPU time). The targets are absolute seconds, so whether
they are met depends on the machine (docs/results/diagnosis_speed.json records its CPU model
and load); the ratios to the baseline are what compares runs on different machines.
The diagnosis runs as ``python -m pyfmu_wrapper diagnose`` in a subprocess, so that its CPU
time is that of the whole process tree (the dask workers included: resource.getrusage of the
reaped children). Targets: <= 60 s wall and <= 120 s CPU on 2 cores. Prints the measured
times and writes them to
docs/results/diagnosis_speed.json (benchmarks/results.py); the dataset and the diagnosis
outputs go to a temporary directory.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import results
from pyfmu_wrapper.apps.diagnosis import data, fitting
from tests.reference import rig_emulator as em


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--effect", default="ratio_offset")
    ap.add_argument("--magnitude", type=float, default=0.03)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--results", type=Path, default=None,
                    help="where to write the numbers (default "
                         "docs/results/diagnosis_speed.json)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "rig.csv"
        t0 = time.perf_counter()
        em.write_csv(em.make_dataset(args.effect, args.magnitude, args.seed), str(csv))
        t_emu = time.perf_counter() - t0
        ds = data.read_dataset(csv)
        t0, c0 = time.perf_counter(), time.process_time()
        fitting.build_surrogates(ds, effects=())
        t_nom, cpu_nom = time.perf_counter() - t0, time.process_time() - c0
        host = results.machine()             # the load average before the diagnosis
        t0, c0 = time.perf_counter(), _children_cpu()
        subprocess.run([sys.executable, "-m", "pyfmu_wrapper", "diagnose", str(csv), "--out",
                        str(Path(tmp) / "out"), "--workers", str(args.workers), "--quiet"],
                       check=True)
        t_diag, cpu_diag = time.perf_counter() - t0, _children_cpu() - c0
        js = json.loads((Path(tmp) / "out" / "diagnosis.json").read_text())
    print(f"dataset: {len(ds.points)} points, {len(ds.settings())} settings "
          f"(emulator {args.effect} = {args.magnitude}, made in {t_emu:.1f} s)")
    print(f"baseline, nominal model only (serial): {t_nom:.2f} s wall, {cpu_nom:.2f} s CPU")
    print(f"full diagnosis ({args.workers} workers): {t_diag:.1f} s wall "
          f"= {t_diag / t_nom:.1f}x the nominal baseline; target 60 s: "
          f"{'met' if t_diag <= 60 else 'NOT met'}; CPU of the process tree {cpu_diag:.1f} s "
          f"= {cpu_diag / cpu_nom:.1f}x the baseline's CPU, "
          f"target 120 s: {'met' if cpu_diag <= 120 else 'NOT met'}")
    print(f"machine: {host['cpu']}, {host['cores']} cores, "
          f"load average {host['load_average_1min']} before the diagnosis")
    print(f"verdict: {js['verdict']['effect']}")
    results.write("diagnosis_speed",
                  {"points": len(ds.points), "settings": len(ds.settings()),
                   "effect": args.effect, "magnitude": args.magnitude, "seed": args.seed,
                   "workers": args.workers, "emulator_s": t_emu,
                   "nominal_baseline_serial_s": t_nom,
                   "nominal_baseline_serial_cpu_s": cpu_nom, "diagnosis_s": t_diag,
                   "diagnosis_cpu_s": cpu_diag,
                   "diagnosis_over_baseline_wall": t_diag / t_nom,
                   "diagnosis_cpu_over_baseline_cpu": cpu_diag / cpu_nom,
                   "load_average_1min_before": host["load_average_1min"], "target_s": 60.0,
                   "target_cpu_s": 120.0,
                   "target_met": t_diag <= 60.0 and cpu_diag <= 120.0,
                   "verdict": js["verdict"]["effect"]}, path=args.results, argv=argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
