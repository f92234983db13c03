"""`linearise`: check paper eq 1, omega_TMD(I) = sqrt(k/(m+I)), on the compiled TMDCVT FMU.

``python -m pyfmu_wrapper linearise --json`` prints {"rows": [...], "max_rel_error": ...};
``--plot FILE.png`` draws omega_TMD versus I and writes FILE.csv / FILE.json beside it.
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import asdict
from pathlib import Path

from .common import add_overwrite


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("linearise", help="python-control check of omega_TMD(I) (eq 1) on the "
                                         "linearised TMDCVT FMU")
    p.add_argument("--n-ratios", type=int, default=50,
                   help="number of CVT ratios over [cvt_ratio_min, cvt_ratio_max] (>= 2)")
    p.add_argument("--method", choices=("directional", "finite_difference"),
                   default="directional", help="how the FMU is linearised")
    p.add_argument("--damping-model", type=int, choices=(0, 1), default=0,
                   help="0 = fitted c_const + c_I I, 1 = detailed c_m + (c_1 + r^2 c_2)/d_p^2")
    p.add_argument("--cvt-ratio-max", type=float, default=None,
                   help="override the FMU's cvt_ratio_max (2.48: the paper's Fig 7 range; "
                        "default: the FMU's, 1.893)")
    p.add_argument("--json", action="store_true",
                   help="print the result as one JSON object (default: one summary line)")
    p.add_argument("--plot", type=Path, default=None,
                   help="PNG file for omega_TMD vs I; numbers go to .csv/.json beside it "
                        "(missing folders are created inside the current folder only; "
                        "default: no plot)")
    add_overwrite(p)
    p.set_defaults(func=run)


def result(rows: list) -> dict:
    """The JSON object of the CLI: the five columns per row and the largest error."""
    return {"rows": [r.json_row() for r in rows],
            "max_rel_error": max(r.rel_error for r in rows)}


def run(args: argparse.Namespace) -> int:
    from .. import outputs
    from ..analysis import linearise

    if not 2 <= args.n_ratios <= 10_000:
        raise ValueError(f"--n-ratios {args.n_ratios}: must be 2 .. 10000")
    if args.plot is not None:
        if args.plot.suffix.lower() != ".png":
            raise ValueError(f"--plot {args.plot}: the plot file must end in .png")
        outputs.check_out_file(args.plot, args.overwrite, "--plot", (".csv", ".json"))
    params: dict[str, float] = {"damping_model": args.damping_model}
    if args.cvt_ratio_max is not None:
        params["cvt_ratio_max"] = args.cvt_ratio_max
    rows = linearise.tmd_frequency_check(args.n_ratios, params, method=args.method)
    out = result(rows)
    if args.plot is not None:
        with outputs.staged_files(args.plot, args.overwrite, "--plot",
                                  (".csv", ".json")) as staged:
            plot(staged, rows, linearise.tmd_parameters(params))
    if args.json:
        print(outputs.json_text(out))
    else:
        print(f"{len(rows)} ratios, method {args.method}, damping_model {args.damping_model}: "
              f"max |omega_fmu - omega_formula|/omega_formula = {out['max_rel_error']:.3g}, "
              f"max zeta rel. error = {max(r.zeta_rel_error for r in rows):.3g}")
    return 0


def plot(path: Path, rows: list, params: dict[str, float]) -> None:
    """omega_TMD [rad/s] versus I [kg]: eq 1 as a curve, the FMU's values as points, the
    paper's six settings and the main oscillator's omega_n = sqrt(7K/M) marked. Writes
    ``path`` (PNG) and the numbers as ``path.with_suffix('.csv'/'.json')``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .. import fmus
    from ..outputs import json_text

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"--plot {path}: the plot file must end in .png")
    if not path.parent.is_dir():
        raise ValueError(f"--plot {path}: folder {path.parent} does not exist")
    ms = fmus.info("MainStructure").parameters()
    omega_n = math.sqrt(7.0 * ms["main_stiffness"] / ms["main_mass"])
    k, m = params["tmd_stiffness"], params["tmd_mass"]
    I_fmu = np.array([r.inertance_kg for r in rows])
    w_fmu = np.array([r.omega_fmu_rad_s for r in rows])
    I_curve = np.linspace(I_fmu.min(), I_fmu.max(), 400)

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(I_curve, np.sqrt(k / (m + I_curve)), "-", color="C0",
            label=r"eq 1: $\sqrt{k/(m+I)}$")
    ax.plot(I_fmu, w_fmu, "o", ms=4, mfc="none", color="C1",
            label="FMU (control.damp of the linearised TMDCVT)")
    for j, I in enumerate(fmus.PAPER_INERTANCES_KG):
        ax.axvline(I, color="0.7", lw=0.8, ls=":")
        ax.plot([I], [math.sqrt(k / (m + I))], "s", color="C2", ms=6,
                label="paper's six settings (eq 1)" if j == 0 else None)
    ax.axhline(omega_n, color="C3", ls="--",
               label=rf"main oscillator $\omega_n=\sqrt{{7K/M}}$ = {omega_n:.2f} rad/s")
    ax.set_xlabel("inertance I [kg]")
    ax.set_ylabel(r"$\omega_{TMD}$ [rad/s]")
    ax.set_title(f"TMD natural frequency over the CVT range "
                 f"(max rel. error {max(r.rel_error for r in rows):.1e})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

    with path.with_suffix(".csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(asdict(rows[0])))
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))
    doc = result(rows)
    doc["omega_n_main_rad_s"] = omega_n
    doc["paper_inertances_kg"] = list(fmus.PAPER_INERTANCES_KG)
    doc["tmd_stiffness_N_m"], doc["tmd_mass_kg"] = k, m
    path.with_suffix(".json").write_text(json_text(doc, indent=2))
