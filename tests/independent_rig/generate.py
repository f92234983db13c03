"""Dataset generator: draws rigs (effects, perturbed nominals, noise), simulates, writes data."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .design import PAPER_INERTANCES, Design, Sweep, dense_design, mini_design, paper_design
from .effects import LIBRARY_EFFECTS, OUTSIDE_EFFECTS, EffectDraw, apply, draw_effect, perturb
from .params import NOMINAL, RigParams, ratio_for_inertance
from .steady import SolverSettings, SteadyState, sweep

NOMINAL_FIELDS = ("M", "K", "C", "A", "m", "k", "c_const", "c_I", "d", "d_p", "I1", "I2",
                  "fric_scale")
CSV_HEADER = ("config", "ratio", "speed_rpm", "amplitude_m", "tmd_amplitude_m", "repeat",
              "direction")


@dataclass(frozen=True)
class Point:
    config: str
    ratio: float | None
    speed_rpm: float
    direction: str
    amplitude_m: float
    tmd_amplitude_m: float
    periodic: bool


@dataclass(frozen=True)
class Simulation:
    points: tuple[Point, ...]
    cpu_s: float
    n_not_periodic: int


@dataclass(frozen=True)
class Spec:
    """What one dataset contains, before simulation."""

    name: str
    verdict: str  # none | <effect> | compound | unexplained
    effects: tuple[str, ...]
    design: str  # paper | dense | mini
    seed: int
    perturbed: bool = True
    sigma: float | None = None  # None: drawn
    fixed_draws: tuple[EffectDraw, ...] = ()


def simulate(p: RigParams, design: Design, settings: SolverSettings | None = None) -> Simulation:
    t0 = time.process_time()
    pts: list[Point] = []
    for sw in design.sweeps:
        res: list[SteadyState] = sweep(p, sw.config, sw.ratio, list(sw.speeds), settings)
        pts.extend(Point(sw.config, sw.ratio, s.speed_rpm, sw.direction, s.amplitude_m,
                         s.tmd_amplitude_m, s.periodic) for s in res)
    return Simulation(tuple(pts), time.process_time() - t0,
                      sum(1 for q in pts if not q.periodic))


NOMINAL_GRID = tuple(float(v) for v in range(150, 251))


def nominal_reference(out: Path, settings: SolverSettings | None = None) -> dict:
    """Noiseless nominal steady states on the integer-rpm grid for no_tmd and the six settings
    (one up-sweep each), cached in out/truth/nominal_reference.json and shared by all datasets."""
    path = out / "truth" / "nominal_reference.json"
    if path.exists():
        return json.loads(path.read_text())
    ref: dict = {"grid_rpm": list(NOMINAL_GRID), "curves": {}}
    for cfg, I in [("no_tmd", None)] + [("tmd", i) for i in PAPER_INERTANCES]:
        r = None if I is None else ratio_for_inertance(I)
        res = sweep(NOMINAL, cfg, r, list(NOMINAL_GRID), settings)
        ref["curves"][_key(cfg, r)] = [[q.amplitude_m, q.tmd_amplitude_m] for q in res]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(ref) + "\n")
    return ref


def _key(config: str, ratio: float | None) -> str:
    return config if ratio is None else f"{config}@{ratio:.6f}"


def nominal_from_reference(ref: dict, design: Design) -> Simulation:
    grid = {v: i for i, v in enumerate(ref["grid_rpm"])}
    pts = []
    for sw in design.sweeps:
        curve = ref["curves"][_key(sw.config, sw.ratio)]
        for sp in sw.speeds:
            a, ta = curve[grid[float(sp)]]
            pts.append(Point(sw.config, sw.ratio, sp, sw.direction, a,
                             float("nan") if ta is None else ta, True))
    return Simulation(tuple(pts), 0.0, 0)


CONTRIB_POINTS = 24
GENERATION = SolverSettings(rtol=1e-5, tol=3e-4, attempts=2, march_chunk=20)


def subsample(design: Design, n_max: int) -> Design:
    """Every k-th point of every sweep (k so that at most about n_max points remain)."""
    k = max(1, math.ceil(design.n_points / n_max))
    sweeps = tuple(Sweep(s.config, s.ratio, s.speeds[::k], s.direction) for s in design.sweeps)
    return Design(design.kind, sweeps, design.with_tmd_amplitude)


def rms_gap(a: Simulation, b: Simulation) -> float:
    """RMS of ln(a/b) over the points both simulations resolved."""
    x = np.array([q.amplitude_m for q in a.points])
    y = np.array([q.amplitude_m for q in b.points])
    ok = np.isfinite(x) & np.isfinite(y)
    return float(np.sqrt(np.mean(np.log(x[ok] / y[ok]) ** 2)))


def plan(n: int, seed: int) -> list[Spec]:
    """The mix: singles (each effect, cycling formulations), pairs, none, outside-library."""
    rng = np.random.default_rng(seed)
    kinds: list[tuple[str, tuple[str, ...]]] = []
    n_none = max(1, round(n * 0.13))
    n_out = max(1, round(n * 0.13))
    n_pair = max(1, round(n * 0.22))
    n_single = max(0, n - n_none - n_out - n_pair)
    for i in range(n_single):
        e = LIBRARY_EFFECTS[i % len(LIBRARY_EFFECTS)]
        kinds.append((e, (e,)))
    pairs = [(a, b) for i, a in enumerate(LIBRARY_EFFECTS) for b in LIBRARY_EFFECTS[i + 1:]]
    order = rng.permutation(len(pairs))
    for i in range(n_pair):
        kinds.append(("compound", pairs[order[i % len(pairs)]]))
    kinds += [("none", ())] * n_none
    for i in range(n_out):
        kinds.append(("unexplained", (OUTSIDE_EFFECTS[i % len(OUTSIDE_EFFECTS)],)))
    perm = rng.permutation(len(kinds))
    specs = []
    for j, k in enumerate(perm):
        verdict, effects = kinds[k]
        design = "dense" if rng.random() < 0.15 else "paper"
        specs.append(Spec(f"rig_{seed}_{j:03d}", verdict, effects, design,
                          int(rng.integers(2**31))))
    return specs


def _noise(rng: np.random.Generator, sim: Simulation, sigma: float, repeats: bool
           ) -> list[dict]:
    rows = []
    for q in sim.points:
        if not math.isfinite(q.amplitude_m):
            continue  # the solver failed here: the point is not measured
        n_rep = 1
        if repeats and rng.random() < 0.15:
            n_rep = int(rng.integers(2, 4))
        for rep in range(n_rep):
            row = {"config": q.config, "ratio": "" if q.ratio is None else f"{q.ratio:.4f}",
                   "speed_rpm": f"{q.speed_rpm:g}",
                   "amplitude_m": f"{q.amplitude_m * math.exp(sigma * rng.standard_normal()):.6g}",
                   "tmd_amplitude_m": "", "repeat": str(rep), "direction": q.direction}
            if q.config == "tmd" and math.isfinite(q.tmd_amplitude_m):
                row["tmd_amplitude_m"] = (
                    f"{q.tmd_amplitude_m * math.exp(sigma * rng.standard_normal()):.6g}")
            rows.append(row)
    return rows


def write_csv(path: Path, rows: list[dict], with_tmd_amplitude: bool) -> None:
    cols = [c for c in CSV_HEADER if with_tmd_amplitude or c != "tmd_amplitude_m"]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


@dataclass(frozen=True)
class Drawn:
    """A spec's random draws in generation order: design, perturbed base rig (and the
    perturbation), effect draws, noise sigma; ``rng`` continues the stream."""

    design: Design
    base: RigParams
    perturbation: dict
    draws: list[EffectDraw]
    sigma: float
    rng: np.random.Generator


def draw(spec: Spec) -> Drawn:
    """Replay a spec's random stream up to the noise sigma (build and identify share it)."""
    rng = np.random.default_rng(spec.seed)
    makers = {"dense": dense_design, "paper": paper_design, "mini": mini_design}
    if spec.design not in makers:
        raise ValueError(f"design: expected one of {sorted(makers)}, got {spec.design!r}")
    design = makers[spec.design](rng)
    if spec.perturbed:
        base, pert = perturb(rng)
    else:
        base, pert = NOMINAL, {}
    draws = list(spec.fixed_draws) or [draw_effect(rng, e, base) for e in spec.effects]
    sigma = spec.sigma if spec.sigma is not None else float(rng.uniform(0.015, 0.04))
    return Drawn(design, base, pert, draws, sigma, rng)


