"""A run-down (or run-up) with the automatic CVT ratio controller, with and without its
energy gate.

    python examples/runup.py --out out/example_runup [--direction down|up] [--duration 60]
        [--actuator-rate 1.0] [--convention as_printed|paper_scale]

Co-simulates MainStructure + TMDCVT + CVTController through 250 -> 150 rpm (or up) and
prints the peak main-mass displacement of the controller with its defaults (main-mass
displacement only, slow ratio decreases) and with the TMD velocity connected and the energy
gate on (energy_gate_fraction 0.1, actuator_rate_decrease 0.5), next to the best fixed ratio.
Measured (60 s run-down, 1/s): best fixed 61.3 mm, x only 51.1 mm, gate on 49.1 mm.
Writes
example_runup.png (ratio command and displacement vs speed), example_runup.csv and
example_runup.json (the amplitude convention and the peaks).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from pyfmu_wrapper import conventions, plots
from pyfmu_wrapper.apps import runup
from pyfmu_wrapper.apps.controller_table import table_ratio


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="run-up with the CVTController")
    ap.add_argument("--out", type=Path, default=Path("out/example_runup"))
    ap.add_argument("--duration", type=float, default=60.0, help="ramp duration [s]")
    ap.add_argument("--actuator-rate", type=float, default=1.0, help="ratio units per second")
    ap.add_argument("--direction", choices=("up", "down"), default="down")
    conventions.add_convention(ap)
    args = ap.parse_args(argv)
    conv = conventions.from_args(args)
    controller = {"actuator_rate": args.actuator_rate}
    sc = replace(runup.scenario_pair(args.duration, controller=controller)[args.direction],
                 structure_params=conv.params())
    gate = dict(controller, energy_gate_fraction=0.1, actuator_rate_decrease=0.5)
    sc_gate = replace(runup.scenario_pair(args.duration, controller=gate)[args.direction],
                      structure_params=conv.params())
    r_best, peak_best = runup.best_fixed_ratio(sc)
    gated = runup.run_adaptive(sc_gate, progress=None)
    plain = runup.run_adaptive(sc, progress=None, measure_tmd_velocity=False)
    print(f"best fixed ratio {r_best:.4f}: peak {peak_best * 1e3:.2f} mm (CoupledRig)")
    print(f"controller, energy gate on : peak {gated.peak_m * 1e3:.2f} mm")
    print(f"controller, x only         : peak {plain.peak_m * 1e3:.2f} mm")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.mkdir(parents=True, exist_ok=True)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for run, label in ((gated, "energy gate on"), (plain, "x only")):
        a1.plot(run.speed_rpm, run.cvt_ratio, label=label)
        a2.plot(run.speed_rpm, runup.running_envelope(run) * 1e3, label=label)
    s = np.linspace(sc.speed_start_rpm, sc.speed_end_rpm, 400)
    table = table_ratio(s, runup.controller_parameters(controller))
    a1.plot(s, table, "k--", lw=0.8, label="table (steady-state optimum)")
    a1.set_ylabel("CVT ratio [-]")
    a2.set_ylabel("envelope of x [mm]")
    a2.set_xlabel("servo speed [rpm]")
    a1.set_title(f"run-{args.direction} with the CVTController; {conv.label}", fontsize=10)
    a1.legend(loc="center left", fontsize=8)
    a2.legend(fontsize=8)
    runup.direction_cue(a1, gated)
    runup.direction_cue(a2, gated)
    fig.tight_layout()
    plots.save(fig, args.out / "example_runup.png", dpi=110)
    np.savetxt(args.out / "example_runup.csv",
               np.column_stack([gated.time, gated.speed_rpm, gated.x, gated.cvt_ratio,
                                plain.x, plain.cvt_ratio]),
               delimiter=",", header="time_s,speed_rpm,x_gated_m,ratio_gated,x_plain_m,"
               "ratio_plain", comments="")
    conventions.write_csv_sidecar(args.out / "example_runup.csv", conv, {
        "direction": args.direction, "duration_s": args.duration,
        "best_fixed": {"cvt_ratio": r_best, "peak_m_coupled_rig": peak_best},
        "peak_m": {"energy_gate_on": gated.peak_m, "x_only": plain.peak_m}})
    print(f"wrote {args.out}/example_runup.png and .csv")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
