"""The CVTController's speed -> best-ratio table: its lookup and its regeneration.

``table_ratio`` is the lookup the FMU does with the table parameters (C ctl_table_ratio); the
table is regenerated from the envelope sweep by

    python -m build_tools.controller_table [--points 26] [--lo 150] [--hi 250] [--grid 41]

For each servo speed s [rpm] of the table, the steady-state main-mass amplitude of the coupled
rig (CoupledRig, paper parameters, dry friction on; pyfmu_wrapper.steady_state) is evaluated on
a grid of inertances I over the CVT's range (the envelope sweep of Fig 6, pyfmu_wrapper.frc),
and the grid minimum is refined by a bounded Brent search on the CVT ratio between its grid
neighbours. The ratios are written as the FMU parameters ``ratio_table_speed_NN`` [rpm] and
``ratio_table_ratio_NN`` [-] into the generated block of fmu_src/cvt_controller/variables.toml
(or variables.toml.wip), and the whole result (amplitudes included) into
fmu_src/cvt_controller/ratio_table.json.

This needs the built CoupledRig FMU and takes about 10 s; the default build never runs it
(the generated block is committed), so the build stays offline and fast.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from .tables import FMU_SRC

if TYPE_CHECKING:
    import numpy as np

MODEL_DIR = FMU_SRC / "cvt_controller"
TABLE_JSON = MODEL_DIR / "ratio_table.json"
MAX_POINTS = 32
JUMP_RATIO = 0.3            # a larger change between nodes is treated as a jump of the optimum
JUMP_HALF_WIDTH_RPM = 0.05
BEGIN = "# ---- BEGIN GENERATED RATIO TABLE (python -m build_tools.controller_table) ----"
END = "# ---- END GENERATED RATIO TABLE ----"


def compute(speeds_rpm: list[float], grid: int = 41, xatol: float = 1e-5,
            progress: bool = True) -> dict:
    """Best CVT ratio [-] (minimum steady-state main-mass amplitude [m]) at each speed [rpm].

    Returns {"speed_rpm", "cvt_ratio", "inertance_kg", "amplitude_m", "grid_inertance_kg",
    "grid_amplitude_m"} (lists)."""
    import numpy as np
    from pyfmu_wrapper.steady_state import inertance_of, steady_state
    from scipy.optimize import minimize_scalar

    from pyfmu_wrapper import fmus, frc

    p = fmus.info("CoupledRig").parameters()
    r_lo, r_hi = float(p["cvt_ratio_min"]), float(p["cvt_ratio_max"])
    I_grid = frc.inertance_grid(inertance_of(r_lo, p), inertance_of(r_hi, p), grid)
    r_grid = np.clip(frc.ratios_for_inertances(I_grid), r_lo, r_hi)
    inst = fmus.Instance("CoupledRig")
    it = speeds_rpm
    if progress:
        from tqdm import tqdm

        it = tqdm(speeds_rpm, desc="ratio table", unit="speed")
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
            if abs(rb - ra) > JUMP_RATIO and len(speeds) + 2 <= MAX_POINTS:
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


def toml_block(speeds_rpm: list[float], ratios: list[float]) -> str:
    """The generated parameters (``ratio_table_points`` and the node values) as TOML."""
    n = len(speeds_rpm)
    if not 2 <= n <= MAX_POINTS:
        raise ValueError(f"{n} table points: need 2..{MAX_POINTS}")
    out = [BEGIN, "",
           "[[variables]]", 'name = "ratio_table_points"', 'type = "Integer"',
           'causality = "parameter"', 'variability = "fixed"', f"start = {n}", "min = 2",
           f"max = {MAX_POINTS}",
           'description = "Number of used nodes of the speed -> ratio table (the first N of '
           'ratio_table_speed_NN / ratio_table_ratio_NN)"', ""]
    for i in range(MAX_POINTS):
        s = speeds_rpm[i] if i < n else speeds_rpm[-1] + (i - n + 1)
        r = ratios[i] if i < n else ratios[-1]
        out += ["[[variables]]", f'name = "ratio_table_speed_{i:02d}"', 'type = "Real"',
                'causality = "parameter"', 'variability = "fixed"', f"start = {s!r}",
                'unit = "rpm"', "min = 0.0",
                f'description = "Ratio table node {i}: servo speed (strictly increasing over '
                f'the used nodes)"', ""]
        out += ["[[variables]]", f'name = "ratio_table_ratio_{i:02d}"', 'type = "Real"',
                'causality = "parameter"', 'variability = "fixed"', f"start = {r!r}",
                'unit = "1"', "min = 0.0",
                f'description = "Ratio table node {i}: CVT ratio minimising the steady-state '
                f'main-mass amplitude at ratio_table_speed_{i:02d} (envelope sweep)"', ""]
    out.append(END)
    return "\n".join(out)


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


def table_file() -> Path:
    for name in ("variables.toml", "variables.toml.wip"):
        if (MODEL_DIR / name).exists():
            return MODEL_DIR / name
    raise FileNotFoundError(f"no variables.toml(.wip) in {MODEL_DIR}")


def write(result: dict, path: Path | None = None) -> Path:
    """Replace the generated block of the variables table and write ratio_table.json."""
    path = path or table_file()
    text = path.read_text()
    block = toml_block(result["speed_rpm"], result["cvt_ratio"])
    pattern = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise ValueError(f"{path}: no generated ratio-table block ({BEGIN!r} ... {END!r})")
    path.write_text(pattern.sub(lambda _: block, text))
    TABLE_JSON.write_text(json.dumps(result, indent=1) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m build_tools.controller_table",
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
    print(f"wrote {write(result)} and {TABLE_JSON}")
    for s, r, i, a in zip(result["speed_rpm"], result["cvt_ratio"], result["inertance_kg"],
                          result["amplitude_m"], strict=True):
        print(f"{s:7.2f} rpm  r = {r:.5f}  I = {i:6.3f} kg  amplitude {a * 1e3:.3f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
