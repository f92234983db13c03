"""Model evaluation, surrogates over effect magnitude and shape, and the noise floor.

Cost plan: the RigEffects FMU's steady state (pyfmu_wrapper.analysis.steady_state, Newton
shooting) is computed once per data point and grid magnitude (effects.EFFECTS[...].grid),
and for every shape parameter once more at its alternative value (effects.Shape), in
parallel on a dask LocalCluster, warm-started from the calibrated nominal orbit; all fits
and all folds (selection.py) then use a monotone (PCHIP) interpolant of ln(amplitude) over
the magnitude, linear in the shape, so cross-validation costs no further simulations.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import PchipInterpolator

from ...analysis import steady_state as ss
from ...progress import progress as show_progress
from ...progress import shown
from ...relations import linear_steady_state
from .data import Dataset
from .effects import EFFECTS, EVAL_PARAMS, FLYWHEEL_STATES, INERTER_STATES, relaxed_states

#: servo speed resolution of the rig (paper Sec 4: 1.0 rpm); the true speed is uniform
#: within +-0.5 rpm of the commanded one, std 1/sqrt(12) rpm
SPEED_RESOLUTION_RPM = 1.0
#: the named model must bring the held-out RMS log residual within this factor of the noise
#: floor, else the verdict is `unexplained`
EXPLAINED_FACTOR = 1.5


# -- steady states on the FMU ------------------------------------------------------------

Task = tuple[float, float | None, dict, dict | None]   # speed, ratio, params, initial state


Result = tuple[float, dict, float]   # amplitude, orbit initial state, largest |multiplier|


#: where Newton does not converge (e.g. a hardening spring next to its jump, where Newton
#: from the nominal orbit wanders between the coexisting orbits): the orbit is the one the
#: rig settles on from the start, marched TRANSIENT_PERIODS periods, then Newton again (as a
#: rig run: the wandering Newton iterate itself is no physical state)
TRANSIENT_PERIODS = 60
#: Newton iterations of each attempt (converging solves take 2-4; a wandering Newton near a
#: fold costs ~50 periods at 12, measured on the hardening spring; a second Newton that
#: wanders off to a huge orbit cost 7 s per point at 61 ms per period, so where the second
#: one fails the marched state is the answer)
FIRST_NEWTON = 6
#: speed stride of the shape tables (the shape's change of ln A is interpolated in speed
#: between every third speed, refined where the nominal curve bends: fitting._strided)
SHAPE_STRIDE = 3
#: steady-state tolerance (scaled distance to the orbit, pyfmu_wrapper.analysis.steady_state): 1e-4
#: of the amplitude (1e-3 measured no faster)
SOLVE_RTOL = 1e-4
#: Newton's iterates stay within this many linear amplitudes of zero (steady_state
#: SteadyStateOptions.max_state); the stable orbits of the effect tables reach 46 on the
#: benchmark's dataset (docs/diagnosis.md, "Method")
MAX_SCALED_STATE = 200.0


def _solve(inst, speed: float, ratio: float, p: dict, start: dict | None,
           jacobian: np.ndarray | None = None) -> ss.SteadyState:
    # 16 samples per period: Hermite extrema error ~ (2 pi / 16)^4 / 384 = 6e-5 of the
    # amplitude (steady_state module docstring), far below the rig's 1.5 % noise
    kw = dict(identifier="RigEffects", instance=inst, inactive_states=relaxed_states(p))
    base = ss.SteadyStateOptions(rtol=SOLVE_RTOL, samples_per_period=16,
                                 max_state=MAX_SCALED_STATE)
    newton = replace(base, max_periods=0, max_newton=FIRST_NEWTON)
    st = ss.steady_state(speed, ratio, p, initial_state=start, options=newton,
                         start_jacobian=jacobian, **kw)
    if st.converged:
        return st
    march = ss.steady_state(speed, ratio, p, initial_state=start, method="time-stepping",
                            options=replace(base, max_periods=TRANSIENT_PERIODS), **kw)
    if march.converged:
        return march
    st = ss.steady_state(speed, ratio, p, initial_state=march.initial_state, options=newton,
                         **kw)
    # not periodic (yet): the amplitude the rig reads after the transient, as the emulator's
    return st if st.converged else march


def _core_only(p: dict) -> bool:
    """No extra degree of freedom acts (backlash, belt): Newton's Jacobian comes from forward
    differences in the four core states, which a known Jacobian saves. With an extra one it
    comes from one variational period, and the previous magnitude's Jacobian is a worse
    start than a fresh one (the belt mode moves with the magnitude: 2.5x as many marches on
    the benchmark's dataset)."""
    relaxed = relaxed_states(p)
    return all(s in relaxed for s in INERTER_STATES + FLYWHEEL_STATES)


def _jacobian_key(speed: float, ratio: float, p: dict) -> tuple:
    """Tasks whose period-map Jacobians are near each other: one data point, one effect and
    shape variant (the same parameter names; the magnitudes differ), the same active
    states."""
    return speed, ratio, frozenset(p), relaxed_states(p)


def _eval_chunk(chunk: Sequence[Task], reuse_jacobian: bool = False) -> list[Result]:
    """Steady states of one chunk of tasks on one RigEffects instance (a dask task). A point
    whose solve fails (solver error) is retried from the other start (warm <-> linear
    guess) on a fresh instance; if that fails too its amplitude is nan (filled in later).

    reuse_jacobian: Newton starts from the final Jacobian of the previous task of the chunk
    at the same point, effect and shape (_jacobian_key) instead of forward differences or a
    variational period -- the tables' magnitudes at one point, solved in order from the same
    start orbit (steady_state recomputes the Jacobian where the iteration stalls). Not for
    tasks whose Floquet multipliers are used (_second_branch): with a Jacobian given, they
    are the estimate's."""
    from ... import fmus

    inst = fmus.Instance("RigEffects")
    out = []
    known: dict[tuple, np.ndarray] = {}
    try:
        for speed, ratio, params, init in chunk:
            p = {**EVAL_PARAMS, **params}
            if ratio is None:
                p["tmd_attached"] = False
                ratio = 1.0
            key = _jacobian_key(speed, ratio, p)
            result: Result = (math.nan, {}, math.nan)
            for start in (init, None if init is not None else "skip"):
                if start == "skip":
                    break
                try:
                    st = _solve(inst, speed, ratio, p, start,
                                known.get(key) if reuse_jacobian and _core_only(p) else None)
                    result = (st.amplitude_m, st.initial_state, st.floquet_max)
                    if st.monodromy is not None and np.all(np.isfinite(st.monodromy)):
                        known[key] = st.monodromy
                    break
                except Exception:
                    inst.free()
                    inst = fmus.Instance("RigEffects")
            out.append(result)
    finally:
        inst.free()
    return out


def run_tasks(tasks: Sequence[Task], client=None, chunks_per_worker: int = 6,
              progress: bool | None = False, desc: str = "diagnosis steady states",
              reuse_jacobian: bool = False) -> list[Result]:
    """Evaluate tasks, on ``client`` (dask.distributed) when given, else serially; with a
    progress bar labelled ``desc`` (pyfmu_wrapper.progress) on dask. The tasks of one
    operating point (speed, ratio) stay in one chunk, in their order (reuse_jacobian:
    _eval_chunk); the points are dealt out to the chunks round-robin, so that costly and
    cheap points mix."""
    if not tasks:
        return []
    if client is None:
        return _eval_chunk(tasks, reuse_jacobian)
    n_workers = max(1, len(client.scheduler_info()["workers"]))
    by_point: dict[tuple, list[int]] = {}
    for j, (speed, ratio, _, _) in enumerate(tasks):
        by_point.setdefault((speed, ratio), []).append(j)
    groups = list(by_point.values())
    n = min(len(groups), n_workers * chunks_per_worker)
    idx = [[j for g in groups[i::n] for j in g] for i in range(n)]
    futures = client.map(_eval_chunk, [[tasks[j] for j in ii] for ii in idx],
                         reuse_jacobian=reuse_jacobian, pure=False)
    if shown(progress):
        from distributed import as_completed

        for _ in show_progress(as_completed(futures), total=len(futures), desc=desc,
                               unit="chunk", enabled=True):
            pass
    results = client.gather(futures)
    out: list = [None] * len(tasks)
    for ii, res in zip(idx, results, strict=True):
        for j, r in zip(ii, res, strict=True):
            out[j] = r
    return out


def linear_log_amplitude(speed: float, ratio: float | None, params: Mapping[str, float],
                         describing_function: bool = False) -> float:
    """ln |X| of the linear (d = 0) model, eq 14 / eqs 12-13 [ln m]; with
    ``describing_function`` the dry friction as its harmonic equivalent viscous damping."""
    return math.log(abs(linear_steady_state(speed, ratio, params,
                                            describing_function=describing_function)["X"]))


# -- surrogates ----------------------------------------------------------------------------

@dataclass
class Surrogates:
    """ln(amplitude) of the model at every data point: nominal (N,), and per effect the
    table (len(grid), N) with its PCHIP interpolant over the magnitude."""

    nominal: np.ndarray
    tables: dict[str, np.ndarray] = field(default_factory=dict)
    simulations: int = 0
    failed: int = 0
    branch_switches: int = 0
    #: per effect, the tables of its shapes (effects.Effect.variants after the base law)
    shape_tables: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def shift(self, delta: np.ndarray) -> None:
        """Add ``delta`` (N,) to the nominal and to every table: the effects' changes of ln A,
        computed at the nominal parameters, moved onto another nominal (the calibrated one)."""
        self.nominal = self.nominal + delta
        for key in self.keys():
            self.table_of(key)[...] += delta[None]

    def merge(self, other: Surrogates) -> None:
        """Take the tables of ``other`` (other effects, on the same nominal ln A) and add its
        counters."""
        if not np.allclose(other.nominal, self.nominal, rtol=0.0, atol=1e-9):
            raise ValueError("merge: the surrogates have different nominal ln A")
        self.tables.update(other.tables)
        self.shape_tables.update(other.shape_tables)
        self.simulations += other.simulations
        self.failed += other.failed
        self.branch_switches += other.branch_switches

    def keys(self) -> list[tuple[str, int]]:
        """(effect, variant) of every table: variant 0 the effect's base law, j > 0 its
        shape j - 1 at the alt value."""
        return [(n, 0) for n in self.tables] + [
            (n, j + 1) for n, tabs in self.shape_tables.items() for j in range(len(tabs))]

    def table_of(self, key: tuple[str, int]) -> np.ndarray:
        name, v = key
        return self.tables[name] if v == 0 else self.shape_tables[name][v - 1]

    def interpolant(self, name: str, data: np.ndarray | None = None, variant: int = 0
                    ) -> BranchAwareInterpolant:
        return BranchAwareInterpolant(np.array(EFFECTS[name].grid),
                                      self.table_of((name, variant)),
                                      EFFECTS[name].branch_jumps, data)


#: a grid segment is a branch jump when ln A changes by more than JUMP_LOG across it and by
#: JUMP_RATIO times more than across either neighbouring segment (a fold: the orbit the data
#: sit on appears or disappears between two grid magnitudes), see BranchAwareInterpolant
JUMP_LOG = 0.3
JUMP_RATIO = 3.0


class BranchAwareInterpolant:
    """ln A over the effect magnitude: PCHIP per point, except (effects with
    ``branch_jumps``) across a segment where the orbit jumps to another branch (a fold
    between two grid magnitudes). There the model has both orbits within one grid step, and
    the value is that of the branch the data (ln A, ``data``) are on: of the two grid values
    and the PCHIP value (the transition, e.g. a rattling orbit) the nearest to the data --
    the rule of the grid solves' branch selection (_second_branch); without data, PCHIP.
    Why: the model's fold lies a little off the rig's (another formulation), so on one side
    of it the data's branch is missing, and a smooth interpolant across the fold predicts an
    amplitude between the branches. Measured on a hardening-spring dataset (h = 0.0004,
    seed 101, same surrogate tables): one point at 0.9 in ln A made the held-out RMS 0.075;
    0.038 with this rule."""

    def __init__(self, grid: np.ndarray, table: np.ndarray, branch_jumps: bool,
                 data: np.ndarray | None = None) -> None:
        self.grid, self.table, self.data = grid, table, data
        self.pchip = PchipInterpolator(grid, table, axis=0)
        d = np.abs(np.diff(table, axis=0))                       # (G-1, N)
        nb = np.zeros_like(d)
        nb[1:] = d[:-1]
        nb[:-1] = np.maximum(nb[:-1], d[1:])
        self.jump = ((d > JUMP_LOG) & (d > JUMP_RATIO * nb)) if branch_jumps else \
            np.zeros_like(d, bool)

    def __call__(self, x: float | np.ndarray) -> np.ndarray:
        out = self.pchip(x)
        if not self.jump.any():
            return out
        xa = np.atleast_1d(np.asarray(x, float))
        g = self.grid
        k = np.clip(np.searchsorted(g, xa, side="right") - 1, 0, len(g) - 2)
        lo, hi = self.table[k], self.table[k + 1]
        smooth = np.atleast_2d(out)
        if self.data is None:
            pick = smooth
        else:
            # the data's branch: whichever of the two grid orbits or the smooth value
            # (the fold's transition, e.g. a rattling orbit in between) is nearest
            opts = np.stack([lo, hi, smooth])
            pick = np.take_along_axis(opts, np.argmin(np.abs(opts - self.data), axis=0)[None],
                                      axis=0)[0]
        res = np.where(self.jump[k], pick, smooth)
        return res if np.ndim(x) else res[0]


def _nominal_params(ds: Dataset) -> dict:
    from ... import fmus

    return {**fmus.info("RigEffects").parameters(), **ds.params}


def build_surrogates(ds: Dataset, effects: Sequence[str] = tuple(EFFECTS), client=None,
                     progress: bool | None = False,
                     nominal: tuple[np.ndarray, dict[int, dict]] | None = None,
                     overrides: Mapping[str, float] | None = None) -> Surrogates:
    """Nominal and per-effect grid predictions at the dataset's (commanded) speeds.

    Every effect's table over its grid, and one more per shape parameter at its alternative
    value (effects.Shape); nominal: the nominal model's ln A at every point and the TMD
    orbits (index -> initial state) when already computed (calibration.evaluate);
    overrides: the FMU parameters the tables are computed at (default the dataset's
    sidecar; calibration.overrides for the calibrated nominal, with ``nominal`` its ln A and
    orbits)."""
    pts = ds.points
    N = len(pts)
    over = dict(ds.params) if overrides is None else dict(overrides)
    pnom = _nominal_params(ds)
    tmd_idx = [i for i, p in enumerate(pts) if p.config == "tmd"]
    no_idx = [i for i, p in enumerate(pts) if p.config == "no_tmd"]
    if nominal is None:
        nominal_log = np.empty(N)
        for i in no_idx:                        # eq 14 is linear: exact steady state
            nominal_log[i] = linear_log_amplitude(pts[i].speed_rpm, None, pnom)
        res = run_tasks([(pts[i].speed_rpm, pts[i].ratio, over, None) for i in tmd_idx],
                        client, progress=progress)
        init = {}
        for i, (a, z, _) in zip(tmd_idx, res, strict=True):
            nominal_log[i] = math.log(a)
            init[i] = z
        sims = len(tmd_idx)
    else:
        nominal_log, init = np.asarray(nominal[0], float), dict(nominal[1])
        sims = 0
    sur = Surrogates(nominal_log, simulations=sims)
    tasks, where = [], []
    for name in effects:
        eff = EFFECTS[name]
        variants = eff.variants()
        for v, extra in enumerate(variants):
            key = (name, v)
            table = np.tile(nominal_log, (len(eff.grid), 1))
            if v == 0:
                sur.tables[name] = table
            else:
                sur.shape_tables.setdefault(name, []).append(table)
            stride = eff.speed_stride if v == 0 else max(eff.speed_stride, SHAPE_STRIDE)
            chosen = _strided(pts, tmd_idx, stride, nominal_log)
            if eff.affects_no_tmd:
                chosen = no_idx + chosen
            for g, mag in enumerate(eff.grid):
                if mag == 0.0:
                    continue
                for i in chosen:
                    z0 = None
                    if i in init and eff.warm_start:
                        z0 = dict(init[i])
                        u, w = z0["relative_displacement"], z0["relative_velocity"]
                        z0.update(inerter_displacement=u, inerter_velocity=w,
                                  flywheel_displacement=u, flywheel_velocity=w)
                    tasks.append((pts[i].speed_rpm, pts[i].ratio,
                                  {**over, **eff.to_fmu(mag), **extra}, z0))
                    where.append((key, g, i))
    # the tasks of one operating point stay together, points dealt round-robin (run_tasks)
    results = run_tasks(tasks, client, progress=progress, reuse_jacobian=True)
    sur.simulations += len(tasks)
    results = _second_branch(ds, tasks, where, results, sur, client, progress)
    filled: dict[tuple[tuple[str, int], int], list[int]] = {}
    for (key, g, i), (a, _, _) in zip(where, results, strict=True):
        sur.table_of(key)[g, i] = math.log(a) if a > 0 else math.nan
        filled.setdefault((key, g), []).append(i)
    sur.failed = int(sum(not (a > 0) for a, _, _ in results))
    for key in sur.keys():                  # failed solves: interpolate over the magnitude
        tab, grid = sur.table_of(key), np.array(EFFECTS[key[0]].grid)
        for i in np.where(np.any(~np.isfinite(tab), axis=0))[0]:
            ok = np.isfinite(tab[:, i])
            tab[~ok, i] = np.interp(grid[~ok], grid[ok], tab[ok, i]) if ok.any() else \
                nominal_log[i]
    # strided tables: interpolate the log change in speed within each setting
    for (key, g), done in filled.items():
        done_set = set(done)
        if all(i in done_set for i in tmd_idx):
            continue
        tab = sur.table_of(key)
        for setting in {pts[i].setting for i in tmd_idx}:
            ii = sorted((i for i in tmd_idx if pts[i].setting == setting),
                        key=lambda i: pts[i].speed_rpm)
            have = [i for i in ii if i in done_set]
            s_have = np.array([pts[i].speed_rpm for i in have])
            d_have = np.array([tab[g, i] - nominal_log[i] for i in have])
            for i in ii:
                if i not in done_set:
                    tab[g, i] = nominal_log[i] + np.interp(pts[i].speed_rpm, s_have, d_have)
    return sur


#: |ln(data / model)| above which a grid solve is repeated from the data-scaled orbit
BRANCH_LOG_GAP = 0.3
#: the second orbit must be nearer the data by this much in ln A (else it is the same orbit)
BRANCH_MIN_GAIN = 0.05
#: largest |Floquet multiplier| (forward-difference estimate) accepted as a stable orbit
STABLE_FLOQUET = 1.02


def _second_branch(ds: Dataset, tasks: list[Task], where: list[tuple[str, int, int]],
                   results: list[Result], sur: Surrogates, client, progress: bool | None
                   ) -> list[Result]:
    """Coexisting orbits (a hardening spring, a rattling gap): the warm start from the
    nominal orbit finds one stable orbit, the rig may sit on another. Where the grid
    solution misses the measured amplitude by more than BRANCH_LOG_GAP in ln A, solve again
    from that orbit scaled to the measured amplitude, and keep the new orbit when it is
    stable (Floquet multipliers inside STABLE_FLOQUET) and nearer the data by
    BRANCH_MIN_GAIN: the data select the branch, the model must have it. Only for the
    effects with coexisting orbits (effects.Effect.branch_jumps, whose interpolant follows
    a jump): a model with a unique orbit returns the same one (on the benchmark's dataset
    540 such re-solves, a sixth of the belt's CPU, moved one belt table entry)."""
    pts = ds.points
    redo, new_tasks = [], []
    for k, (((name, _), _, i), (a, z, _)) in enumerate(zip(where, results, strict=True)):
        if not (a > 0) or not z or not EFFECTS[name].branch_jumps:
            continue
        f = pts[i].amplitude_m / a
        if abs(math.log(f)) > BRANCH_LOG_GAP:
            speed, ratio, params, _ = tasks[k]
            redo.append(k)
            new_tasks.append((speed, ratio, params, {n: v * f for n, v in z.items()}))
    if not new_tasks:
        return results
    out = list(results)
    sur.simulations += len(new_tasks)
    for k, (a, z, fl) in zip(redo, run_tasks(new_tasks, client, progress=progress,
                                                    desc="diagnosis second branch"),
                             strict=True):
        y = math.log(pts[where[k][2]].amplitude_m)
        if a > 0 and fl <= STABLE_FLOQUET and abs(y - math.log(a)) < abs(
                y - math.log(out[k][0])) - BRANCH_MIN_GAIN:
            out[k] = (a, z, fl)
            sur.branch_switches += 1
    return out


#: strided effects: a skipped speed is evaluated after all when the nominal ln A there
#: departs from the straight line through its evaluated neighbours by more than this (an
#: effect's log change is interpolated in speed; it is sharp where the nominal FRC is, e.g.
#: at the TMD's anti-resonance, which a plain stride can step over)
REFINE_LOG = 0.1


def _strided(pts, idx: list[int], stride: int, nominal: np.ndarray | None = None
             ) -> list[int]:
    """Every ``stride``-th speed of each setting (and its last), refined by REFINE_LOG on
    the nominal curve."""
    if stride == 1:
        return list(idx)
    out = []
    for setting in {pts[i].setting for i in idx}:
        ii = sorted((i for i in idx if pts[i].setting == setting),
                    key=lambda i: pts[i].speed_rpm)
        keep = set(range(0, len(ii), stride)) | {len(ii) - 1}
        if nominal is not None:
            s = np.array([pts[i].speed_rpm for i in ii])
            nom = nominal[ii]
            while True:
                k = sorted(keep)
                err = np.abs(nom - np.interp(s, s[k], nom[k]))
                err[k] = 0.0
                j = int(np.argmax(err))
                if err[j] <= REFINE_LOG:
                    break
                keep.add(j)
        out += [ii[j] for j in keep]
    return sorted(out)


# -- noise floor ---------------------------------------------------------------------------

@dataclass
class NoiseModel:
    """Per-point noise of ln(amplitude): sigma_i^2 = sigma_amp^2 + (S_i sigma_speed)^2,
    S_i = d ln A / d s of the model [1/rpm], sigma_speed from the servo resolution."""

    sigma_amp: float
    sigma_speed_rpm: float
    sigma: np.ndarray
    method: str

    @property
    def floor_rms_log(self) -> float:
        return float(np.sqrt(np.mean(self.sigma ** 2)))


#: the amplitude noise is never taken below this (ln A): where the speed jitter of the servo
#: resolution explains the scatter alone (e.g. a gap from shifted nominal parameters grows
#: with the FRC's slope as jitter does), a zero amplitude noise would give the points on a
#: flat part of the FRC a sigma of ~1e-4 and let them dominate every held-out density; 0.5 %
#: is the repeatability of a displacement reading near the rig's smallest amplitudes
MIN_AMPLITUDE_SD = 0.005


def estimate_noise(ds: Dataset, residual: np.ndarray,
                   speed_resolution_rpm: float = SPEED_RESOLUTION_RPM) -> NoiseModel:
    """Noise floor from the data: repeats when present (pooled variance of ln A over
    repeats), else second differences of the nominal log residual along speed within each
    setting (a gap smooth in speed cancels, white noise does not), robust (median) and
    corrected for the known speed-jitter part; the amplitude noise at least
    MIN_AMPLITUDE_SD."""
    pts = ds.points
    p = _nominal_params(ds)
    sig_s = speed_resolution_rpm / math.sqrt(12.0)
    S = np.array([(linear_log_amplitude(q.speed_rpm + 0.25, q.ratio, p)
                   - linear_log_amplitude(q.speed_rpm - 0.25, q.ratio, p)) / 0.5 for q in pts])
    jit = (S * sig_s) ** 2
    y = np.log([q.amplitude_m for q in pts])
    groups: dict[tuple, list[int]] = {}
    for i, q in enumerate(pts):
        groups.setdefault((q.config, q.ratio, q.speed_rpm, q.direction), []).append(i)
    reps = [g for g in groups.values() if len(g) > 1]
    if reps:
        ss_, js_, dof = 0.0, 0.0, 0
        for g in reps:
            ss_ += float(np.sum((y[g] - y[g].mean()) ** 2))
            js_ += (len(g) - 1) * float(np.mean(jit[g]))
            dof += len(g) - 1
        # each repeat draws its own speed error at that point: the jitter part of the pooled
        # variance is the repeated points' own, not the mean over all points (which the
        # resonance flanks dominate)
        var_a = max((ss_ - js_) / dof, MIN_AMPLITUDE_SD ** 2)
        method = (f"pooled variance of ln(amplitude) over {len(reps)} repeated points "
                  f"({dof} degrees of freedom), minus their speed-jitter part")
    else:
        e2, gains, jparts, jw = [], [], [], []
        for setting in ds.settings():
            ii = sorted((i for i, q in enumerate(pts) if q.setting == setting),
                        key=lambda i: pts[i].speed_rpm)
            for a, b, c in zip(ii, ii[1:], ii[2:], strict=False):
                s0, s1, s2 = pts[a].speed_rpm, pts[b].speed_rpm, pts[c].speed_rpm
                w0, w2 = (s2 - s1) / (s2 - s0), (s1 - s0) / (s2 - s0)
                e2.append((residual[b] - w0 * residual[a] - w2 * residual[c]) ** 2)
                gains.append(1.0 + w0 ** 2 + w2 ** 2)
                jparts.append(jit[b] + w0 ** 2 * jit[a] + w2 ** 2 * jit[c])
                jw.append((S[b], -w0 * S[a], -w2 * S[c]))
        if not e2:
            raise ValueError("noise floor: too few points per setting (need 3 speeds)")
        e2_, g_, j_ = np.array(e2), np.array(gains), np.array(jparts)
        # The speed-jitter part of a second difference is a weighted sum of uniform variables
        # (servo resolution), not Gaussian: the median of e^2 / Var(e) is not the Gaussian
        # 0.4549 where jitter dominates (0.75 for a single uniform term), which biased
        # sigma_amp upwards. The median is calibrated by Monte Carlo of the stated noise
        # model (fixed draws: deterministic).
        rng = np.random.default_rng(12345)
        n_mc = 64
        zg = rng.standard_normal((n_mc, len(e2)))
        zu = (rng.uniform(-0.5, 0.5, (n_mc, len(e2), 3)) * speed_resolution_rpm
              * np.array(jw)[None]).sum(axis=2)

        def excess(var: float) -> float:
            tot = g_ * var + j_
            sim = (math.sqrt(var) * np.sqrt(g_) * zg + zu) ** 2 / tot
            return float(np.median(e2_ / tot)) - float(np.median(sim))

        lo, hi = MIN_AMPLITUDE_SD ** 2, 1.0
        if excess(lo) <= 0:
            var_a = lo
        else:
            for _ in range(60):                     # bisection in log space
                mid = math.sqrt(lo * hi)
                lo, hi = (mid, hi) if excess(mid) > 0 else (lo, mid)
            var_a = math.sqrt(lo * hi)
        method = (f"second differences of the nominal log residual along speed within each "
                  f"setting ({len(e2)} triples; a gap smooth in speed cancels), robust median "
                  f"fit of e^2 ~ (1 + w0^2 + w2^2) sigma_amp^2 + speed-jitter part, the "
                  f"median calibrated by Monte Carlo of that noise model; speed jitter "
                  f"uniform within the servo resolution {speed_resolution_rpm} rpm (std "
                  "res/sqrt(12)) times the linear model's d ln A / d s")
    sigma = np.sqrt(var_a + jit)
    return NoiseModel(math.sqrt(var_a), sig_s, sigma, method)
