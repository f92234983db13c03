"""Command line: python -m tests.independent_rig {make,sample,summary,identify} ..."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .generate import make, sample
from .identify import identify, plot_identifiability
from .summary import write_summary


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.independent_rig",
                                 description="Independent rig emulator: synthetic FRC datasets "
                                             "with known unmodelled effects.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    mk = sub.add_parser("make", help="draw and simulate N datasets (CSV + truth/NAME.json)")
    mk.add_argument("--out", type=Path, required=True)
    mk.add_argument("--n", type=int, default=45)
    mk.add_argument("--seed", type=int, default=1)
    mk.add_argument("--skip-done", action="store_true", help="keep datasets already written")
    mk.add_argument("--shard", default="0/1",
                    help="i/k: generate only datasets whose index %% k == i (parallel runs)")
    sm = sub.add_parser("sample", help="the new-user sample (ratio offset +0.035, sigma 2 %%)")
    sm.add_argument("--out", type=Path, required=True)
    sm.add_argument("--seed", type=int, default=2026)
    su = sub.add_parser("summary", help="summary.json + summary.png of a generated folder")
    su.add_argument("--out", type=Path, required=True)
    ide = sub.add_parser("identify", help="calibrated gap per dataset (nominal rig fitted within "
                                          "the priors), written into truth/NAME.json")
    ide.add_argument("--out", type=Path, required=True)
    ide.add_argument("--n", type=int, default=45)
    ide.add_argument("--seed", type=int, default=1)
    ide.add_argument("--shard", default="0/1", help="i/k: every k-th dataset from the i-th")
    ide.add_argument("--skip-done", action="store_true", help="keep calibrations already written")
    ide.add_argument("--names", nargs="*", help="only these datasets")
    a = ap.parse_args(argv)
    if a.cmd == "summary":
        doc = write_summary(a.out)
        print(json.dumps({k: doc[k] for k in ("datasets", "by_verdict",
                                              "effect_datasets_below_2_sigma")}))
        return 0
    if a.cmd in ("make", "identify"):
        if a.n < 1:
            ap.error("--n: must be at least 1")
        try:
            i, k = (int(v) for v in a.shard.split("/"))
            if not 0 <= i < k:
                raise ValueError
        except ValueError:
            ap.error(f"--shard: expected i/k with 0 <= i < k, got {a.shard!r}")
        if a.cmd == "identify":
            res = identify(a.out, a.n, a.seed, (i, k), a.skip_done, a.names)
            print(json.dumps({r.name: round(r.calibrated_gap_over_noise, 3) for r in res}))
            if (a.out / "truth" / "nominal_reference.json").exists():
                doc = write_summary(a.out)  # a generated folder: summary and plot once complete
                if all(r["identifiable"] is not None for r in doc["rows"]):
                    plot_identifiability(a.out, doc["rows"])
            return 0
        truths = make(a.out, a.n, a.seed, a.skip_done, (i, k))
        low = [t["name"] for t in truths
               if t["gap_over_noise"] is not None and t["gap_over_noise"] < 2.0]
        print(json.dumps({"datasets": len(truths), "effect_gap_below_2_sigma": low}))
    else:
        t = sample(a.out, a.seed)
        print(json.dumps({k: t[k] for k in ("name", "expected_verdict", "rms_gap_ln_vs_nominal")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
