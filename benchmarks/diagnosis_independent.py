"""Confusion of the sim-to-real gap diagnosis on a folder of datasets with truth files.

    python -m benchmarks.diagnosis_independent [--data benchmarks/data/independent_rig]
        [--truth DIR] [--extra CSV TRUTH.json ...] --out DIR [--workers 1] [--results FILE]

For every ``DATA.csv`` in --data with a truth file ``TRUTH/DATA.json`` (key
``expected_verdict``, and ``effects`` for a pair), runs ``python -m pyfmu_wrapper diagnose``
in a subprocess under ``/usr/bin/time -v`` (wall time and the CPU time of the whole process
tree, the dask workers included), one dataset after the other, and scores the verdict
(accepted_verdicts: the expected one -- a pair names both effects, in any order -- and `none`
where calibration hides the effect; docs/diagnosis.md, "Scoring"). The truth is read only to
score; ``--rescore`` scores earlier runs again against the current truth files. Writes
DIR/independent.json (every run) and DIR/independent.md; when every dataset ran, also
docs/results/diagnosis_independent.json and .png (the confusion matrix and the CPU time per
dataset). The emulator's matrix (benchmarks/diagnosis_confusion.py) is kept beside it.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

from benchmarks import results
from tests.independent_rig.identify import IDENTIFIABLE_OVER_NOISE

LABELS = ("none", "backlash", "belt_elasticity", "support_friction", "spring_nonlinearity",
          "ratio_offset", "compound", "unexplained")
DEFAULT_DATA = Path(__file__).resolve().parent / "data" / "independent_rig"


def _time_field(text: str, name: str) -> float:
    m = re.search(rf"{re.escape(name)}: ([0-9:.]+)", text)
    if not m:
        return float("nan")
    v = m.group(1)
    if ":" in v:                                  # h:mm:ss or m:ss
        parts = [float(p) for p in v.split(":")]
        return sum(p * 60 ** k for k, p in enumerate(reversed(parts)))
    return float(v)


#: an effect is identifiable when the calibrated nominal model (no effect, nominal parameters
#: fitted within their priors on the noiseless truth) misses it by at least this many noise
#: sigmas RMS (the threshold ``identify`` writes ``identifiable`` with). Below it, `none` is
#: as right as the effect.
IDENTIFIABLE_SIGMAS = IDENTIFIABLE_OVER_NOISE


def _verdict_key(v: dict) -> tuple[str, ...]:
    """A verdict as the sorted tuple of the effects it names; () for `none`, ("unexplained",)
    for `unexplained`."""
    if v["effect"] in ("none", "unexplained"):
        return () if v["effect"] == "none" else ("unexplained",)
    return tuple(sorted(v["effects"])) if v["effect"] == "compound" else (v["effect"],)


def accepted_verdicts(truth: dict) -> set[tuple[str, ...]]:
    """Verdicts scored right for a truth file. The expected verdict always; also `none` when
    the truth's effect is not identifiable after calibration (``identifiable`` false, written by
    ``python -m tests.independent_rig identify``), and for a pair the single effect whose
    partner alone is not identifiable. A truth without calibrated gaps accepts only the
    expected verdict."""
    expected = truth["expected_verdict"]
    effects = tuple(sorted(truth.get("effects", [])))
    if expected == "none":
        return {()}
    if expected == "unexplained":
        ok = {("unexplained",)}
    else:
        ok = {effects}
    if truth.get("identifiable") is False:
        ok.add(())
    each = truth.get("calibrated_gap_ln_each") or {}
    sigma = truth.get("noise", {}).get("sigma")
    if expected == "compound" and sigma and len(each) == 2:
        for e in effects:
            partner = next(x for x in effects if x != e)
            if each[partner] / sigma < IDENTIFIABLE_SIGMAS:
                ok.add((e,))
    return ok


def run_one(csv: Path, truth: dict, out: Path, workers: int) -> dict:
    """Diagnose one dataset in a subprocess; its verdict against the truth, times."""
    cmd = ["/usr/bin/time", "-v", sys.executable, "-m", "pyfmu_wrapper", "diagnose", str(csv),
           "--out", str(out), "--workers", str(workers), "--quiet", "--overwrite"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    err = proc.stderr
    row = {"name": csv.stem, "expected": truth["expected_verdict"],
           "expected_effects": sorted(truth.get("effects", [])),
           "wall_s": _time_field(err, "Elapsed (wall clock) time (h:mm:ss or m:ss)"),
           "cpu_s": _time_field(err, "User time (seconds)")
           + _time_field(err, "System time (seconds)"), "returncode": proc.returncode}
    if proc.returncode != 0:
        # the diagnosis's own last lines, before /usr/bin/time's report
        own = err.split("\tCommand being timed:")[0].strip().splitlines()
        row.update(verdict="error", correct=False, error=own[-3:])
        return row
    return score(row, json.loads((out / "diagnosis.json").read_text()), truth)


def score(row: dict, js: dict, truth: dict) -> dict:
    """row (name, expected, times) completed with the verdict of diagnosis.json ``js`` and
    whether it is right for ``truth`` (accepted_verdicts; the strict score beside it)."""
    row = {**row, "expected": truth["expected_verdict"],
           "expected_effects": sorted(truth.get("effects", []))}
    v = js["verdict"]
    ok = v["effect"] == row["expected"]
    if ok and v["effect"] == "compound":
        ok = sorted(v["effects"]) == row["expected_effects"]
    accepted = accepted_verdicts(truth)
    row.update(correct_strict=ok, accepted=[" + ".join(a) or "none" for a in sorted(accepted)])
    ok = _verdict_key(v) in accepted
    floor = js["noise_floor_rms_log"]
    row.update(verdict=v["effect"], effects=v["effects"], confidence=v["confidence"],
               correct=ok, noise_floor_rms_log=floor, gap_rms_log=js["gap"]["rms_log"],
               heldout_rms_log_after=v["heldout_rms_log_after"],
               after_over_floor=v["heldout_rms_log_after"] / floor,
               calibration=sorted(js["calibration"]),
               ranking=[c["effect"] for c in js["candidates"]][:4])
    return row


def _matrix(runs: list[dict]) -> dict:
    labels = LABELS + ("error",)
    m = {e: {lab: 0 for lab in labels} for e in dict.fromkeys(r["expected"] for r in runs)}
    for r in runs:
        m[r["expected"]][r["verdict"] if r["verdict"] in labels else "error"] += 1
    return m


def _plot(runs: list[dict], matrix: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    rows = list(matrix)
    cols = [c for c in LABELS + ("error",) if any(matrix[r][c] for r in rows) or c in rows]
    M = np.array([[matrix[r][c] for c in cols] for r in rows])
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(14, 5))
    a1.imshow(M, cmap="Blues")
    for i in range(len(rows)):
        for j in range(len(cols)):
            a1.text(j, i, str(M[i, j]), ha="center", va="center")
    a1.set_xticks(range(len(cols)), cols, rotation=40, ha="right")
    a1.set_yticks(range(len(rows)), rows)
    a1.set_xlabel("verdict")
    a1.set_ylabel("expected")
    n_ok = sum(r["correct"] for r in runs)
    a1.set_title(f"independent datasets: {n_ok}/{len(runs)} correct")
    names = [r["name"] for r in runs]
    a2.bar(range(len(runs)), [r["cpu_s"] for r in runs],
           color=["tab:green" if r["correct"] else "tab:red" for r in runs])
    a2.axhline(120, color="k", ls="--", label="CPU budget 120 s")
    a2.set_xticks(range(len(runs)), names, rotation=60, ha="right")
    a2.set_ylabel("CPU s (process tree)")
    a2.legend()
    a2.set_title("CPU time per dataset (green: correct verdict)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--truth", type=Path, default=None, help="default: DATA/truth")
    ap.add_argument("--extra", nargs=2, action="append", default=[], metavar=("CSV", "TRUTH"),
                    help="one more dataset and its truth file (repeatable)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--results", type=Path, default=None,
                    help="default docs/results/diagnosis_independent.json (+ .png)")
    ap.add_argument("--rescore", action="store_true",
                    help="do not diagnose: score the runs of OUT/independent.json again "
                         "(their OUT/<name>/diagnosis.json) against the current truth files")
    args = ap.parse_args(argv)
    truth_dir = args.truth or args.data / "truth"
    todo = [(c, truth_dir / f"{c.stem}.json") for c in sorted(args.data.glob("*.csv"))]
    todo = [(c, t) for c, t in todo if t.exists()]
    todo += [(Path(c), Path(t)) for c, t in args.extra]
    args.out.mkdir(parents=True, exist_ok=True)
    runs = []
    previous = {}
    if args.rescore:
        previous = {r["name"]: r for r in
                    json.loads((args.out / "independent.json").read_text())["runs"]}
    for csv, tf in todo:
        truth = json.loads(tf.read_text())
        if args.rescore:
            if csv.stem not in previous:
                continue
            row = previous[csv.stem]
            if row["returncode"] == 0:
                js = json.loads((args.out / csv.stem / "diagnosis.json").read_text())
                row = score(row, js, truth)
        else:
            row = run_one(csv, truth, args.out / csv.stem, args.workers)
        runs.append(row)
        print(f"{row['name']}: expected {row['expected']} {row['expected_effects']}, verdict "
              f"{row['verdict']} {row.get('effects', '')} "
              f"{'ok' if row['correct'] else 'WRONG'}; cpu {row['cpu_s']:.0f} s, wall "
              f"{row['wall_s']:.0f} s", flush=True)
        (args.out / "independent.json").write_text(json.dumps({"runs": runs}, indent=2))
    matrix = _matrix(runs)
    n_ok = sum(r["correct"] for r in runs)
    summary = {"runs": runs, "matrix": matrix, "correct": n_ok, "total": len(runs),
               "correct_share": n_ok / len(runs) if runs else 0.0,
               "cpu_s_max": max((r["cpu_s"] for r in runs), default=0.0),
               "wall_s_max": max((r["wall_s"] for r in runs), default=0.0)}
    (args.out / "independent.json").write_text(json.dumps(summary, indent=2))
    md = ["| dataset | expected | verdict | ok | after/floor | cpu s | wall s |",
          "|---|---|---|---|---|---|---|"]
    for r in runs:
        exp = r["expected"] + (f" ({', '.join(r['expected_effects'])})"
                               if r["expected"] == "compound" else "")
        ver = r["verdict"] + (f" ({', '.join(r.get('effects', []))})"
                              if r["verdict"] == "compound" else "")
        md.append(f"| {r['name']} | {exp} | {ver} | {'✓' if r['correct'] else '✗'} | "
                  f"{r.get('after_over_floor', float('nan')):.2f} | {r['cpu_s']:.0f} | "
                  f"{r['wall_s']:.0f} |")
    (args.out / "independent.md").write_text("\n".join(md) + "\n")
    print(f"correct: {n_ok}/{len(runs)}; wrote {args.out / 'independent.json'}")
    if runs and all(r["returncode"] == 0 for r in runs):
        path = results.write("diagnosis_independent", summary, path=args.results, argv=argv)
        _plot(runs, matrix, Path(path).with_suffix(".png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
