"""Calibrated identifiability: the part of each dataset's effect gap that calibrating the nominal
parameters within their priors cannot remove.

For a dataset the truth rig (perturbed nominals plus the withheld effects, rebuilt from the
generator's random stream) is simulated noiselessly on the contribution subsample; the nominal-only
rig (no effects) is then fitted to those ln-amplitudes by bounded least squares over the ten
perturbed parameters, each inside its prior box `nominal (1 +- PERTURBATION)`. The RMS ln residual
at the optimum is the calibrated gap; against the noise sigma it says whether a diagnosis can tell
the effect from a recalibrated nominal rig.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from .design import Design, Sweep
from .effects import PERTURBATION, EffectDraw, apply
from .generate import CONTRIB_POINTS, Spec, draw, plan, sample_spec, subsample
from .params import NOMINAL, RigParams
from .steady import SolverSettings, sweep

FIT_PARAMS = ("d", "c_const", "c_I", "k", "m", "M", "K", "C", "I1", "I2")
NO_TMD_PARAMS = frozenset({"M", "K", "C"})  # the only ones the no-TMD configuration depends on
# A systematic part of 1.118 sigma makes the residual RMS 1.5x the noise: sqrt(1.5^2 - 1).
IDENTIFIABLE_OVER_NOISE = math.sqrt(1.5**2 - 1.0)
# Truth and fit share these settings. Against the generator's (rtol 1e-5, residual 3e-4, two
# attempts) the looser shooting residual and the fewer attempts leave points on the time-marched
# fallback, whose amplitude jumps by up to ~3 % between neighbouring parameter sets; that noise
# would swamp both the finite-difference Jacobian and the gap being measured.
FIT_SETTINGS = SolverSettings(rtol=1e-5, tol=1e-4, maxit=20, attempts=3, march_chunk=25)
DIFF_STEP = 1e-3  # relative forward-difference step (amplitude noise at FIT_SETTINGS ~1e-5)
MAX_NFEV = 25


@dataclass(frozen=True)
class Rebuilt:
    """A dataset's rig as the generator drew it."""

    name: str
    verdict: str
    base: RigParams  # perturbed nominals (the unperturbed nominal for unperturbed datasets)
    draws: tuple[EffectDraw, ...]
    design: Design
    sub: Design  # the contribution subsample
    sigma: float
    perturbed: bool


@dataclass(frozen=True)
class Calibration:
    gap_ln: float  # RMS ln-amplitude residual at the optimum
    params: dict  # fitted values of FIT_PARAMS
    start: str  # "box_centre" or "perturbed_nominals"
    uncalibrated_gap_ln: float  # RMS ln gap of the truth against its own perturbed nominals
    n_points: int
    nfev: int
    njev: int
    cpu_s: float


@dataclass(frozen=True)
class Identification:
    name: str
    expected_verdict: str
    effects: list[str]
    sigma: float
    calibrated_gap_ln: float
    calibrated_gap_over_noise: float
    calibrated_params: dict
    identifiable: bool
    calibrated_gap_ln_each: dict | None  # pairs: each effect alone on the perturbed nominals
    calibration: dict  # the winning start, evaluations, CPU seconds
    cpu_s: float


def contribution_subsample(design: Design, n_points: int) -> Design:
    """generate.subsample with the size that gave the truth record's contribution_points (the
    generator's CONTRIB_POINTS when the folder was made; 24 unless the record says otherwise)."""
    for n_max in [CONTRIB_POINTS, *range(1, design.n_points + 1)]:
        sub = subsample(design, n_max)
        if sub.n_points == n_points:
            return sub
    raise ValueError(f"contribution_points: no subsample of the design has {n_points} points")


def rebuild(spec: Spec, truth: dict) -> Rebuilt:
    """Replay generate.build's draws for spec; checked against the dataset's truth record."""
    d = draw(spec)
    design, base, pert, draws, sigma = d.design, d.base, d.perturbation, d.draws, d.sigma
    sub = contribution_subsample(design, truth["contribution_points"])
    checks = {
        "perturbed_nominals": pert == truth["perturbed_nominals"],
        "magnitudes": {d.effect: d.magnitudes for d in draws} == truth["magnitudes"],
        "noise.sigma": sigma == truth["noise"]["sigma"],
        "design.n_points": design.n_points == truth["design"]["n_points"],
        "contribution_points": sub.n_points == truth["contribution_points"],
    }
    bad = [k for k, ok in checks.items() if not ok]
    if bad:
        raise ValueError(f"{spec.name}: rebuilt rig differs from its truth record in {bad}")
    return Rebuilt(spec.name, spec.verdict, base, tuple(draws), design, sub, sigma,
                   spec.perturbed)


