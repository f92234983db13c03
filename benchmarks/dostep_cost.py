"""Cost of one fmi2DoStep of each FMU, and accuracy, against a scipy baseline measured in
the same run.

    python -m benchmarks.dostep_cost [--seconds 10] [--results FILE]

For each FMU and communication step h it simulates `--seconds` of the rig at 220 rpm,
I = 7.2 kg (friction on) and prints microseconds per doStep and — for CoupledRig — the
maximum deviation from a tight scipy Radau reference (rtol 1e-10) together with the time
scipy's Radau (rtol 1e-8) needs for the same span: the ratio is the speed-up of the FMU.
The reference and the baseline integrate eqs 12-13 of the independent test oracle
(tests/reference/oracle.py). The numbers go to docs/results/dostep_cost.json
(benchmarks/results.py).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from benchmarks import results
from pyfmu_wrapper import fmus, relations
from tests.reference import oracle


def run_fmu(ident: str, values: dict, t_end: float, h: float) -> tuple[float, np.ndarray]:
    with fmus.Instance(ident) as inst:
        inst.initialize(values)
        vr = inst.vr("x") if ident != "TMDCVT" else inst.vr("relative_displacement")
        n = int(round(t_end / h))
        x = np.empty(n + 1)
        x[0] = inst.fmu.getReal([vr])[0]
        t0 = time.perf_counter()
        for i in range(n):
            inst.fmu.doStep(i * h, h)
            x[i + 1] = inst.fmu.getReal([vr])[0]
        dt = time.perf_counter() - t0
    return dt / n, x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--results", type=Path, default=None,
                    help="where to write the numbers (default docs/results/dostep_cost.json)")
    args = ap.parse_args(argv)
    s, I = 220.0, 7.2
    r = relations.ratio_for_inertance(I)
    T = 60.0 / s
    f, jac = oracle.rig_rhs(s, r)
    ref = solve_ivp(f, (0, args.seconds), [0, 0, 0, 0], method="Radau", rtol=1e-10,
                    atol=1e-13, jac=jac, dense_output=True)
    t0 = time.perf_counter()
    solve_ivp(f, (0, args.seconds), [0, 0, 0, 0], method="Radau", rtol=1e-8, atol=1e-11,
              jac=jac)
    scipy_s = time.perf_counter() - t0
    print(f"scipy Radau rtol 1e-8 baseline: {scipy_s:.3f} s for {args.seconds:g} s simulated")
    print(f"{'FMU':14s} {'h [s]':>9s} {'us/doStep':>10s} {'FMU s/sim':>10s} "
          f"{'speed-up':>9s} {'max|x-ref| [m]':>15s}")
    values = {"TMDCVT": {"cvt_ratio": r, "base_acceleration": 1.0},
              "MainStructure": {"speed_rpm": s},
              "CoupledRig": {"cvt_ratio": r, "speed_rpm": s}}
    rows = []
    for ident in ("CoupledRig", "MainStructure", "TMDCVT"):
        for h in (1e-4, 1e-3, 0.05, T):
            t_end = math.floor(args.seconds / h) * h
            per_step, x = run_fmu(ident, values[ident], t_end, h)
            total = per_step * round(t_end / h)
            row = {"fmu": ident, "h_s": h, "us_per_dostep": per_step * 1e6,
                   "fmu_s_per_span": total, "speedup_vs_scipy": None, "max_abs_err_m": None}
            err = ""
            speed = ""
            if ident == "CoupledRig":
                tt = np.arange(len(x)) * h
                row["max_abs_err_m"] = float(np.max(np.abs(x - ref.sol(tt)[0])))
                row["speedup_vs_scipy"] = scipy_s / total * t_end / args.seconds
                err = f"{row['max_abs_err_m']:.2e}"
                speed = f"{row['speedup_vs_scipy']:.0f}x"
            rows.append(row)
            print(f"{ident:14s} {h:9.2e} {per_step * 1e6:10.1f} {total:10.4f} {speed:>9s} "
                  f"{err:>15s}")
    results.write("dostep_cost", {"seconds_simulated": args.seconds, "speed_rpm": s,
                                  "inertance_kg": I, "scipy_radau_rtol1e-8_s": scipy_s,
                                  "rows": rows}, path=args.results, argv=argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
