"""Summary of a generated folder: per-dataset gaps against the noise (JSON + PNG)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class DatasetSummary:
    name: str
    expected_verdict: str
    effects: list[str]
    formulations: dict
    sigma: float
    largest_effect_gap: float | None
    gap_over_noise: float | None
    rms_gap_ln_vs_nominal: float
    n_rows: int
    cpu_s: float
    points_without_stable_period1_orbit: int
    # after `identify`: the gap left once the nominal rig is calibrated within its priors
    calibrated_gap_ln: float | None = None
    calibrated_gap_over_noise: float | None = None
    identifiable: bool | None = None


def summarize(folder: Path) -> list[DatasetSummary]:
    out = []
    for path in sorted((folder / "truth").glob("*.json")):
        if path.name == "nominal_reference.json":
            continue
        t = json.loads(path.read_text())
        gaps = t["effect_rms_gap_ln"]
        out.append(DatasetSummary(
            t["name"], t["expected_verdict"], t["effects"], t["formulations"],
            t["noise"]["sigma"], max(gaps.values()) if gaps else None, t["gap_over_noise"],
            t["rms_gap_ln_vs_nominal"], t["design"]["n_rows"], t["solver"]["cpu_s"],
            t["solver"]["points_without_stable_period1_orbit"], t.get("calibrated_gap_ln"),
            t.get("calibrated_gap_over_noise"), t.get("identifiable")))
    return out


def write_summary(folder: Path) -> dict:
    """Write folder/summary.json and folder/summary.png; returns the JSON content."""
    rows = summarize(folder)
    effect_rows = [r for r in rows if r.gap_over_noise is not None]
    below = [r.name for r in effect_rows if r.gap_over_noise < 2.0]
    doc = {
        "datasets": len(rows),
        "by_verdict": {v: sum(1 for r in rows if r.expected_verdict == v)
                       for v in sorted({r.expected_verdict for r in rows})},
        "effect_datasets_below_2_sigma": below,
        "identifiable_effect_datasets": sum(1 for r in effect_rows if r.identifiable),
        "effect_datasets_calibrated": sum(1 for r in effect_rows if r.identifiable is not None),
        "cpu_s_total": sum(r.cpu_s for r in rows),
        "rows": [asdict(r) for r in rows],
    }
    (folder / "summary.json").write_text(json.dumps(doc, indent=1) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    verdicts = sorted({r.expected_verdict for r in effect_rows})
    for i, v in enumerate(verdicts):
        pts = [r for r in effect_rows if r.expected_verdict == v]
        ax.scatter([r.sigma * 100 for r in pts], [r.largest_effect_gap * 100 for r in pts],
                   label=v, marker="os^Dv<>p"[i % 8])
    xs = [1.5, 4.0]
    ax.plot(xs, [2 * x for x in xs], "k--", lw=1, label="gap = 2 sigma")
    ax.set_xlabel("noise sigma [%]")
    ax.set_ylabel("largest effect's RMS ln-amplitude gap [%]")
    ax.set_yscale("log")
    ax.set_title(f"{folder.name}: {len(effect_rows)} effect datasets, {len(below)} below 2 sigma")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(folder / "summary.png", dpi=110)
    plt.close(fig)
    return doc