def ln_amplitudes(p: RigParams, sweeps: tuple[Sweep, ...],
                  settings: SolverSettings = FIT_SETTINGS) -> np.ndarray:
    """ln of the main-mass amplitude at every point of the sweeps (nan where the solver failed)."""
    out: list[float] = []
    for sw in sweeps:
        for s in sweep(p, sw.config, sw.ratio, list(sw.speeds), settings):
            a = s.amplitude_m
            out.append(math.log(a) if math.isfinite(a) and a > 0.0 else math.nan)
    return np.array(out)


class _NominalModel:
    """ln-amplitudes of the nominal-only rig as a function of z = value / nominal."""

    def __init__(self, sub: Design, target: np.ndarray, settings: SolverSettings) -> None:
        self.sweeps = sub.sweeps
        self.settings = settings
        self.target = target
        self.ok = np.isfinite(target)
        sizes = [len(s.speeds) for s in sub.sweeps]
        self.slices = np.split(np.arange(sum(sizes)), np.cumsum(sizes)[:-1])
        self.nominal = np.array([getattr(NOMINAL, n) for n in FIT_PARAMS])
        self._cache: dict[bytes, list[np.ndarray]] = {}
        self.nfev = 0

    def params(self, z: np.ndarray) -> RigParams:
        values = z * self.nominal
        return NOMINAL.with_(**{n: float(v) for n, v in zip(FIT_PARAMS, values, strict=True)})

    def per_sweep(self, z: np.ndarray, only: list[int] | None = None,
                  reuse: list[np.ndarray] | None = None) -> list[np.ndarray]:
        p = self.params(z)
        parts = []
        for i, sw in enumerate(self.sweeps):
            if only is not None and i not in only and reuse is not None:
                parts.append(reuse[i])
            else:
                parts.append(ln_amplitudes(p, (sw,), self.settings))
        return parts

    def residual_parts(self, z: np.ndarray) -> list[np.ndarray]:
        key = z.tobytes()
        if key not in self._cache:
            self.nfev += 1
            self._cache = {key: self.per_sweep(z)}
        return self._cache[key]

    def residual(self, z: np.ndarray) -> np.ndarray:
        r = np.concatenate(self.residual_parts(z)) - self.target
        r = r[self.ok]
        # a fit point the solver could not resolve counts as a large miss (rare, never optimal)
        return np.where(np.isfinite(r), r, 1.0)

    def jacobian(self, z: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        base = self.residual_parts(z)
        f0 = np.concatenate(base)
        cols = []
        for j, name in enumerate(FIT_PARAMS):
            h = DIFF_STEP * z[j]
            if z[j] + h > hi[j]:
                h = -h
            zj = z.copy()
            zj[j] += h
            only = [i for i, sw in enumerate(self.sweeps)
                    if sw.config == "tmd" or name in NO_TMD_PARAMS]
            f1 = np.concatenate(self.per_sweep(zj, only, base))
            col = (f1 - f0) / h
            cols.append(np.where(np.isfinite(col), col, 0.0)[self.ok])
        return np.stack(cols, axis=1)


def rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r**2)))


