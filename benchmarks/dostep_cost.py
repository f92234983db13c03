"""Cost of one fmi2DoStep of each FMU, and accuracy, against a scipy baseline measured in
the same run.

    python benchmarks/dostep_cost.py [--seconds 10]

For each FMU and communication step h it simulates `--seconds` of the rig at 220 rpm,
I = 7.2 kg (friction on) and prints microseconds per doStep, internal solver steps per
doStep, and — for CoupledRig — the maximum deviation from a tight scipy Radau reference
(rtol 1e-10) together with the time scipy's Radau (rtol 1e-8, the same equations in
Python) needs for the same span: the ratio is the speed-up of the FMU.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.integrate import solve_ivp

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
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
    for ident in ("CoupledRig", "MainStructure", "TMDCVT"):
        for h in (1e-4, 1e-3, 0.05, T):
            t_end = math.floor(args.seconds / h) * h
            per_step, x = run_fmu(ident, values[ident], t_end, h)
            total = per_step * round(t_end / h)
            err = ""
            speed = ""
            if ident == "CoupledRig":
                tt = np.arange(len(x)) * h
                err = f"{np.max(np.abs(x - ref.sol(tt)[0])):.2e}"
                speed = f"{scipy_s / total * t_end / args.seconds:.0f}x"
            print(f"{ident:14s} {h:9.2e} {per_step * 1e6:10.1f} {total:10.4f} {speed:>9s} "
                  f"{err:>15s}")


if __name__ == "__main__":
    main()
