"""Verification of the co-simulation master against CoupledRig (the exact coupled reference).

Two studies, numbers as CSV + JSON and a PNG in --out, tables printed:

1. Convergence (default): max |x_cosim - x_CoupledRig| over the common communication points
   of a run from rest (220 rpm, I = 7.2 kg, 4 s), versus the macro step h, for each scheme
   and input-extrapolation order, with the paper's dry friction (d = 11 N) and without it
   (d = 0, where the smooth error shows the schemes' formal orders). Observed order =
   log2(e(h)/e(h/2)).
2. Steady state (--steady): for the six paper settings and speeds over 150-250 rpm, the
   CoupledRig state after 150 periods starts both the co-simulation (at its defaults, or
   --scheme/--h) and CoupledRig on the same grid for --periods periods; the main-mass
   amplitude max |x| over the last two periods is compared. Reports the worst relative
   difference and the cost of the co-simulation per simulated second (same run).

    python benchmarks/cosim_convergence.py --out DIR             # convergence, ~30 s
    python benchmarks/cosim_convergence.py --out DIR --steady --scheme all   # ~3 x 2 min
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
from tqdm import tqdm

from pyfmu_wrapper import fmus, master, plots, relations

H_COARSE = 0.032
STEPS = [H_COARSE / 2 ** k for k in range(6)]  # 0.032 ... 0.001 s, all on one grid


def convergence(t_end: float = 4.0, speed_rpm: float = 220.0,
                inertance_kg: float = 7.2) -> list[dict]:
    """Error of x versus h for every scheme and extrapolation order, d = 11 N and d = 0."""
    r = relations.ratio_for_inertance(inertance_kg)
    rows = []
    cases = [(d, scheme, p) for d in (11.0, 0.0) for scheme in master.SCHEMES
             for p in (0, 1, 2)]
    for d, scheme, p in tqdm(cases, desc="convergence", file=sys.stderr):
        ref = master.simulate_coupled(speed_rpm, r, t_end, H_COARSE / 32,
                                      params={"friction_force": d})
        prev = None
        for h in STEPS:
            t0 = time.perf_counter()
            co = master.cosimulate(speed_rpm, r, t_end,
                                   master.scheme_options(scheme, h=h, extrapolation=p),
                                   tmd_params={"friction_force": d})
            cost = time.perf_counter() - t0
            stride = int(round(h / (H_COARSE / 32)))
            k = int(round(H_COARSE / h))
            err = float(np.max(np.abs(co["x"][::k] - ref["x"][::stride][::k])))
            order = math.log2(prev / err) if prev and err > 0 else float("nan")
            rows.append({"friction_N": d, "scheme": scheme, "extrapolation": p, "h_s": h,
                         "max_abs_error_m": err, "observed_order": order,
                         "ms_per_simulated_s": 1e3 * cost / t_end})
            prev = err
    return rows


def steady(scheme: str, h: float, periods: int, speeds: list[float],
           options: dict) -> list[dict]:
    """Steady-state amplitude of the co-simulation vs CoupledRig for the six settings."""
    rows = []
    cases = [(i, s) for i in fmus.PAPER_INERTANCES_KG for s in speeds]
    for inertance, s in tqdm(cases, desc=f"steady {scheme} h={h:g}", file=sys.stderr):
        r = relations.ratio_for_inertance(inertance)
        T = 60.0 / s
        settle = master.simulate_coupled(s, r, 150 * T, T / 100, record_every=100)
        t_s = float(settle["time"][-1])
        init = {k: float(settle[k][-1]) for k in master.STATE_KEYS}
        t_e = t_s + periods * T
        c0 = time.perf_counter()
        co = master.cosimulate(s, r, t_e, master.scheme_options(scheme, h=h, **options),
                               initial_state=init, t0=t_s)
        cost = time.perf_counter() - c0
        c0 = time.perf_counter()
        ref = master.simulate_coupled(s, r, t_e, h, initial_state=init, t0=t_s)
        cost_ref = time.perf_counter() - c0
        win_co = co["time"] >= t_e - 2 * T - 1e-9
        win_ref = ref["time"] >= t_e - 2 * T - 1e-9
        a_co = float(np.max(np.abs(co["x"][win_co])))
        a_ref = float(np.max(np.abs(ref["x"][win_ref])))
        rows.append({"inertance_kg": inertance, "speed_rpm": s, "amplitude_cosim_m": a_co,
                     "amplitude_coupled_m": a_ref, "relative_difference": a_co / a_ref - 1.0,
                     "ms_per_simulated_s": 1e3 * cost / (t_e - t_s),
                     "cost_vs_coupledrig_same_grid": cost / cost_ref})
    return rows


def write(rows: list[dict], out: Path, stem: str) -> None:
    with open(out / f"{stem}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    (out / f"{stem}.json").write_text(json.dumps(rows, indent=1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/cosim_convergence"))
    ap.add_argument("--steady", action="store_true", help="run the steady-amplitude check")
    ap.add_argument("--scheme", default=master.DEFAULT_SCHEME, choices=(*master.SCHEMES, "all"))
    ap.add_argument("--h", type=float, default=None, help="macro step [s] (default: scheme's)")
    ap.add_argument("--periods", type=int, default=60)
    ap.add_argument("--speeds", type=float, nargs="+",
                    default=list(range(150, 251, 5)))
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                    help="scheme option, e.g. refine=16 (repeatable)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.steady:
        options = {}
        for item in args.option:
            name, _, value = item.partition("=")
            options[name] = float(value) if "." in value or "e" in value else int(value)
        schemes = master.SCHEMES if args.scheme == "all" else (args.scheme,)
        summary = {}
        for scheme in schemes:
            h = master.scheme_options(scheme, h=args.h).h
            rows = steady(scheme, h, args.periods, args.speeds, options)
            write(rows, args.out, f"steady_{scheme}")
            worst = max(rows, key=lambda r: abs(r["relative_difference"]))
            cost = float(np.mean([r["ms_per_simulated_s"] for r in rows]))
            ratio = float(np.mean([r["cost_vs_coupledrig_same_grid"] for r in rows]))
            for r in rows:
                print(f"{scheme} I={r['inertance_kg']:5.1f} kg s={r['speed_rpm']:5.0f} rpm  "
                      f"A_cosim={r['amplitude_cosim_m']:.6f}  "
                      f"A_ref={r['amplitude_coupled_m']:.6f}  "
                      f"rel={r['relative_difference']:+.2e}")
            summary[scheme] = {"h_s": h, "options": options,
                               "worst_relative_difference": worst["relative_difference"],
                               "worst_at": [worst["inertance_kg"], worst["speed_rpm"]],
                               "ms_per_simulated_s": cost,
                               "cost_vs_coupledrig_same_grid": ratio,
                               "within_0.5_percent": abs(worst["relative_difference"]) <= 5e-3}
        (args.out / "steady_summary.json").write_text(json.dumps(summary, indent=1))
        for scheme, r in summary.items():
            print(f"scheme={scheme} h={r['h_s']:g} options={r['options']} "
                  f"worst_rel={r['worst_relative_difference']:+.3e} at I={r['worst_at'][0]} kg "
                  f"s={r['worst_at'][1]} rpm ms_per_simulated_s={r['ms_per_simulated_s']:.2f} "
                  f"cost_vs_coupledrig_same_grid={r['cost_vs_coupledrig_same_grid']:.2f}")
        return 0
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
    plots.convergence(args.out / "convergence.png", rows)
    print(f"wrote {args.out}/convergence.csv, .json, .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
