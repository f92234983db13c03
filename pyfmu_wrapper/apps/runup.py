"""Run-up and run-down of the rig with automatic CVT ratio control.

Three FMUs are co-simulated on one communication grid t_n = n h:

    MainStructure.x                 -> CVTController.main_displacement   (m, the laser sensor)
    TMDCVT.relative_velocity        -> CVTController.tmd_relative_velocity (m/s, vibrometers)
    CVTController.cvt_ratio         -> TMDCVT.cvt_ratio                  (1)
    MainStructure <-> TMDCVT        through pyfmu_wrapper.master.CoSimPair (loop-solved)

The controller is a sampled system: at t_n it takes x(t_n) and returns the ratio applied from
t_{n+1} (no direct feed-through, so it adds no algebraic loop, only one step of delay).
The structure's speed follows MainStructure's run-up profile: constant ``speed_start_rpm``
for ``hold_s`` seconds (the controller locks there), a linear ramp to ``speed_end_rpm`` over
``duration_s`` seconds (crank phase = exact integral of the speed), then ``tail_s`` seconds at
the end speed. Every run starts on the periodic steady state at the start speed
(pyfmu_wrapper.analysis.steady_state), so no start-up transient pollutes the peak.

Three cases are compared on the same scenario:

``no_tmd``      MainStructure alone (tmd_force = 0), eq 14.
``best_fixed``  the one fixed ratio minimising the peak |x| over the whole run: a grid over the
                CVT range, refined by a bounded Brent search, each candidate run with the exact
                CoupledRig FMU (fast); the winner is then co-simulated like the others.
``adaptive``    the CVTController in the loop.

Peaks are taken from the cubic Hermite interpolant of (x, v) between communication points;
RMS values are over the whole run (hold + ramp + tail), on the communication grid.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.optimize import minimize_scalar

from .. import fmus, master
from ..analysis.steady_state import hermite_extrema, steady_state
from ..conventions import CONVENTIONS, DEFAULT, Convention, resolve, write_csv_sidecar
from ..outputs import json_text
from ..progress import progress as show_progress
from ..relations import forcing_frequency
from .controller_table import table_ratio

RATIO_TABLE_JSON = fmus.FMU_SRC / "cvt_controller" / "ratio_table.json"
DEFAULT_H = 5e-3


@dataclass(frozen=True)
class Scenario:
    """A run-up (speed_end > speed_start) or run-down of the servo speed.

    speed_start_rpm, speed_end_rpm: servo speeds [rpm]; duration_s: ramp duration [s];
    hold_s: constant speed before the ramp [s]; tail_s: constant speed after it [s];
    h: communication step [s]; controller: CVTController parameter values by name;
    structure_params, tmd_params: MainStructure / TMDCVT parameter values by name."""

    speed_start_rpm: float = 150.0
    speed_end_rpm: float = 250.0
    duration_s: float = 60.0
    hold_s: float = 5.0
    tail_s: float = 5.0
    h: float = DEFAULT_H
    controller: Mapping[str, float] = field(default_factory=dict)
    structure_params: Mapping[str, float] = field(default_factory=dict)
    tmd_params: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("speed_start_rpm", "speed_end_rpm", "duration_s", "h"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} must be a finite number > 0")
        for name in ("hold_s", "tail_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} = {value!r} must be a finite number >= 0")

    @property
    def t_end(self) -> float:
        """End of the run [s]."""
        return self.hold_s + self.duration_s + self.tail_s

    def speed(self, t: np.ndarray | float) -> np.ndarray:
        """Servo speed [rpm] at time(s) t [s] (the MainStructure run-up profile)."""
        w = np.clip((np.asarray(t, dtype=float) - self.hold_s) / self.duration_s, 0.0, 1.0)
        return self.speed_start_rpm + (self.speed_end_rpm - self.speed_start_rpm) * w

    def main_structure_params(self) -> dict[str, float]:
        """MainStructure parameters of the run-up profile (plus structure_params)."""
        p = dict(self.structure_params)
        p.update(speed_end_rpm=self.speed_end_rpm, runup_start_time=self.hold_s,
                 runup_duration=self.duration_s)
        return p

    def reversed(self) -> Scenario:
        """The same ramp in the other direction."""
        return replace(self, speed_start_rpm=self.speed_end_rpm,
                       speed_end_rpm=self.speed_start_rpm)


@dataclass
class Run:
    """One simulated run: time [s], speed [rpm], x [m], v [m/s], cvt_ratio [-] (applied)."""

    time: np.ndarray
    speed_rpm: np.ndarray
    x: np.ndarray
    v: np.ndarray
    cvt_ratio: np.ndarray | None = None
    target_ratio: np.ndarray | None = None
    estimated_speed_rpm: np.ndarray | None = None

    @property
    def peak_m(self) -> float:
        """Peak |x| [m] of the cubic Hermite interpolant of (x, v)."""
        lo, hi = hermite_extrema(self.time, self.x, self.v)
        return float(max(-lo, hi))

    @property
    def rms_m(self) -> float:
        """RMS of x [m] over the run (communication grid)."""
        return float(np.sqrt(np.mean(self.x ** 2)))

    @property
    def max_ratio_rate(self) -> float:
        """Largest |dr/dt| [1/s] of the applied ratio between communication points."""
        if self.cvt_ratio is None or self.cvt_ratio.size < 2:
            return 0.0
        return float(np.max(np.abs(np.diff(self.cvt_ratio)) / np.diff(self.time)))


def _steps(sc: Scenario) -> int:
    return int(round(sc.t_end / sc.h))


def run_no_tmd(sc: Scenario) -> Run:
    """MainStructure alone (tmd_force = 0) through the scenario, from its steady state."""
    sp = sc.main_structure_params()
    st = steady_state(sc.speed_start_rpm, None, dict(sc.structure_params))
    n_end = _steps(sc)
    rec = np.empty((n_end + 1, 3))
    with fmus.Instance("MainStructure") as inst:
        inst.initialize(dict(sp, speed_rpm=sc.speed_start_rpm, tmd_force=0.0,
                             x=st.initial_state["x"], v=st.initial_state["v"]))
        vr = [inst.vr("x"), inst.vr("v")]
        for n in range(n_end + 1):
            t = n * sc.h
            rec[n, 0] = t
            rec[n, 1:] = inst.fmu.getReal(vr)
            if n < n_end:
                inst.fmu.doStep(t, sc.h)
    t = rec[:, 0]
    return Run(t, sc.speed(t), rec[:, 1], rec[:, 2])


def _initial_state(sc: Scenario, ratio: float) -> dict[str, float]:
    p = dict(sc.structure_params)
    p.update(sc.tmd_params)
    return dict(steady_state(sc.speed_start_rpm, ratio, p).initial_state)


def run_fixed_coupled(sc: Scenario, ratio: float) -> Run:
    """Fixed ratio with the exact CoupledRig FMU (used for the best-fixed search)."""
    params = dict(sc.main_structure_params())
    params.update(sc.tmd_params)
    out = master.simulate_coupled(sc.speed_start_rpm, float(ratio), sc.t_end, sc.h,
                                  _initial_state(sc, ratio), params)
    return Run(out["time"], sc.speed(out["time"]), out["x"], out["v"], out["cvt_ratio"])


def _pair(sc: Scenario) -> master.CoSimPair:
    return master.CoSimPair(master.scheme_options(h=sc.h),
                            structure_params=sc.main_structure_params(),
                            tmd_params=dict(sc.tmd_params))


def run_fixed(sc: Scenario, ratio: float) -> Run:
    """Fixed ratio, MainStructure + TMDCVT co-simulated (pyfmu_wrapper.master)."""
    with _pair(sc) as pair:
        pair.reset(sc.speed_start_rpm, float(ratio), _initial_state(sc, ratio))
        out = pair.run(sc.t_end)
    return Run(out["time"], sc.speed(out["time"]), out["x"], out["v"], out["cvt_ratio"])


def controller_parameters(controller: Mapping[str, float] | None = None) -> dict[str, float]:
    """CVTController parameter values: the FMU's start values with ``controller`` applied."""
    p = dict(fmus.info("CVTController").parameters())
    p.update(controller or {})
    return p


