"""The CVTController's speed -> best-ratio table: its lookup and its regeneration.

``table_ratio`` is the lookup the FMU does with the table parameters (C ctl_table_ratio); the
table is regenerated from the envelope sweep by

    python -m pyfmu_wrapper.apps.controller_table [--points 26] [--lo 150] [--hi 250] [--grid 41]

For each servo speed s [rpm] of the table, the steady-state main-mass amplitude of the coupled
rig (CoupledRig, paper parameters, dry friction on; pyfmu_wrapper.analysis.steady_state) is
evaluated on a grid of inertances I over the CVT's range (the envelope sweep of Fig 6,
pyfmu_wrapper.analysis.frc),
and the grid minimum is refined by a bounded Brent search on the CVT ratio between its grid
neighbours. The whole result (nodes, amplitudes, grids) is written to
fmu_src/cvt_controller/ratio_table.json, the one place its numbers are stored: the
CVTController's variables.toml names the file (``start_data``), and the build turns
``speed_rpm`` and ``cvt_ratio`` into the start values of the array parameters
``ratio_table_speed_NN`` [rpm] and ``ratio_table_ratio_NN`` [-] and their count into
``ratio_table_points`` (build_tools/tables.py).

This needs the built CoupledRig FMU and takes about 10 s; the default build never runs it
(ratio_table.json is committed), so the build stays offline and fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from ..fmus import build_tools
from ..progress import progress as show_progress

if TYPE_CHECKING:
    import numpy as np

tables = build_tools("tables")
MODEL_DIR = tables.FMU_SRC / "cvt_controller"
TABLE_JSON = MODEL_DIR / "ratio_table.json"
JUMP_RATIO = 0.3            # a larger change between nodes is treated as a jump of the optimum
JUMP_HALF_WIDTH_RPM = 0.05


def max_points() -> int:
    """Nodes the CVTController holds: the size of its ratio_table_speed array."""
    return sum(v.array == "ratio_table_speed" for v in tables.load(MODEL_DIR).variables)


def compute(speeds_rpm: list[float], grid: int = 41, xatol: float = 1e-5,
            progress: bool | None = None) -> dict:
    """Best CVT ratio [-] (minimum steady-state main-mass amplitude [m]) at each speed [rpm].

    Returns {"speed_rpm", "cvt_ratio", "inertance_kg", "amplitude_m", "grid_inertance_kg",
    "grid_amplitude_m"} (lists)."""
    import numpy as np
    from scipy.optimize import minimize_scalar

    from .. import fmus
    from ..analysis import frc
    from ..analysis.steady_state import steady_state
    from ..relations import inertance_of

    p = fmus.info("CoupledRig").parameters()
    r_lo, r_hi = float(p["cvt_ratio_min"]), float(p["cvt_ratio_max"])
    I_grid = frc.inertance_grid(inertance_of(r_lo, p), inertance_of(r_hi, p), grid)
    r_grid = np.clip(frc.ratios_for_inertances(I_grid), r_lo, r_hi)
    n_max = max_points()
    inst = fmus.Instance("CoupledRig")
    it = show_progress(speeds_rpm, desc="controller ratio table", unit="speed",
                       enabled=progress)
    try:
        def amp(s: float, r: float) -> float:
            return steady_state(float(s), float(r), instance=inst).amplitude_m

        A = np.array([[amp(s, r) for s in speeds_rpm] for r in r_grid])  # (grid, speeds)
        env, I_best = frc.envelope(A, I_grid)
        ratios, amps = [], []
        for j, s in enumerate(it):
            k = int(np.argmin(A[:, j]))
            lo, hi = r_grid[max(k - 1, 0)], r_grid[min(k + 1, grid - 1)]
            res = minimize_scalar(lambda r, s=s: amp(s, r), bounds=(lo, hi), method="bounded",
                                  options={"xatol": xatol})
            r_best, a_best = (float(res.x), float(res.fun)) if res.fun <= env[j] else \
                (float(r_grid[k]), float(env[j]))
            ratios.append(r_best)
            amps.append(a_best)
        speeds = [float(s) for s in speeds_rpm]
        # A jump of the optimum between two nodes (the best I switches from one end of the
        # range to the other, near 192 rpm): locate the speed where the two branches give
        # the same amplitude (bisection) and put a node pair 2 * JUMP_HALF_WIDTH_RPM apart
        # there, so that interpolation never sweeps through the detuned ratios in between.
        j = 0
        while j < len(speeds) - 1:
            ra, rb = ratios[j], ratios[j + 1]
            if abs(rb - ra) > JUMP_RATIO and len(speeds) + 2 <= n_max:
                sa, sb = speeds[j], speeds[j + 1]
                fa = amp(sa, ra) - amp(sa, rb)
                for _ in range(40):
                    sm = 0.5 * (sa + sb)
                    fm = amp(sm, ra) - amp(sm, rb)
                    if (fm > 0) == (fa > 0):
                        sa, fa = sm, fm
                    else:
                        sb = sm
                sc = 0.5 * (sa + sb)
                new = [(sc - JUMP_HALF_WIDTH_RPM, ra), (sc + JUMP_HALF_WIDTH_RPM, rb)]
                for k, (s_new, r_new) in enumerate(new):
                    speeds.insert(j + 1 + k, s_new)
                    ratios.insert(j + 1 + k, r_new)
                    amps.insert(j + 1 + k, amp(s_new, r_new))
                j += 3
            else:
                j += 1
    finally:
        inst.free()
    return {"speed_rpm": speeds, "cvt_ratio": ratios,
            "inertance_kg": [float(inertance_of(r, p)) for r in ratios], "amplitude_m": amps,
            "grid_inertance_kg": [float(i) for i in I_grid],
            "grid_amplitude_m": A.tolist()}


def write(result: dict, path: Path = TABLE_JSON) -> Path:
    """Write the sweep result to ratio_table.json (read by the build, see tables.py)."""
    n, n_max = len(result["speed_rpm"]), max_points()
    if not 2 <= n <= n_max or len(result["cvt_ratio"]) != n:
        raise ValueError(f"{n} table points: need 2..{n_max} speeds and as many ratios")
    path.write_text(json.dumps(result, indent=1) + "\n")
    return path


def table_ratio(speed_rpm: float | np.ndarray, parameters: Mapping[str, float]) -> np.ndarray:
    """Ratio [-] of the table at servo speed(s) [rpm]: linear between the first
    ``ratio_table_points`` nodes ``ratio_table_speed_NN`` / ``ratio_table_ratio_NN`` of the
    CVTController ``parameters``, constant outside them.

    The FMU looks its table up the same way (ctl_table_ratio, same result up to rounding) but
    only at its own speed estimate, behind the jump guard; it has no input or parameter to
    evaluate the table at a chosen speed, so this is the reference for the callers that need
    one (the run-up's starting ratio, plots of the table)."""
    import numpy as np

    n = int(parameters["ratio_table_points"])
    s = np.array([parameters[f"ratio_table_speed_{i:02d}"] for i in range(n)], dtype=float)
    r = np.array([parameters[f"ratio_table_ratio_{i:02d}"] for i in range(n)], dtype=float)
    return np.interp(speed_rpm, s, r)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pyfmu_wrapper.apps.controller_table",
                                 description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=26, help="table nodes (default 26)")
    ap.add_argument("--lo", type=float, default=150.0, help="first speed [rpm]")
    ap.add_argument("--hi", type=float, default=250.0, help="last speed [rpm]")
    ap.add_argument("--grid", type=int, default=41, help="inertance grid of the envelope")
    args = ap.parse_args(argv)
    import numpy as np

    speeds = [float(s) for s in np.linspace(args.lo, args.hi, args.points)]
    result = compute(speeds, args.grid)
    print(f"wrote {write(result)}")
    for s, r, i, a in zip(result["speed_rpm"], result["cvt_ratio"], result["inertance_kg"],
                          result["amplitude_m"], strict=True):
        print(f"{s:7.2f} rpm  r = {r:.5f}  I = {i:6.3f} kg  amplitude {a * 1e3:.3f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
