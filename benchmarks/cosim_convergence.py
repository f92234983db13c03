"""Verification of the co-simulation master against CoupledRig (the exact coupled reference).

Two studies, numbers as CSV + JSON and a PNG in --out, tables printed:

1. Convergence (default): max |x_cosim - x_CoupledRig| over the common communication points
   of a run from rest (220 rpm, I = 7.2 kg, 4 s), versus the macro step h, for each scheme
   and input-extrapolation order, with the paper's dry friction (d = 11 N) and without it
   (d = 0, where the smooth error shows the schemes' formal orders). Observed order =
   log2(e(h)/e(h/2)). Also the momentum transfer: a ratio sweep 1.2 + 0.6 sin(2 pi t/4)
   (3 s, 220 rpm, iterative at h = 2 ms) with and without it, error of x relative to the
   CoupledRig amplitude.
2. Steady state (--steady): for the six paper settings and speeds over 150-250 rpm, the
   CoupledRig state after 150 periods starts both the co-simulation (at its defaults, or
   --scheme/--h/--option) and CoupledRig on the same grid for --periods periods; the
   main-mass amplitude max |x| over the last two periods is compared. Reports the worst
   relative difference and the CPU cost of the co-simulation per simulated second (same run).

    python -m benchmarks.cosim_convergence --out DIR             # convergence
    python -m benchmarks.cosim_convergence --out DIR --steady --scheme all

--write-results adds the measured table to docs/results/cosim_convergence.json (or FILE),
with the git commit it ran on: "convergence", or under "steady" one entry per scheme and step.
Costs are CPU time (time.process_time) of this process.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import results
from pyfmu_wrapper import fmus, master, plots, relations
from pyfmu_wrapper.progress import progress

H_COARSE = 0.032
STEPS = [H_COARSE / 2 ** k for k in range(6)]  # 0.032 ... 0.001 s, all on one grid
RESULTS = fmus.REPO / "docs" / "results" / "cosim_convergence.json"
CONVERGENCE_SETTING = {"speed_rpm": 220.0, "inertance_kg": 7.2, "t_end_s": 4.0,
                       "from_rest": True, "frictions_N": [11.0, 0.0]}
SWEEP_SETTING = {"speed_rpm": 220.0, "schedule": "1.2 + 0.6 sin(2 pi t / 4)", "t_end_s": 3.0,
                 "scheme": "iterative", "h_s": 2e-3}


def convergence(t_end: float = 4.0, speed_rpm: float = 220.0,
                inertance_kg: float = 7.2) -> list[dict]:
    """Error of x versus h for every scheme and extrapolation order, d = 11 N and d = 0."""
    r = relations.ratio_for_inertance(inertance_kg)
    rows = []
    cases = [(d, scheme, p) for d in (11.0, 0.0) for scheme in master.SCHEMES
             for p in (0, 1, 2)]
    for d, scheme, p in progress(cases, desc="convergence: friction x scheme x order"):
        ref = master.simulate_coupled(speed_rpm, r, t_end, H_COARSE / 32,
                                      params={"friction_force": d})
        prev = None
        for h in STEPS:
            c0 = time.process_time()
            co = master.cosimulate(speed_rpm, r, t_end,
                                   master.scheme_options(scheme, h=h, extrapolation=p),
                                   tmd_params={"friction_force": d})
            cost = time.process_time() - c0
            stride = int(round(h / (H_COARSE / 32)))
            k = int(round(H_COARSE / h))
            err = float(np.max(np.abs(co["x"][::k] - ref["x"][::stride][::k])))
            order = math.log2(prev / err) if prev and err > 0 else float("nan")
            rows.append({"friction_N": d, "scheme": scheme, "extrapolation": p, "h_s": h,
                         "max_abs_error_m": err, "observed_order": order,
                         "cpu_ms_per_simulated_s": 1e3 * cost / t_end})
            prev = err
    return rows


def ratio_sweep() -> dict:
    """x error of a ratio sweep relative to the CoupledRig amplitude, with and without the
    momentum transfer (SWEEP_SETTING)."""
    s, t_end, h = SWEEP_SETTING["speed_rpm"], SWEEP_SETTING["t_end_s"], SWEEP_SETTING["h_s"]

    def schedule(t: float) -> float:
        return 1.2 + 0.6 * math.sin(2 * math.pi * t / 4.0)

    ref = master.simulate_coupled(s, schedule, t_end, h)
    amp = float(np.max(np.abs(ref["x"])))
    out = {}
    for transfer in (True, False):
        co = master.cosimulate(s, schedule, t_end,
                               master.IterativeOptions(h=h, momentum_transfer=transfer))
        err = float(np.max(np.abs(co["x"] - ref["x"])))
        out["with_transfer" if transfer else "without_transfer"] = err / amp
    return out


def convergence_summary(rows: list[dict]) -> dict:
    """Per friction level and scheme: the observed order from h = 8 ms to 2 ms,
    log2(e(8 ms)/e(2 ms))/2 (past the coarsest steps, above the iterative scheme's tolerance
    floor at 1 ms), and the accuracy gain of order-2 over held (order-0) inputs at 4 ms."""
    def err(d: float, scheme: str, p: int, h: float) -> float:
        return next(r["max_abs_error_m"] for r in rows if r["friction_N"] == d
                    and r["scheme"] == scheme and r["extrapolation"] == p
                    and abs(r["h_s"] - h) < 1e-12)

    out: dict = {}
    for d in (11.0, 0.0):
        for scheme in master.SCHEMES:
            out[f"d={d:g}N {scheme}"] = {
                "observed_order_8_to_2ms": {
                    f"p={p}": 0.5 * math.log2(err(d, scheme, p, 8e-3) / err(d, scheme, p, 2e-3))
                    for p in (0, 1, 2)},
                "order2_gain_over_order0_at_4ms": err(d, scheme, 0, 4e-3) / err(d, scheme, 2, 4e-3)}
    return out


def steady(options: master.SchemeOptions, periods: int, speeds: list[float]) -> list[dict]:
    """Steady-state amplitude of the co-simulation vs CoupledRig for the six settings."""
    rows = []
    cases = [(i, s) for i in fmus.PAPER_INERTANCES_KG for s in speeds]
    for inertance, s in progress(cases, desc=f"steady states {options.scheme} h={options.h:g}"):
        r = relations.ratio_for_inertance(inertance)
        T = 60.0 / s
        settle = master.simulate_coupled(s, r, 150 * T, T / 100, record_every=100)
        t_s = float(settle["time"][-1])
        init = {k: float(settle[k][-1]) for k in master.STATE_KEYS}
        t_e = t_s + periods * T
        c0 = time.process_time()
        co = master.cosimulate(s, r, t_e, options, initial_state=init, t0=t_s)
        cost = time.process_time() - c0
        c0 = time.process_time()
        ref = master.simulate_coupled(s, r, t_e, options.h, initial_state=init, t0=t_s)
        cost_ref = time.process_time() - c0
        win_co = co["time"] >= t_e - 2 * T - 1e-9
        win_ref = ref["time"] >= t_e - 2 * T - 1e-9
        a_co = float(np.max(np.abs(co["x"][win_co])))
        a_ref = float(np.max(np.abs(ref["x"][win_ref])))
        rows.append({"inertance_kg": inertance, "speed_rpm": s, "amplitude_cosim_m": a_co,
                     "amplitude_coupled_m": a_ref, "relative_difference": a_co / a_ref - 1.0,
                     "cpu_ms_per_simulated_s": 1e3 * cost / (t_e - t_s),
                     "cost_vs_coupledrig_same_grid": cost / cost_ref})
    return rows


def steady_summary(options: master.SchemeOptions, overrides: dict, rows: list[dict]) -> dict:
    worst = max(rows, key=lambda r: abs(r["relative_difference"]))
    return {"scheme": options.scheme, "h_s": options.h, "options": overrides,
            "worst_relative_difference": worst["relative_difference"],
            "worst_at": {"inertance_kg": worst["inertance_kg"],
                         "speed_rpm": worst["speed_rpm"]},
            "cpu_ms_per_simulated_s": float(np.mean([r["cpu_ms_per_simulated_s"]
                                                     for r in rows])),
            "cost_vs_coupledrig_same_grid": float(np.mean([r["cost_vs_coupledrig_same_grid"]
                                                           for r in rows])),
            "within_0.5_percent": abs(worst["relative_difference"]) <= 5e-3}


def write(rows: list[dict], out: Path, stem: str) -> None:
    with open(out / f"{stem}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / f"{stem}.json").write_text(json.dumps(rows, indent=1))


def provenance(argv: list[str]) -> dict:
    """The command and the git commit it ran on (benchmarks.results)."""
    return {"commit": results.commit(), "worktree_clean": results.worktree_clean(),
            "command": results.command("cosim_convergence", argv)}


def update_results(path: Path, key: str, entry: dict, sub: str | None = None) -> None:
    """Set results[key] (or results[key][sub]) in the JSON file, keeping the other entries."""
    doc = json.loads(path.read_text()) if path.exists() else {}
    doc["benchmark"] = "python -m benchmarks.cosim_convergence"
    if sub is None:
        doc[key] = entry
    else:
        doc.setdefault(key, {})[sub] = entry
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {path} ({key}{'/' + sub if sub else ''})")


def parse_option(item: str) -> tuple[str, object]:
    name, _, value = item.partition("=")
    if value.lower() in ("true", "false"):
        return name, value.lower() == "true"
    try:
        return name, int(value)
    except ValueError:
        return name, float(value)


def run_steady(args: argparse.Namespace, argv: list[str]) -> int:
    overrides = dict(parse_option(item) for item in args.option)
    schemes = master.SCHEMES if args.scheme == "all" else (args.scheme,)
    summary = {}
    for scheme in schemes:
        options = master.scheme_options(scheme, h=args.h, **overrides)
        rows = steady(options, args.periods, args.speeds)
        write(rows, args.out, f"steady_{scheme}")
        for r in rows:
            print(f"{scheme} I={r['inertance_kg']:5.1f} kg s={r['speed_rpm']:5.0f} rpm  "
                  f"A_cosim={r['amplitude_cosim_m']:.6f}  A_ref={r['amplitude_coupled_m']:.6f}  "
                  f"rel={r['relative_difference']:+.2e}")
        summary[scheme] = steady_summary(options, overrides, rows)
        if args.write_results:
            entry = dict(summary[scheme], **provenance(argv),
                         grid={"inertances_kg": list(fmus.PAPER_INERTANCES_KG),
                               "speeds_rpm": list(args.speeds), "periods": args.periods})
            label = f"{scheme} h={options.h * 1e3:g}ms" + "".join(
                f" {k}={v}" for k, v in sorted(overrides.items()))
            update_results(args.write_results, "steady", entry, label)
    (args.out / "steady_summary.json").write_text(json.dumps(summary, indent=1))
    for scheme, r in summary.items():
        print(f"scheme={scheme} h={r['h_s']:g} options={r['options']} "
              f"worst_rel={r['worst_relative_difference']:+.3e} at "
              f"I={r['worst_at']['inertance_kg']} kg s={r['worst_at']['speed_rpm']} rpm "
              f"cpu_ms_per_simulated_s={r['cpu_ms_per_simulated_s']:.2f} "
              f"cost_vs_coupledrig_same_grid={r['cost_vs_coupledrig_same_grid']:.2f}")
    return 0


def run_convergence(args: argparse.Namespace, argv: list[str]) -> int:
    rows = convergence()
    write(rows, args.out, "convergence")
    print(f"{'d[N]':>5} {'scheme':>13} {'p':>2} " + " ".join(f"{h:>9.4f}" for h in STEPS))
    for d in (11.0, 0.0):
        for scheme in master.SCHEMES:
            for p in (0, 1, 2):
                sel = [r for r in rows if r["friction_N"] == d and r["scheme"] == scheme
                       and r["extrapolation"] == p]
                print(f"{d:5.1f} {scheme:>13} {p:2d} "
                      + " ".join(f"{r['max_abs_error_m']:9.2e}" for r in sel)
                      + "   orders " + " ".join(f"{r['observed_order']:.2f}" for r in sel[1:]))
    sweep = ratio_sweep()
    print(f"ratio sweep, x error / amplitude: {sweep}")
    plots.convergence(args.out / "convergence.png", rows)
    print(f"wrote {args.out}/convergence.csv, .json, .png")
    if args.write_results:
        entry = {**provenance(argv), "setting": CONVERGENCE_SETTING, "steps_s": STEPS,
                 "summary": convergence_summary(rows),
                 "ratio_sweep": {"setting": SWEEP_SETTING,
                                 "x_error_over_amplitude": sweep},
                 "rows": rows}
        update_results(args.write_results, "convergence", entry)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(prog="python -m benchmarks.cosim_convergence",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/cosim_convergence"),
                    help="folder for the CSV/JSON/PNG of this run")
    ap.add_argument("--write-results", type=Path, nargs="?", const=RESULTS, default=None,
                    metavar="FILE", help=f"add the measured table to FILE (default {RESULTS})")
    ap.add_argument("--steady", action="store_true", help="run the steady-amplitude check")
    ap.add_argument("--scheme", default=master.DEFAULT_SCHEME, choices=(*master.SCHEMES, "all"))
    ap.add_argument("--h", type=float, default=None, help="macro step [s] (default: scheme's)")
    ap.add_argument("--periods", type=int, default=60)
    ap.add_argument("--speeds", type=float, nargs="+",
                    default=[float(s) for s in range(150, 251, 5)])
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                    help="scheme option (a field of the scheme's options), e.g. refine=16 "
                    "(repeatable)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.steady:
        return run_steady(args, argv)
    return run_convergence(args, argv)


if __name__ == "__main__":
    sys.exit(main())