def build(spec: Spec, out: Path, settings: SolverSettings | None = None,
          reference: dict | None = None) -> dict:
    """Draw, simulate and write one dataset; returns its truth record."""
    d0 = draw(spec)
    design, base, pert, draws, sigma, rng = (d0.design, d0.base, d0.perturbation, d0.draws,
                                             d0.sigma, d0.rng)
    repeats = bool(rng.random() < 0.3)
    full_p = apply(base, draws)
    full = simulate(full_p, design, settings)
    if reference is not None:
        nominal = nominal_from_reference(reference, design)
    else:
        nominal = simulate(NOMINAL, design, settings)
    sims = [full, nominal]
    # each effect's contribution (alone, against the perturbed nominal rig) on a subsample
    sub = subsample(design, CONTRIB_POINTS)
    contrib: dict[str, float] = {}
    if draws:
        baseline = simulate(base, sub, settings) if spec.perturbed else (
            nominal_from_reference(reference, sub) if reference is not None
            else simulate(NOMINAL, sub, settings))
        sims.append(baseline)
        for d in draws:
            alone = simulate(apply(base, [d]), sub, settings)
            sims.append(alone)
            contrib[d.effect] = rms_gap(alone, baseline)
    draws.sort(key=lambda d: -contrib[d.effect])
    rows = _noise(rng, full, sigma, repeats)
    write_csv(out / f"{spec.name}.csv", rows, design.with_tmd_amplitude)
    truth = {
        "name": spec.name,
        "expected_verdict": spec.verdict,
        "effects": [d.effect for d in draws],
        "formulations": {d.effect: d.formulation for d in draws},
        "magnitudes": {d.effect: d.magnitudes for d in draws},
        "effect_rms_gap_ln": contrib,
        "perturbed_nominals": pert,
        "nominal": {k: asdict(NOMINAL)[k] for k in NOMINAL_FIELDS},
        "noise": {"model": "multiplicative ln-normal", "sigma": sigma, "repeats": repeats},
        "design": {"kind": design.kind, "n_points": design.n_points, "n_rows": len(rows),
                   "sweeps": [{"config": s.config, "ratio": s.ratio, "direction": s.direction,
                               "n": len(s.speeds)} for s in design.sweeps]},
        "rms_gap_ln_vs_nominal": rms_gap(full, nominal),
        "contribution_points": sub.n_points,
        "gap_over_noise": (max(contrib.values()) / sigma) if contrib else None,
        "solver": {"cpu_s": sum(s.cpu_s for s in sims), "n_simulations": len(sims),
                   "points_without_stable_period1_orbit": full.n_not_periodic,
                   "points_dropped_solver_failure": sum(
                       1 for q in full.points if not math.isfinite(q.amplitude_m)),
                   "rtol": (settings or SolverSettings()).rtol},
        "seed": spec.seed,
    }
    tdir = out / "truth"
    tdir.mkdir(parents=True, exist_ok=True)
    tmp = tdir / f"{spec.name}.json.tmp"
    tmp.write_text(json.dumps(truth, indent=1, sort_keys=False) + "\n")
    tmp.replace(tdir / f"{spec.name}.json")
    return truth


