"""CPU cost of one period map of CoupledRig with and without the FMU's variational
equations, and of a forward-difference flow, measured in the same run.

    python -m benchmarks.period_map_cost [--repeats 40] [--quick] [--results FILE]

At I = 7.2 kg (friction on, paper parameters) and speeds 150, 200, 250 rpm, from a state a
few periods into the transient (near the orbit), it measures CPU seconds
(``time.process_time``) per

- ``map``: one period map P(z) (reset, parameters, states, init, one doStep, read states);
- ``flow_variational``: ``FmuPeriodMap.flow(z)``: the same period with solver_sensitivities
  (monodromy and d/d speed_rpm);
- ``flow_fd``: ``PeriodMap.flow(z)`` by forward differences (n + 2 = 6 period maps);

interleaved round-robin so that load changes on the machine hit all three alike, and the
ratios against ``map``. It also splits one plain map into its fmpy calls (reset,
setupExperiment, setReal of parameters and states, enter/exit initialization, doStep,
getReal), reports the internal solver's steps per period and the accuracy of both flows:
the largest error of the monodromy (entries scaled by the states' magnitudes) and of
dP/ds against central differences of the map at solver_rtol 1e-12. Numbers:
docs/results/period_map_cost.json (benchmarks/results.py), plot period_map_cost.png.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks import results
from pyfmu_wrapper import fmus
from pyfmu_wrapper.analysis.period_map import (
    FmuPeriodMap,
    PeriodMap,
    central_monodromy,
    central_parameter,
    near_orbit,
    state_names,
)
from pyfmu_wrapper.relations import ratio_for_inertance

INERTANCE_KG = 7.2
SPEEDS = (150.0, 200.0, 250.0)
KINDS = ("map", "flow_variational", "flow_fd")


def solver_steps(ident: str, speed: float, fixed: dict, z: np.ndarray,
                 sensitivities: bool) -> str:
    """The FMU's logSolver line of one period (steps and rejected steps)."""
    with fmus.Instance(ident, logging_on=True) as inst:
        pm = FmuPeriodMap(inst, speed, {**fixed, "solver_sensitivities": sensitivities},
                          state_names(ident))
        pm(z)
        lines = [m[2] for m in inst.messages if m[1] == "logSolver"]
    return lines[-1].split(": ", 1)[-1] if lines else "?"


def flow_errors(ident: str, speed: float, fixed: dict, z: np.ndarray,
                flows: dict) -> dict[str, float]:
    """Relative errors of the flows against central differences at solver_rtol 1e-12."""
    with fmus.Instance(ident) as inst:
        ref = FmuPeriodMap(inst, speed, {**fixed, "solver_rtol": 1e-12}, state_names(ident))
        nom = np.maximum(np.abs(z), 1e-6)
        phi = central_monodromy(ref, z, nom)
        dps = central_parameter(ref, z, "speed_rpm")
    w = nom[None, :] / nom[:, None]
    out = {}
    for kind, flow in flows.items():
        out[f"{kind}_monodromy_error"] = float(np.max(np.abs((flow.monodromy - phi) * w)) /
                                               np.max(np.abs(phi * w)))
        out[f"{kind}_d_speed_error"] = float(np.max(np.abs(flow.d_parameter - dps) / nom) /
                                             np.max(np.abs(dps) / nom))
    return out