def run_adaptive(sc: Scenario, progress: bool | None = False,
                 measure_tmd_velocity: bool = True, sensor_noise_m: float = 0.0,
                 seed: int = 0) -> Run:
    """The CVTController in the loop (module docstring), from the steady state at the start
    speed with the table's ratio there; the controller starts unlocked and locks during the
    hold. measure_tmd_velocity: connect TMDCVT.relative_velocity to the controller's
    tmd_relative_velocity (its energy gate); False leaves it unconnected (0).
    sensor_noise_m: standard deviation [m] of white noise added to the measured displacement
    (and, scaled by the forcing frequency, to the measured velocity), seeded by ``seed``."""
    if not (math.isfinite(sensor_noise_m) and sensor_noise_m >= 0.0):
        raise ValueError(f"sensor_noise_m = {sensor_noise_m!r} must be finite and >= 0")
    rng = np.random.default_rng(seed)
    r0 = float(table_ratio(sc.speed_start_rpm, controller_parameters(sc.controller)))
    init = _initial_state(sc, r0)
    n_end = _steps(sc)
    rec = np.empty((n_end + 1, 7))
    held = [r0]
    ctrl = fmus.Instance("CVTController")
    try:
        cp = dict(sc.controller)
        cp.setdefault("initial_cvt_ratio", r0)
        cp.setdefault("signal_lowpass", init["x"])
        ctrl.initialize(cp)
        c_in = [ctrl.vr("main_displacement"), ctrl.vr("tmd_relative_velocity")]
        c_out = [ctrl.vr(n) for n in ("cvt_ratio", "target_cvt_ratio", "estimated_speed_rpm")]
        with _pair(sc) as pair:
            pair.reset(sc.speed_start_rpm, lambda t: held[0], init)
            out = pair.run(0.0)
            x, v, r = out["x"][-1], out["v"][-1], out["cvt_ratio"][-1]
            w = out["relative_velocity"][-1]
            it = show_progress(range(n_end + 1), unit="step", enabled=progress,
                               desc=f"controller run {sc.speed_start_rpm:g}->"
                                    f"{sc.speed_end_rpm:g} rpm")
            for n in it:
                t = n * sc.h
                meas_x, meas_w = x, w
                if sensor_noise_m:
                    om = forcing_frequency(float(sc.speed(t)))
                    meas_x += sensor_noise_m * rng.standard_normal()
                    meas_w += om * sensor_noise_m * rng.standard_normal()
                ctrl.fmu.setReal(c_in, [meas_x, meas_w if measure_tmd_velocity else 0.0])
                ctrl.fmu.doStep(t, sc.h)  # fmpy raises on an error status
                cmd, target, s_est = ctrl.fmu.getReal(c_out)
                rec[n] = (t, x, v, r, cmd, target, s_est)
                if n == n_end:
                    break
                held[0] = cmd  # applied from t_{n+1}
                out = pair.run((n + 1) * sc.h)
                x, v, r = out["x"][-1], out["v"][-1], out["cvt_ratio"][-1]
                w = out["relative_velocity"][-1]
    finally:
        ctrl.free()
    t = rec[:, 0]
    return Run(t, sc.speed(t), rec[:, 1], rec[:, 2], rec[:, 3], rec[:, 5], rec[:, 6])


