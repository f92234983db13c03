"""Confusion matrix of the sim-to-real gap diagnosis on withheld-effect data.

    python -m benchmarks.diagnosis_confusion --out DIR [--quick] [--workers 2] [--results FILE]

For every library effect x 3 magnitudes x 2 seeds, plus `none` (2 seeds) and one effect outside
the library (main spring stiffness +2 % and +5 %, expected verdict `unexplained`, 2 seeds), the
independent emulator (tests/reference/rig_emulator.py) makes a paper-shaped dataset with the
effect injected at a magnitude the diagnosis is not told; the diagnosis runs on it. Scoring
as for the independent datasets: the expected verdict is right, and `none` too where the
effect is not identifiable -- where the emulator's own nominal-only rig, recalibrated within
the diagnosis's prior boxes, comes within 1.118 noise sigmas RMS of the noiseless truth
(tests/reference/emulator_identify.py; cached per case as DIR/CASE.identify.json, made with
the dataset). The strict score (the expected verdict only) is kept beside it. Writes
DIR/confusion.json (every run + the matrix) and DIR/confusion.md, and the summary to
docs/results/diagnosis_confusion.json (benchmarks/results.py; a partial run -- --quick,
--effects, --seeds or --skip-done -- to diagnosis_confusion.quick.json); prints the share of
right verdicts and whether, for the right ones, the held-out residual after is <= 1.5x the
noise floor. Bar: >= 90 % correct. --quick: one seed, the middle magnitude only. --make-only
then --reuse splits making the datasets (emulator) from diagnosing them; --effects runs a
subset; --merge combines the confusion.json of split runs into one matrix.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

from benchmarks import results
from pyfmu_wrapper import dask_cluster
from pyfmu_wrapper.apps.diagnosis import data, report
from pyfmu_wrapper.progress import progress
from tests.reference import emulator_identify
from tests.reference import rig_emulator as em

# injected magnitudes (emulator units: m, rad/s, N, -, -, -); none lie on the fit grids
MAGNITUDES = {
    "backlash": (0.5e-3, 1.0e-3, 1.6e-3),
    "belt_elasticity": (140.0, 90.0, 65.0),
    "support_friction": (2.5, 6.0, 12.0),
    "spring_nonlinearity": (0.0004, 0.0007, 0.0012),
    "ratio_offset": (-0.04, 0.02, 0.045),
}
#: the effect outside the library and its magnitudes: +2 % of the main springs is within what
#: the calibration of K (box 1.5 %) and M (1 %) absorbs, +5 % is not
OUTSIDE = ("main_stiffness_error", (0.02, 0.05))
LABELS = ("none", "backlash", "belt_elasticity", "support_friction", "spring_nonlinearity",
          "ratio_offset", "compound", "unexplained")


def cases(quick: bool, seeds: tuple[int, ...] | None = None
          ) -> list[tuple[str, float, int, str]]:
    if seeds is None:
        seeds = (101,) if quick else (101, 202)
    out = []
    for eff, mags in MAGNITUDES.items():
        for mag in (mags[1:2] if quick else mags):
            out += [(eff, mag, s, eff) for s in seeds]
    out += [("none", 0.0, s, "none") for s in seeds]
    for mag in (OUTSIDE[1][:1] if quick else OUTSIDE[1]):
        out += [(OUTSIDE[0], mag, s, "unexplained") for s in seeds]
    return out


def _summarize(runs: list[dict], failed: list[dict], out: Path, seconds: float,
               args: argparse.Namespace, argv: list[str] | None) -> None:
    matrix = {e: {lab: 0 for lab in LABELS} for e in dict.fromkeys(r["expected"] for r in runs)}
    for r in runs:
        matrix[r["expected"]][r["verdict"]] += 1
    n_ok = sum(r["correct"] for r in runs)
    n_strict = sum(r["correct_strict"] for r in runs)
    ok_floor = sum(r["correct"] and r["after_within_1p5_floor"] for r in runs)
    summary = {"runs": runs, "emulator_failed": failed, "matrix": matrix, "correct": n_ok,
               "correct_strict": n_strict, "total": len(runs),
               "correct_share": n_ok / len(runs),
               "correct_with_after_within_1p5_floor": ok_floor,
               "seconds": seconds}
    (out / "confusion.json").write_text(json.dumps(summary, indent=2))
    md = ["# Diagnosis confusion matrix (withheld-effect emulator data)", "",
          f"{n_ok}/{len(runs)} right verdicts ({n_ok / len(runs):.0%}; strictly, the expected "
          f"verdict only: {n_strict}); of the right ones "
          f"{ok_floor} have held-out residual <= 1.5x the noise floor. Bar: >= 90 %. "
          f"Datasets the emulator failed to make (not scored): {failed or 'none'}.", "",
          "| expected \\ verdict | " + " | ".join(LABELS) + " |",
          "|---" * (len(LABELS) + 1) + "|"]
    for e, row in matrix.items():
        md.append(f"| {e} | " + " | ".join(str(row[lab]) for lab in LABELS) + " |")
    md += ["", "| injected | magnitude | seed | accepted | verdict | ok | calibrated gap / sigma "
           "| gap | after | floor | ranking |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        md.append(f"| {r['injected']} | {r['magnitude']:g} | {r['seed']} | "
                  f"{', '.join(r['accepted'])} | {r['verdict']} | "
                  f"{'yes' if r['correct'] else 'no'} | {r['calibrated_gap_over_noise']:.2f} | "
                  f"{r['gap_rms_log']:.4f} | {r['heldout_rms_log_after']:.4f} | "
                  f"{r['noise_floor_rms_log']:.4f} | {', '.join(r['ranking'][:3])} |")
    (out / "confusion.md").write_text("\n".join(md) + "\n")
    print(f"right verdicts: {n_ok}/{len(runs)} = {n_ok / len(runs):.0%} (bar 90 %: "
          f"{'met' if n_ok / len(runs) >= 0.9 else 'NOT met'}; strictly {n_strict}); right "
          f"with after <= 1.5x "
          f"floor: {ok_floor}/{n_ok}; total {seconds:.0f} s")
    print(f"wrote {out / 'confusion.json'} and {out / 'confusion.md'}")
    partial = bool(args.quick or args.effects or args.seeds is not None or args.skip_done)
    results.write("diagnosis_confusion", summary, quick=partial, path=args.results,
                  argv=argv)


def _dataset(args: argparse.Namespace, eff: str, mag: float, seed: int) -> Path | None:
    """The emulator CSV of one case (made, or reused with --reuse), with its calibrated
    identifiability beside it (CASE.identify.json); None if it has nan."""
    csv = args.out / f"{eff}_{mag:g}_{seed}.csv"
    bad = csv.with_suffix(".failed.csv")
    ident = csv.with_suffix(".identify.json")
    if args.reuse and bad.exists():
        return None
    rows = None
    if not (args.reuse and csv.exists()):
        rows = em.make_dataset(eff, mag, seed)
        em.write_csv(rows, str(csv))
        if not all(math.isfinite(r["amplitude_m"]) for r in rows):
            csv.rename(bad)           # the emulator's shooting diverged: reported, not scored
            return None
    if not (args.reuse and ident.exists()):
        got = (emulator_identify.identify(eff, mag, seed) if rows is None
               else emulator_identify.identify_rows(rows))
        part = ident.with_suffix(".part")   # whole or absent, never half-written
        part.write_text(json.dumps({**asdict(got), "gap_over_noise": got.gap_over_noise},
                                   indent=2))
        part.replace(ident)
    return csv


def accepted_verdicts(expected: str, identification: dict) -> list[str]:
    """The verdicts scored right: the expected one, and `none` where the injected effect
    is not identifiable (a recalibrated nominal rig explains it)."""
    if expected == "none" or identification["identifiable"]:
        return [expected]
    return [expected, "none"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reuse", action="store_true",
                    help="reuse emulator CSVs already in --out (made by the same emulator "
                         "version; e.g. pre-generated with --make-only)")
    ap.add_argument("--make-only", action="store_true",
                    help="only make the emulator datasets into --out, no diagnosis")
    ap.add_argument("--effects", nargs="+", default=None,
                    help="only these injected effects (names as in the cases; default all)")
    ap.add_argument("--merge", type=Path, nargs="+", default=None,
                    help="no runs: merge these confusion.json files into --out")
    ap.add_argument("--skip-done", type=Path, nargs="+", default=None,
                    help="skip the cases already in these confusion.json files")
    ap.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="emulator seeds (default: 101 with --quick, else 101 202)")
    ap.add_argument("--results", type=Path, default=None,
                    help="where to write the summary (default "
                         "docs/results/diagnosis_confusion.json)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.merge:
        parts = [json.loads(p.read_text()) for p in args.merge]
        _summarize([r for p in parts for r in p["runs"]],
                   [f for p in parts for f in p.get("emulator_failed", [])], args.out,
                   sum(p.get("seconds", 0.0) for p in parts), args, argv)
        return 0
    seeds = None if args.seeds is None else tuple(args.seeds)
    done = set()
    for p in args.skip_done or ():
        done |= {(r["injected"], r["magnitude"], r["seed"])
                 for r in json.loads(p.read_text())["runs"]}
    todo = [c for c in cases(args.quick, seeds)
            if (args.effects is None or c[0] in args.effects) and c[:3] not in done]
    if args.make_only:
        for eff, mag, seed, _ in progress(todo, desc="emulated datasets"):
            _dataset(args, eff, mag, seed)
        return 0
    client, cluster = dask_cluster.start(args.workers)
    runs: list[dict] = []
    failed: list[dict] = []
    t_all = time.perf_counter()
    try:
        for eff, mag, seed, expected in progress(todo, desc="diagnosed datasets"):
            csv = _dataset(args, eff, mag, seed)
            if csv is None:
                failed.append({"injected": eff, "magnitude": mag, "seed": seed})
                continue
            ident = json.loads(csv.with_suffix(".identify.json").read_text())
            accepted = accepted_verdicts(expected, ident)
            t0 = time.perf_counter()
            res = report.diagnose(data.read_dataset(csv), client)
            js = report.to_json(res)
            v = js["verdict"]
            runs.append({"injected": eff, "magnitude": mag, "seed": seed,
                         "expected": expected, "accepted": accepted, "verdict": v["effect"],
                         "correct": v["effect"] in accepted,
                         "correct_strict": v["effect"] == expected,
                         "calibrated_gap_ln": ident["gap_ln"],
                         "calibrated_gap_over_noise": ident["gap_over_noise"],
                         "identifiable": ident["identifiable"],
                         "noise_floor_rms_log": js["noise_floor_rms_log"],
                         "gap_rms_log": js["gap"]["rms_log"],
                         "heldout_rms_log_after": v["heldout_rms_log_after"],
                         "after_within_1p5_floor": v["heldout_rms_log_after"]
                         <= 1.5 * js["noise_floor_rms_log"],
                         "ranking": [c["effect"] for c in js["candidates"]],
                         "seconds": time.perf_counter() - t0})
            (args.out / "confusion.json").write_text(json.dumps({"runs": runs,
                                                                 "emulator_failed": failed},
                                                                indent=2))
    finally:
        dask_cluster.stop(client, cluster)
    if runs:
        _summarize(runs, failed, args.out, time.perf_counter() - t_all, args, argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