def call_split(pm: FmuPeriodMap, z: np.ndarray, repeats: int) -> dict[str, float]:
    """CPU microseconds per fmpy call of one plain period map."""
    fmu = pm.instance.fmu
    real = pm._groups["Real"]
    calls = {
        "reset": fmu.reset,
        "setupExperiment": lambda: fmu.setupExperiment(startTime=0.0),
        "setReal_parameters": lambda: fmu.setReal(real[0], real[1]),
        "setReal_states": lambda: fmu.setReal(pm._state_vrs, [float(v) for v in z]),
        "enter_exit_initialization": lambda: (fmu.enterInitializationMode(),
                                              fmu.exitInitializationMode()),
        "doStep": lambda: fmu.doStep(0.0, pm.T),
        "getReal_states": lambda: fmu.getReal(pm._state_vrs),
    }
    out = {name: 0.0 for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            t0 = time.process_time()
            call()
            out[name] += time.process_time() - t0
    return {name: 1e6 * v / repeats for name, v in out.items()}


def plot(numbers: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.25
    x = np.arange(len(numbers["speeds"]))
    for k, kind in enumerate(KINDS):
        ms = [numbers["points"][i][f"{kind}_ms"] for i in range(len(x))]
        ax.bar(x + (k - 1) * width, ms, width, label=kind)
    ax.set_xticks(x, [f"{s:g} rpm" for s in numbers["speeds"]])
    ax.set_ylabel("CPU ms per evaluation")
    ax.set_title(f"CoupledRig period map, I = {INERTANCE_KG} kg, solver_rtol 1e-8")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=40, help="rounds per speed")
    ap.add_argument("--quick", action="store_true", help="smoke size (3 rounds)")
    ap.add_argument("--results", type=Path, default=None,
                    help="where to write the numbers (default docs/results/"
                         "period_map_cost.json)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats = {args.repeats} must be >= 1")
    repeats = 3 if args.quick else args.repeats
    ident = "CoupledRig"
    ratio = ratio_for_inertance(INERTANCE_KG)
    fixed = {"cvt_ratio": ratio}
    points = []
    split = {}
    for speed in SPEEDS:
        with fmus.Instance(ident) as inst:
            pm = FmuPeriodMap(inst, speed, fixed, state_names(ident))
            z = near_orbit(pm, 5)
            runs = {"map": pm.__call__, "flow_variational": pm.flow,
                    "flow_fd": lambda z, pm=pm: PeriodMap.flow(pm, z)}
            cpu = {k: 0.0 for k in KINDS}
            for _ in range(repeats):
                for kind, run in runs.items():
                    t0 = time.process_time()
                    run(z)
                    cpu[kind] += time.process_time() - t0
            if speed == SPEEDS[1]:
                split = call_split(pm, z, repeats)
            errors = flow_errors(ident, speed, fixed, z,
                                 {"flow_variational": pm.flow(z),
                                  "flow_fd": PeriodMap.flow(pm, z)})
        ms = {f"{k}_ms": 1e3 * cpu[k] / repeats for k in KINDS}
        point = {"speed_rpm": speed, **ms,
                 "flow_variational_over_map": cpu["flow_variational"] / cpu["map"],
                 "flow_fd_over_map": cpu["flow_fd"] / cpu["map"],
                 "flow_fd_over_flow_variational": cpu["flow_fd"] / cpu["flow_variational"],
                 "solver_steps_map": solver_steps(ident, speed, fixed, z, False),
                 "solver_steps_variational": solver_steps(ident, speed, fixed, z, True),
                 **errors}
        points.append(point)
        print(f"{speed:5.0f} rpm: map {ms['map_ms']:.3f} ms, variational flow "
              f"{ms['flow_variational_ms']:.3f} ms (x{point['flow_variational_over_map']:.2f}), "
              f"FD flow {ms['flow_fd_ms']:.3f} ms (x{point['flow_fd_over_map']:.2f}); "
              f"FD / variational {point['flow_fd_over_flow_variational']:.2f}; solver "
              f"{point['solver_steps_map']}; monodromy error variational "
              f"{errors['flow_variational_monodromy_error']:.1e}, FD "
              f"{errors['flow_fd_monodromy_error']:.1e}; d/ds error variational "
              f"{errors['flow_variational_d_speed_error']:.1e}, FD "
              f"{errors['flow_fd_d_speed_error']:.1e}")
    total = sum(split.values())
    print(f"one plain map at {SPEEDS[1]:g} rpm, CPU us per call: " +
          ", ".join(f"{k} {v:.1f}" for k, v in split.items()) + f" (sum {total:.1f})")
    numbers = {"model": ident, "inertance_kg": INERTANCE_KG, "cvt_ratio": ratio,
               "solver_rtol": fmus.info(ident).start("solver_rtol"), "repeats": repeats,
               "cpu_clock": "time.process_time", "speeds": list(SPEEDS), "points": points,
               "map_call_split_us": split,
               "map_python_overhead_us": total - split.get("doStep", 0.0)}
    path = results.write("period_map_cost", numbers, quick=args.quick, path=args.results)
    plot(numbers, path.with_suffix(".png"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