def best_fixed_ratio(sc: Scenario, grid: int = 15, xatol: float = 1e-3,
                     progress: bool | None = False) -> tuple[float, float]:
    """The fixed ratio [-] minimising the peak |x| [m] over the scenario and that peak, from
    CoupledRig runs: a grid of ``grid`` ratios over the CVT range, then a bounded Brent
    search between the grid neighbours of the best one (the peak is not unimodal in r)."""
    p = fmus.info("CoupledRig").parameters()
    p.update(sc.tmd_params)
    lo, hi = float(p["cvt_ratio_min"]), float(p["cvt_ratio_max"])
    ratios = np.linspace(lo, hi, grid)
    it = show_progress(ratios, desc=f"best fixed ratio {sc.speed_start_rpm:g}->"
                                    f"{sc.speed_end_rpm:g} rpm", unit="run", enabled=progress)
    peaks = np.array([run_fixed_coupled(sc, r).peak_m for r in it])
    k = int(np.argmin(peaks))
    a, b = ratios[max(k - 1, 0)], ratios[min(k + 1, grid - 1)]
    res = minimize_scalar(lambda r: run_fixed_coupled(sc, r).peak_m, bounds=(a, b),
                          method="bounded", options={"xatol": xatol})
    if res.fun < peaks[k]:
        return float(res.x), float(res.fun)
    return float(ratios[k]), float(peaks[k])