def calibrate(target: np.ndarray, sub: Design, starts: dict[str, dict],
              uncalibrated_gap_ln: float, settings: SolverSettings = FIT_SETTINGS,
              skip_below: float = 0.0) -> Calibration:
    """Fit the nominal-only rig to the target ln-amplitudes from each start (name -> parameter
    values), bounded to the prior box; the best optimum wins. Starts after one that already
    reached a gap <= skip_below are not run (nothing left to improve)."""
    t0 = time.process_time()
    model = _NominalModel(sub, target, settings)
    w = np.array([PERTURBATION[n] for n in FIT_PARAMS])
    lo, hi = 1.0 - w, 1.0 + w
    best: tuple[float, np.ndarray, str] | None = None
    njev = 0
    for start, values in starts.items():
        z0 = np.array([values[n] / getattr(NOMINAL, n) for n in FIT_PARAMS])
        z0 = np.clip(z0, lo, hi)
        res = least_squares(model.residual, z0, jac=lambda z: model.jacobian(z, lo, hi),
                            bounds=(lo, hi), x_scale=w, method="trf", ftol=1e-4, xtol=1e-4,
                            gtol=1e-8, max_nfev=MAX_NFEV)
        njev += int(res.njev or 0)
        gap = rms(model.residual(res.x))
        if best is None or gap < best[0]:
            best = (gap, res.x.copy(), start)
        if best[0] <= skip_below:
            break
    assert best is not None
    gap, z, start = best
    fitted = {n: float(v) for n, v in zip(FIT_PARAMS, z * model.nominal, strict=True)}
    return Calibration(gap, fitted, start, uncalibrated_gap_ln, int(model.ok.sum()),
                       model.nfev, njev, time.process_time() - t0)


def _starts(rig: Rebuilt) -> dict[str, dict]:
    starts = {"box_centre": {n: getattr(NOMINAL, n) for n in FIT_PARAMS}}
    if rig.perturbed:
        # the perturbed nominals first: the better guess, and exact for a rig without effects
        starts = {"perturbed_nominals": {n: getattr(rig.base, n) for n in FIT_PARAMS}, **starts}
    return starts


def calibrate_rig(rig: Rebuilt, draws: tuple[EffectDraw, ...],
                  settings: SolverSettings = FIT_SETTINGS) -> Calibration:
    """Calibrated gap of the perturbed nominals plus draws (noiseless, on the subsample)."""
    target = ln_amplitudes(apply(rig.base, list(draws)), rig.sub.sweeps, settings)
    baseline = ln_amplitudes(rig.base, rig.sub.sweeps, settings) if draws else target
    ok = np.isfinite(target) & np.isfinite(baseline)
    uncal = rms((target - baseline)[ok])
    return calibrate(target, rig.sub, _starts(rig), uncal, settings,
                     skip_below=0.01 * rig.sigma)


def identify_rig(rig: Rebuilt, truth: dict, settings: SolverSettings = FIT_SETTINGS,
                 with_each: bool = True) -> Identification:
    """Calibrated gap of a dataset (and, for pairs with with_each, of each effect alone)."""
    t0 = time.process_time()
    cal = calibrate_rig(rig, rig.draws, settings)
    each = identify_each(rig, settings) if with_each and len(rig.draws) > 1 else None
    over = cal.gap_ln / rig.sigma
    info = {k: v for k, v in asdict(cal).items() if k not in ("gap_ln", "params")}
    info["settings"] = asdict(settings)
    info["diff_step"] = DIFF_STEP
    return Identification(rig.name, rig.verdict, list(truth["effects"]), rig.sigma, cal.gap_ln,
                          over, cal.params, bool(over >= IDENTIFIABLE_OVER_NOISE), each, info,
                          time.process_time() - t0)


def identify_each(rig: Rebuilt, settings: SolverSettings = FIT_SETTINGS) -> dict[str, float]:
    """Calibrated gap of each effect alone on the perturbed nominals."""
    return {d.effect: calibrate_rig(rig, (d,), settings).gap_ln for d in rig.draws}


def _write_json(path: Path, t: dict) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(t, indent=1, sort_keys=False) + "\n")
    tmp.replace(path)


def write_into_truth(path: Path, ident: Identification) -> None:
    t = json.loads(path.read_text())
    t["calibrated_gap_ln"] = ident.calibrated_gap_ln
    t["calibrated_gap_over_noise"] = ident.calibrated_gap_over_noise
    t["calibrated_params"] = ident.calibrated_params
    t["identifiable"] = ident.identifiable
    if ident.calibrated_gap_ln_each is not None:
        t["calibrated_gap_ln_each"] = ident.calibrated_gap_ln_each
    t["calibration"] = {**ident.calibration, "cpu_s_dataset": ident.cpu_s}
    _write_json(path, t)