def make(out: Path, n: int, seed: int, skip_done: bool, shard: tuple[int, int] = (0, 1)
         ) -> list[dict]:
    """Generate the plan's datasets (those of shard i of k: index % k == i)."""
    reference = nominal_reference(out)
    specs = [s for j, s in enumerate(plan(n, seed)) if j % shard[1] == shard[0]]
    it = specs
    if sys.stderr.isatty():
        from tqdm import tqdm

        it = tqdm(specs, desc="datasets", unit="set")
    truths = []
    for spec in it:
        tpath = out / "truth" / f"{spec.name}.json"
        if skip_done and tpath.exists() and (out / f"{spec.name}.csv").exists():
            truths.append(json.loads(tpath.read_text()))
            continue
        truths.append(build(spec, out, GENERATION, reference=reference))
    return truths


def sample_spec(seed: int = 2026) -> Spec:
    """The new-user sample: paper-sized design, ratio offset +0.035, unperturbed, sigma 2 %."""
    offset = EffectDraw("ratio_offset", "offset", {"offset": 0.035}, {"ratio_offset": 0.035})
    rng = np.random.default_rng(seed)
    return Spec("rig_sample", "ratio_offset", ("ratio_offset",), "paper",
                int(rng.integers(2**31)), perturbed=False, sigma=0.02, fixed_draws=(offset,))


def sample(out: Path, seed: int = 2026) -> dict:
    """Write the new-user sample (sample_spec)."""
    return build(sample_spec(seed), out, GENERATION)