def compare(sc: Scenario, progress: bool | None = False) -> tuple[dict, dict[str, Run]]:
    """No TMD, best fixed ratio and controller on one scenario: the runup.json entry
    {"no_tmd": {peak_m, rms_m}, "best_fixed": {cvt_ratio, peak_m, rms_m},
    "adaptive": {peak_m, rms_m, max_ratio_rate}} and the runs."""
    runs = {"no_tmd": run_no_tmd(sc)}
    r_best, peak_coupled = best_fixed_ratio(sc, progress=progress)
    runs["best_fixed"] = run_fixed(sc, r_best)
    runs["adaptive"] = run_adaptive(sc, progress=progress)
    res = {
        "no_tmd": {"peak_m": runs["no_tmd"].peak_m, "rms_m": runs["no_tmd"].rms_m},
        "best_fixed": {"cvt_ratio": r_best, "peak_m": runs["best_fixed"].peak_m,
                       "rms_m": runs["best_fixed"].rms_m,
                       "peak_m_coupled_rig": peak_coupled},
        "adaptive": {"peak_m": runs["adaptive"].peak_m, "rms_m": runs["adaptive"].rms_m,
                     "max_ratio_rate": runs["adaptive"].max_ratio_rate},
    }
    res["adaptive"]["peak_m_coupled_rig"] = replay_coupled(sc, runs["adaptive"]).peak_m
    res["peak_reduction_vs_best_fixed"] = res["best_fixed"]["peak_m"] / res["adaptive"]["peak_m"]
    return res, runs


def replay_coupled(sc: Scenario, run: Run) -> Run:
    """The exact CoupledRig driven by the same applied ratio sequence as ``run`` (held per
    step): measures the co-simulation error of the adaptive run."""
    assert run.cvt_ratio is not None
    ratios = run.cvt_ratio
    h = sc.h

    def r_of_t(t: float) -> float:
        return float(ratios[min(int(round(t / h)), ratios.size - 1)])

    params = dict(sc.main_structure_params())
    params.update(sc.tmd_params)
    out = master.simulate_coupled(sc.speed_start_rpm, r_of_t, sc.t_end, h,
                                  _initial_state(sc, float(ratios[0])), params)
    return Run(out["time"], sc.speed(out["time"]), out["x"], out["v"], out["cvt_ratio"])


def running_envelope(run: Run, periods: float = 1.0) -> np.ndarray:
    """max |x| [m] over the last ``periods`` forcing periods at each point (the local
    amplitude, for plots against speed)."""
    T = 60.0 / np.maximum(run.speed_rpm, 1e-9)
    out = np.empty_like(run.x)
    ax = np.abs(run.x)
    j = 0
    for i in range(ax.size):
        while run.time[i] - run.time[j] > periods * T[i]:
            j += 1
        out[i] = ax[j:i + 1].max()
    return out


def steady_envelope() -> dict[str, list[float]]:
    """The steady-state optimum of the envelope sweep (ratio_table.json): speed_rpm,
    cvt_ratio, amplitude_m."""
    data = json.loads(RATIO_TABLE_JSON.read_text())
    return {k: data[k] for k in ("speed_rpm", "cvt_ratio", "amplitude_m")}