def datasets(out: Path, n: int, seed: int) -> list[tuple[Spec, Path]]:
    """(spec, truth path) of a generated folder's plan, or of the sample folder (rig_sample)."""
    tdir = out / "truth"
    if (tdir / "rig_sample.json").exists() and not (tdir / f"rig_{seed}_000.json").exists():
        return [(sample_spec(), tdir / "rig_sample.json")]
    return [(s, tdir / f"{s.name}.json") for s in plan(n, seed)
            if (tdir / f"{s.name}.json").exists()]


def identify(out: Path, n: int = 45, seed: int = 1, shard: tuple[int, int] = (0, 1),
             skip_done: bool = False, names: list[str] | None = None) -> list[Identification]:
    """Calibrate every dataset of a folder (shard i of k); backlash datasets last (slowest).
    Returns the datasets calibrated in this call."""
    todo = datasets(out, n, seed)
    if names:
        todo = [(s, p) for s, p in todo if s.name in names]
    # backlash datasets last and, like the rest, cheapest first by the generator's CPU time
    cost = {s.name: json.loads(p.read_text())["solver"]["cpu_s"] for s, p in todo}
    todo.sort(key=lambda sp: ("backlash" in sp[0].effects, cost[sp[0].name], sp[0].name))

    def pending(key: str, items: list[tuple[Spec, Path]]) -> list[tuple[Spec, Path]]:
        """Shard i of k of the items still lacking key (all items without skip_done)."""
        if skip_done:
            items = [(s, p) for s, p in items if key not in json.loads(p.read_text())]
        return [sp for j, sp in enumerate(items) if j % shard[1] == shard[0]]

    mains = pending("calibrated_gap_ln", todo)
    pairs = pending("calibrated_gap_ln_each", [(s, p) for s, p in todo if len(s.effects) > 1])
    done = []
    # every dataset's own calibration first, then each effect of the pairs alone
    for spec, path in _progress(mains, "calibrating"):
        truth = json.loads(path.read_text())
        ident = identify_rig(rebuild(spec, truth), truth, with_each=False)
        write_into_truth(path, ident)
        done.append(ident)
    for spec, path in _progress(pairs, "pairs: each effect"):
        truth = json.loads(path.read_text())
        t0 = time.process_time()
        truth["calibrated_gap_ln_each"] = identify_each(rebuild(spec, truth))
        truth["calibration"]["cpu_s_each"] = time.process_time() - t0
        _write_json(path, truth)
    return done


def _progress(items: list, desc: str) -> Iterable:
    if sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(items, desc=desc, unit="set")
    return items


def plot_identifiability(folder: Path, rows: list[dict]) -> Path:
    """folder/identifiability.png: each effect dataset's gap before and after calibration, in
    noise sigmas (the numbers are the rows of folder/summary.json)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    effect_rows = [r for r in rows if r["gap_over_noise"] is not None
                   and r.get("calibrated_gap_over_noise") is not None]
    floor = 1e-2
    fig, ax = plt.subplots(figsize=(8, 5))
    verdicts = sorted({r["expected_verdict"] for r in effect_rows})
    for i, v in enumerate(verdicts):
        pts = [r for r in effect_rows if r["expected_verdict"] == v]
        ax.scatter([r["gap_over_noise"] for r in pts],
                   [max(r["calibrated_gap_over_noise"], floor) for r in pts],
                   label=v, marker="os^Dv<>p"[i % 8])
    xs = [min(r["gap_over_noise"] for r in effect_rows) * 0.8,
          max(r["gap_over_noise"] for r in effect_rows) * 1.2]
    ax.plot(xs, xs, "k:", lw=1, label="no reduction by calibration")
    ax.axhline(IDENTIFIABLE_OVER_NOISE, color="r", ls="--", lw=1,
               label=f"identifiable: {IDENTIFIABLE_OVER_NOISE:.3f} sigma")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("largest effect gap against the perturbed nominals / sigma")
    ax.set_ylabel(f"gap after calibrating the nominal rig / sigma (floor {floor})")
    n_id = sum(1 for r in effect_rows if r["identifiable"])
    ax.set_title(f"{folder.name}: {n_id} of {len(effect_rows)} effect datasets identifiable")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = folder / "identifiability.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
