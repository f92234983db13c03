"""Where does the CVTController stop keeping up? Sweep of actuator rate x run-up duration.

    python -m benchmarks.runup_rate_sweep [--out out/runup_sweep] [--direction up|down]
        [--rates 0.05 0.1 0.2 0.5 1 2] [--durations 15 30 60 120] [--results FILE]

For each ramp duration (150 <-> 250 rpm, 5 s hold, 5 s tail, h = 5 ms) the best fixed ratio
is found once (pyfmu_wrapper.apps.runup.best_fixed_ratio, exact CoupledRig); for each actuator rate
[1/s] the controller is co-simulated, with actuator_rate = rate and actuator_rate_decrease
scaled by the same factor as the FMU defaults (0.5/s : 1/s). Writes sweep.csv / sweep.json
(peaks [m], the ratio best-fixed peak / controller peak: > 1 means the controller wins) and
sweep.png (that ratio vs duration, one line per rate) into --out, and the rows to
docs/results/runup_rate_sweep.json (benchmarks/results.py).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from benchmarks import results
from pyfmu_wrapper import fmus
from pyfmu_wrapper.apps import runup
from pyfmu_wrapper.progress import progress


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/runup_sweep"))
    ap.add_argument("--direction", choices=("up", "down"), default="up")
    ap.add_argument("--rates", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.5, 1.0, 2.0])
    ap.add_argument("--durations", type=float, nargs="+", default=[15.0, 30.0, 60.0, 120.0])
    ap.add_argument("--results", type=Path, default=None,
                    help="where to write the numbers (default "
                         "docs/results/runup_rate_sweep.json)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    cells = [(d, r) for d in args.durations for r in args.rates]
    best: dict[float, tuple[float, float]] = {}
    defaults = fmus.info("CVTController").parameters()
    down = defaults["actuator_rate_decrease"] / defaults["actuator_rate"]
    for d, rate in progress(cells, desc="actuator rate x ramp duration", unit="run"):
        ctrl = {"actuator_rate": rate, "actuator_rate_decrease": down * rate}
        sc = runup.scenario_pair(d, controller=ctrl)[args.direction]
        if d not in best:
            best[d] = runup.best_fixed_ratio(sc)
        run = runup.run_adaptive(sc)
        rows.append({"duration_s": d, "actuator_rate": rate, "sweep_rate_rpm_s": 100.0 / d,
                     "best_fixed_ratio": best[d][0], "best_fixed_peak_m": best[d][1],
                     "adaptive_peak_m": run.peak_m, "adaptive_rms_m": run.rms_m,
                     "max_ratio_rate": run.max_ratio_rate,
                     "fixed_over_adaptive": best[d][1] / run.peak_m})
    keys = list(rows[0])
    np.savetxt(args.out / "sweep.csv", np.array([[r[k] for k in keys] for r in rows]),
               delimiter=",", header=",".join(keys), comments="", fmt="%.9g")
    (args.out / "sweep.json").write_text(json.dumps(rows, indent=1) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for rate in args.rates:
        sel = [r for r in rows if r["actuator_rate"] == rate]
        ax.plot([r["duration_s"] for r in sel], [r["fixed_over_adaptive"] for r in sel],
                marker="o", label=f"actuator rate {rate:g} /s")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(f"run-{args.direction} duration 150 <-> 250 rpm [s]")
    ax.set_ylabel("best fixed peak / controller peak  (> 1: controller wins)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "sweep.png", dpi=120)
    for r in rows:
        print(f"T = {r['duration_s']:6.1f} s  rate {r['actuator_rate']:5.2f}/s  fixed "
              f"{r['best_fixed_peak_m'] * 1e3:6.2f} mm  controller "
              f"{r['adaptive_peak_m'] * 1e3:6.2f} mm  ratio {r['fixed_over_adaptive']:.3f}")
    print(f"wrote {args.out}/sweep.csv, sweep.json, sweep.png")
    results.write("runup_rate_sweep", {"direction": args.direction, "rows": rows},
                  path=args.results, argv=argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