def write_outputs(out_dir: Path, results: dict, runs: dict[str, dict[str, Run]],
                  scenario: Scenario, decimate: int = 4,
                  convention: Convention | None = None) -> list[Path]:
    """runup.json (the summary per direction and case), runup_details.json (everything, with the
    scenario and the CoupledRig replays), runup_<dir>.csv with runup_<dir>.json stating its
    convention, and the two plots (PNG). ``convention``: the excitation amplitude the runs
    were simulated with (default: the convention of the scenario's crank_amplitude)."""
    conv = convention or _scenario_convention(scenario)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    keys = {"no_tmd": ("peak_m", "rms_m"), "best_fixed": ("cvt_ratio", "peak_m", "rms_m"),
            "adaptive": ("peak_m", "rms_m", "max_ratio_rate")}
    summary = {d: {case: {k: res[case][k] for k in ks} for case, ks in keys.items()}
               for d, res in results.items()}
    summary = conv.fields() | summary
    p = out_dir / "runup.json"
    p.write_text(json_text(summary, indent=1) + "\n")
    written.append(p)
    doc = conv.fields() | dict(results)
    sc = asdict(scenario)
    doc["scenario"] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in sc.items()}
    p = out_dir / "runup_details.json"
    p.write_text(json_text(doc, indent=1) + "\n")
    written.append(p)
    for d, rs in runs.items():
        cols = {"time_s": rs["no_tmd"].time, "speed_rpm": rs["no_tmd"].speed_rpm}
        for name, run in rs.items():
            cols[f"x_{name}_m"] = run.x
        cols["ratio_adaptive"] = rs["adaptive"].cvt_ratio
        cols["target_ratio_adaptive"] = rs["adaptive"].target_ratio
        cols["estimated_speed_rpm"] = rs["adaptive"].estimated_speed_rpm
        p = out_dir / f"runup_{d}.csv"
        arr = np.column_stack(list(cols.values()))[::decimate]
        np.savetxt(p, arr, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")
        written += [p, write_csv_sidecar(p, conv, {"direction": d, "decimate": decimate})]
    written += plot(out_dir, results, runs, conv)
    return written


def _scenario_convention(sc: Scenario) -> Convention:
    a = sc.structure_params.get("crank_amplitude")
    for conv in CONVENTIONS.values():
        if a is None and conv.name == DEFAULT or a == conv.crank_amplitude_m:
            return conv
    return resolve(None, a)


def direction_cue(ax, run: Run, y_frac: float = 0.06, color: str = "0.25") -> None:
    """An arrow along the speed axis in the direction the speed was swept (matplotlib
    axes ``ax``, arrow at ``y_frac`` of the axes height)."""
    s0, s1 = float(run.speed_rpm[0]), float(run.speed_rpm[-1])
    text = "run-up: speed rising" if s1 > s0 else "run-down: speed falling"
    lo, hi = sorted((s0, s1))
    a, b = (lo + 0.62 * (hi - lo), lo + 0.92 * (hi - lo))
    start, end = (a, b) if s1 > s0 else (b, a)
    ax.annotate("", xy=(end, y_frac), xytext=(start, y_frac), xycoords=("data", "axes fraction"),
                textcoords=("data", "axes fraction"),
                arrowprops={"arrowstyle": "-|>", "lw": 1.8, "color": color})
    ax.text(0.5 * (a + b), y_frac + 0.03, text, transform=ax.get_xaxis_transform(),
            ha="center", va="bottom", fontsize=8, color=color)


def plot(out_dir: Path, results: dict, runs: dict[str, dict[str, Run]],
         convention: Convention | None = None) -> list[Path]:
    """runup_displacement.png (x and its envelope vs speed) and runup_ratio.png (ratio
    command vs speed with the steady-state optimum), both titled with the convention and
    with an arrow in the sweep direction. The steady-state envelope (ratio_table.json,
    computed with A as printed) is drawn in the displacement plot only for as_printed."""
    conv = convention or CONVENTIONS[DEFAULT]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .. import plots

    env = steady_envelope()
    colors = {"no_tmd": "0.6", "best_fixed": "tab:blue", "adaptive": "tab:red"}
    labels = {"no_tmd": "no TMD", "best_fixed": "best fixed ratio", "adaptive": "controller"}
    fig, axes = plt.subplots(len(runs), 1, figsize=(9, 4.2 * len(runs)), squeeze=False)
    for ax, (d, rs) in zip(axes[:, 0], runs.items(), strict=True):
        for name, run in rs.items():
            ax.plot(run.speed_rpm, run.x * 1e3, color=colors[name], lw=0.3, alpha=0.5)
            r = results[d][name]
            extra = f", r = {r['cvt_ratio']:.3f}" if name == "best_fixed" else ""
            ax.plot(run.speed_rpm, running_envelope(run) * 1e3, color=colors[name], lw=1.5,
                    label=f"{labels[name]}{extra}: peak {r['peak_m'] * 1e3:.1f} mm")
        if conv.name == DEFAULT:
            ax.plot(env["speed_rpm"], np.array(env["amplitude_m"]) * 1e3, "k--", lw=1,
                    label="steady-state envelope (best ratio at each speed)")
        ax.set_ylim(-1.15 * results[d]["best_fixed"]["peak_m"] * 1e3,
                    1.6 * results[d]["best_fixed"]["peak_m"] * 1e3)
        ax.set_xlabel("servo speed s [rpm]")
        ax.set_ylabel("main-mass displacement x [mm]")
        ax.set_title(f"run-{d}: x (thin) and its envelope over one period (thick); "
                     f"{conv.label}", fontsize=10)
        ax.legend(fontsize=8, loc="upper left")
        ax.grid(alpha=0.3)
        direction_cue(ax, rs["adaptive"])
    fig.tight_layout()
    p1 = out_dir / "runup_displacement.png"
    plots.save(fig, p1, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4.5))
    styles = {"up": "tab:red", "down": "tab:purple"}
    for d, rs in runs.items():
        run = rs["adaptive"]
        ax.plot(run.speed_rpm, run.cvt_ratio, color=styles.get(d, "k"), lw=1.2,
                label=f"controller command, run-{d}")
        ax.axhline(results[d]["best_fixed"]["cvt_ratio"], color=styles.get(d, "k"), lw=0.8,
                   ls=":", label=f"best fixed ratio, run-{d}")
    ax.plot(env["speed_rpm"], env["cvt_ratio"], "k--", marker=".", lw=1,
            label="steady-state optimum (envelope sweep, A as printed)")
    for k, (d, rs) in enumerate(runs.items()):
        direction_cue(ax, rs["adaptive"], y_frac=0.06 + 0.12 * k, color=styles.get(d, "k"))
    ax.set_title(f"CVT ratio command; {conv.label}", fontsize=10)
    ax.set_xlabel("servo speed s [rpm]")
    ax.set_ylabel("CVT ratio r [-]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    p2 = out_dir / "runup_ratio.png"
    plots.save(fig, p2, dpi=120)
    plt.close(fig)
    return [p1, p2]


def scenario_pair(duration_s: float = 60.0, h: float = DEFAULT_H,
                  controller: Mapping[str, float] | None = None,
                  lo_rpm: float = 150.0, hi_rpm: float = 250.0,
                  hold_s: float = 5.0, tail_s: float = 5.0) -> dict[str, Scenario]:
    """{"up": lo -> hi, "down": hi -> lo} scenarios [rpm, s]."""
    up = Scenario(lo_rpm, hi_rpm, duration_s, hold_s, tail_s, h, dict(controller or {}))
    return {"up": up, "down": up.reversed()}


def run_all(scenarios: Mapping[str, Scenario], progress: bool | None = False,
            on_done: Callable[[str], None] | None = None
            ) -> tuple[dict, dict[str, dict[str, Run]]]:
    """compare() for each named scenario: (results by name, runs by name)."""
    results, runs = {}, {}
    for name, sc in scenarios.items():
        results[name], runs[name] = compare(sc, progress=progress)
        if on_done:
            on_done(name)
    return results, runs
