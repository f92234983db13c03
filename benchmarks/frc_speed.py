"""FRC cost and accuracy, every method on the same speeds, measured side by side in one run.

    python -m benchmarks.frc_speed [--quick] [--no-auto] [--results FILE]

Curve: I = 7.2 kg, 101 speeds 150-250 rpm (--quick: 11), paper parameters (d = 11 N),
CoupledRig unless stated. Rows (wall and CPU seconds per requested speed; CPU =
time.process_time of this process, which runs every row serially):

- pointwise: CoupledRig, an independent shooting solve per speed (analysis.frc.frc_points);
- continuation: CoupledRig, one pseudo-arclength branch (analysis.continuation.continue_frc)
  with the Floquet multipliers at every point; the flow is the period map's own where it has
  sensitivities, else forward differences (``flow`` in the result says which);
- cosim continuation: the same on the co-simulated MainStructure + TMDCVT pair
  (Gauss-Seidel, macro step 1e-3 s, the master's native loop) on the same speeds, the
  Newton Jacobian and multipliers from CoupledRig's variational flow (CosimOptions.jacobian
  "coupled", the default), and in a second row from forward differences of the co-simulated
  map on the branch of its piecewise-smooth macro-step map ("differences"); a requested
  speed a row leaves out (no orbit of the discrete map there within the tolerance) is
  counted;
- scipy brute force: tests/reference/oracle.py's eqs 12-13, solve_ivp LSODA rtol 1e-8 from
  rest, 250 periods to settle, amplitude from the last period (every 10th speed);
- scipy shooting: Newton with a forward-difference monodromy (one period per state) on a
  solve_ivp LSODA (rtol 1e-8, atol 1e-11) period map of the oracle's equations, each speed
  started from the previous speed's orbit (the first from the linear steady state), until
  the scaled Newton step is below 1e-7 — what a competent scipy user writes;
- AUTO-07p continuation of the periodic orbit through bifpy (per requested speed, Fortran
  compile included), or reported unavailable with the reason.

Accuracy: every row against the independent scipy oracle (Radau, rtol 1e-12, atol 1e-15,
shooting refined from the continuation's orbit, amplitude from the cubic Hermite
interpolant of 400 samples) at every 10th speed (--quick: 3 speeds); max_rel_err on the last
line is the larger of the two CoupledRig rows' errors.

Envelope: Fig 6's 200 inertances x 101 speeds = 20,200 steady states by continuation (one
branch per inertance), dask LocalCluster with 2 workers (analysis.sweep); wall seconds incl.
the cluster start and the workers' CPU seconds.

Timings on shared cores are perturbed by concurrent load; the load averages are printed and
recorded. The numbers go to docs/results/frc_speed.json (--quick: frc_speed.quick.json).
The last line is exactly:
ms_cpu_continuation=<a> ms_cpu_pointwise=<b> ms_cpu_scipy_shooting=<c> ms_per_speed_auto=<d>
envelope_cpu_s=<e> envelope_s=<f> max_rel_err=<g>
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks import results
from pyfmu_wrapper import cosim_kernel, fmus, relations
from pyfmu_wrapper.analysis import frc, sweep
from pyfmu_wrapper.analysis.continuation import continue_frc
from pyfmu_wrapper.analysis.period_map import FmuPeriodMap
from pyfmu_wrapper.analysis.steady_state import CosimOptions, half_peak_to_peak
from tests.reference import oracle

INERTANCE_KG = 7.2
P = oracle.PAPER


def timed(fn, *args, **kw):
    """(result, wall s, CPU s of this process and its children)."""
    c0 = _cpu()
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0, _cpu() - c0


def _cpu() -> float:
    t = os.times()
    return time.process_time() + t.children_user + t.children_system


def pointwise(speeds: np.ndarray, r: float) -> np.ndarray:
    pts = frc.frc_points(speeds, r)
    assert all(p.converged for p in pts)
    return np.array([p.amplitude_m for p in pts])


def continuation(speeds: np.ndarray, r: float, path: str = "coupled",
                 jacobian: str = "coupled"):
    cosim = (CosimOptions(h=1e-3, scheme="gauss_seidel", jacobian=jacobian)
             if path == "cosim" else None)
    res = continue_frc(speeds, r, path=path, cosim=cosim)
    assert res.complete
    if path != "cosim":          # the co-simulated map may leave out a speed in a switch gap
        assert len(res.first()) == speeds.size
    return res


def flow_kind() -> str:
    return "sensitivities" if hasattr(FmuPeriodMap, "flow") else "forward differences"


# -- scipy: the oracle's equations ------------------------------------------------------

def _abs_state(z: np.ndarray) -> np.ndarray:
    """(x, v, u, u') -> the oracle's absolute (x, x', y, y')."""
    return np.array([z[0], z[1], z[0] + z[2], z[1] + z[3]])


def scipy_point(s_rpm: float, I: float, periods: int = 250, n_last: int = 400) -> float:
    from scipy.integrate import solve_ivp

    rhs, _ = oracle.rig_rhs(s_rpm, oracle.ratio_for(I))
    T = 60.0 / s_rpm
    t_last = np.linspace((periods - 1) * T, periods * T, n_last)
    sol = solve_ivp(rhs, (0.0, periods * T), [0.0, 0.0, 0.0, 0.0], method="LSODA",
                    rtol=1e-8, atol=1e-11, t_eval=t_last)
    if not sol.success:
        raise RuntimeError(sol.message)
    x = sol.y[0]
    return 0.5 * float(x.max() - x.min())


def _linear_start(s_rpm: float, r: float) -> np.ndarray:
    X, Y = oracle.linear_response(s_rpm, r)
    w = oracle.omega(s_rpm)
    return np.array([X.real, -w * X.imag, Y.real, -w * Y.imag])


def _period(rhs, jac, T: float, z: np.ndarray, method: str, rtol: float, atol: float,
            n: int | None = None):
    from scipy.integrate import solve_ivp

    kw = {"jac": jac} if method == "Radau" else {}
    t_eval = None if n is None else np.linspace(0.0, T, n)
    sol = solve_ivp(rhs, (0.0, T), list(z), method=method, rtol=rtol, atol=atol,
                    t_eval=t_eval, **kw)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol


def _amplitude(sol) -> float:
    return half_peak_to_peak(sol.t, sol.y[0], sol.y[1])[0]


def shoot(s_rpm: float, r: float, z: np.ndarray, method: str = "LSODA", rtol: float = 1e-8,
          atol: float = 1e-11, tol: float = 1e-7, jac_rtol: float | None = None,
          max_iter: int = 20) -> tuple[np.ndarray, float]:
    """Newton shooting on the oracle's period map; returns (orbit start, amplitude)."""
    rhs, jac = oracle.rig_rhs(s_rpm, r)
    T = 60.0 / s_rpm
    X, Y = oracle.linear_response(s_rpm, r)
    w = oracle.omega(s_rpm)
    scale = np.array([abs(X), w * abs(X), abs(Y), w * abs(Y)])

    def pmap(z0, rt=rtol):
        return _period(rhs, jac, T, z0, method, rt, atol).y[:, -1]

    J = None
    for _ in range(max_iter):
        pz = pmap(z)
        if J is None:
            jr = rtol if jac_rtol is None else jac_rtol
            J = np.empty((4, 4))
            for j in range(4):
                dz = np.zeros(4)
                dz[j] = 1e-6 * scale[j]
                J[:, j] = (pmap(z + dz, jr) - pmap(z, jr)) / dz[j] if jac_rtol else \
                    (pmap(z + dz) - pz) / dz[j]
        step = -np.linalg.solve(J - np.eye(4), pz - z)
        z = z + step
        if np.max(np.abs(step / scale)) < tol:
            break
    sol = _period(rhs, jac, T, z, method, rtol, atol, n=400)
    return z, _amplitude(sol)


def scipy_shooting(speeds: np.ndarray, I: float) -> np.ndarray:
    r = oracle.ratio_for(I)
    z = _linear_start(float(speeds[0]), r)
    out = []
    for s in speeds:
        z, a = shoot(float(s), r, z)
        out.append(a)
    return np.array(out)


def oracle_reference(speeds: np.ndarray, starts: list[np.ndarray]) -> np.ndarray:
    """Radau rtol 1e-12 shooting (chord Newton, Jacobian at rtol 1e-9) from given starts."""
    r = oracle.ratio_for(INERTANCE_KG)
    return np.array([shoot(float(s), r, _abs_state(z0), method="Radau", rtol=1e-12,
                           atol=1e-15, tol=1e-11, jac_rtol=1e-9)[1]
                     for s, z0 in zip(speeds, starts, strict=True)])


# -- AUTO-07p through bifpy --------------------------------------------------------
def auto_frc(speeds: np.ndarray, I: float, ntst: int = 200, downward: bool = True,
             nmx: int = 2000) -> tuple[np.ndarray, float, int]:
    """Continue the periodic orbit of eqs 12-13 in s [rpm] with AUTO-07p (bifpy, transpile=
    True, exact Jacobian by AUTO_JACOBIAN). The forcing is made autonomous by appending the
    oscillator p' = p + w q - p (p^2 + q^2), q' = -w p + q - q (p^2 + q^2), whose attracting
    cycle is p = sin(w t), q = cos(w t); the force is K A q. Starts 2 rpm above the top speed
    from the linear orbit and continues downward (from below, at 148 rpm, where dry friction
    makes the linear orbit a poor start, AUTO-07p terminates abnormally at the first step);
    user points (UZR) at ``speeds`` give the amplitudes (max x over the mesh, = half
    peak-to-peak by half-wave symmetry). The vector field is written out here because bifpy
    traces it into Fortran (the oracle's closure cannot be traced); its parameters, damping
    and linear start orbit are the oracle's. Returns (amplitudes, wall s incl. the Fortran
    compile, points on the branch)."""
    from bifpy import auto

    M, K, C, A, m, k, d, sig = (P[q] for q in ("M", "K", "C", "A", "m", "k", "d", "sigma"))
    r = oracle.ratio_for(I)
    c = oracle.damping(r)
    minv = np.linalg.inv(np.array([[M + I, -I], [-I, m + I]]))

    def func(u, par):
        x, vx, y, vy, p, q = (u[i] for i in range(6))
        w = par[0] * math.pi / 30.0
        g = k * (x - y) + c * (vx - vy) + d * 2 / math.pi * np.arctan(sig * (vx - vy))
        f1 = K * A * q - 7 * K * x - C * vx - g
        rr = p * p + q * q
        return [vx, minv[0, 0] * f1 + minv[0, 1] * g, vy, minv[1, 0] * f1 + minv[1, 1] * g,
                p + w * q - p * rr, -w * p + q - q * rr]

    s0 = float(speeds.max()) + 2.0 if downward else float(speeds.min()) - 2.0
    w0 = oracle.omega(s0)
    X, Y = oracle.linear_response(s0, r)                  # the d = 0 orbit as the start

    def stpnt(u, par, t):
        cs, sn = np.cos(2 * math.pi * t), np.sin(2 * math.pi * t)
        u[0] = X.real * cs - X.imag * sn
        u[1] = -w0 * (X.real * sn + X.imag * cs)
        u[2] = Y.real * cs - Y.imag * sn
        u[3] = -w0 * (Y.real * sn + Y.imag * cs)
        u[4] = sn
        u[5] = cs
        par[0] = s0
        par[10] = 2 * math.pi / w0

    settings = dict(ips=auto.IPS_PERIODIC_ORBIT, ndim=6, npar=11, ntst=ntst, ncol=4, iad=3,
                    isp=0, ilp=0, nmx=nmx, npr=100000, ds=-0.05 if downward else 0.05,
                    dsmin=1e-6, dsmax=2.0,
                    rl0=float(speeds.min()) - 1.0, rl1=float(speeds.max()) + 3.0, a0=0.0, a1=1e9,
                    epsl=1e-7, epsu=1e-7, epss=1e-5, itmx=8, nwtn=3, itnw=7, jac=1, iplt=0)
    t0 = time.perf_counter()
    res = auto.run(func, stpnt, settings, icu=[1, 11], jac=auto.AUTO_JACOBIAN,
                   transpile=True, uzr={1: [float(v) for v in speeds]})
    wall = time.perf_counter() - t0
    pts = [pt for br in res.branches for pt in br.points]
    user = [(float(pt.parameters[0]), float(pt.state[0])) for pt in pts
            if pt.point_type == auto.PointType.USER_SPECIFIED_VALUE]
    amps = np.array([next((a for s, a in user if abs(s - v) < 1e-3), math.nan)
                     for v in speeds])
    if nmx < 10:
        return amps, wall, len(pts)                   # overhead probe: no branch wanted
    if np.isnan(amps).any():
        missing = speeds[np.isnan(amps)]
        raise RuntimeError(f"AUTO-07p branch did not reach s = {missing[:5]} rpm "
                           f"({len(pts)} points; last type {pts[-1].point_type})")
    return amps, wall, len(pts)


def auto_curve(speeds: np.ndarray) -> tuple[np.ndarray, float, float, int] | str:
    """auto_frc at the benchmark's inertance: (amplitudes, wall s, CPU s, branch points),
    or the reason it could not run."""
    try:
        import bifpy  # noqa: F401
    except ImportError as exc:
        return f"bifpy not installed ({exc}); pip install bifpy==0.3.0 (needs gfortran)"
    try:
        (amps, wall, n), _, cpu = timed(auto_frc, speeds, INERTANCE_KG)
        return amps, wall, cpu, n
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"


def load() -> str:
    """1/5/15-minute load averages (2 cores here: above 2 means shared, slower timings)."""
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def rel_err(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a / ref - 1.0)))


def envelope(n_I: int, speeds: np.ndarray) -> tuple[float, float, int]:
    """(wall s incl. cluster start, worker CPU s, points) of the Fig 6 envelope."""
    t0 = time.perf_counter()
    res = sweep.run_sweep(sweep.SweepGrid(speeds, inertances_kg=frc.inertance_grid(n=n_I)),
                          execution=sweep.Execution(n_workers=2, batch_speeds=speeds.size),
                          method="continuation")
    wall = time.perf_counter() - t0
    assert res.converged.all()
    return wall, res.cpu_s, int(res.amplitude_m.size)


def plot(doc: dict, path: Path) -> Path:
    """Bar chart of CPU ms per requested speed per row (log scale), max rel err annotated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(doc["rows"])
    ms = [doc["rows"][k]["ms_cpu_per_speed"] for k in names]
    err = [doc["rows"][k]["max_rel_err"] for k in names]
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.barh(names, ms, color="C0")
    for i, (m, e) in enumerate(zip(ms, err, strict=True)):
        ax.text(m, i, f"  {m:.3g} ms, err {e:.1e}", va="center", fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("CPU ms per requested speed (I = 7.2 kg, 150-250 rpm)")
    ax.set_title(f"FRC cost; envelope 20,200 states: {doc['envelope_cpu_s']:.0f} s CPU, "
                 f"{doc['envelope_s']:.0f} s wall", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# long: one linear benchmark run whose sections print their numbers in the order they run
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small grids (smoke test)")
    ap.add_argument("--results", type=Path, default=None,
                    help="where to write the numbers (default docs/results/frc_speed.json, "
                         "with --quick frc_speed.quick.json)")
    ap.add_argument("--no-auto", action="store_true", help="skip AUTO-07p")
    args = ap.parse_args(argv)
    r = relations.ratio_for_inertance(INERTANCE_KG)
    n = 11 if args.quick else 101
    speeds = np.linspace(150.0, 250.0, n)
    every = 5 if args.quick else 10
    sub = speeds[::every]
    print(f"FRC at I = {INERTANCE_KG} kg, {n} speeds 150-250 rpm, dry friction 11 N; "
          f"continuation flow: {flow_kind()}; load average at start: {load()}", flush=True)
    fmus.Instance("CoupledRig").free()       # warm the FMU cache outside the timings
    rows: dict[str, dict] = {}

    def row(name: str, amps: np.ndarray, wall: float, cpu: float, at: np.ndarray) -> None:
        rows[name] = {"speeds": int(at.size), "ms_wall_per_speed": wall / at.size * 1e3,
                      "ms_cpu_per_speed": cpu / at.size * 1e3, "amplitude_m": amps}
        print(f"  {name:<22} {at.size:>4} speeds  {wall / at.size * 1e3:9.2f} ms wall "
              f"{cpu / at.size * 1e3:9.2f} ms CPU per speed", flush=True)

    amp, w, c = timed(pointwise, speeds, r)
    row("coupledrig_pointwise", amp, w, c, speeds)
    res, w, c = timed(continuation, speeds, r)
    row("coupledrig_continuation", res.amplitude_m, w, c, speeds)
    cont = res
    rows["coupledrig_continuation"].update(
        branch_points=len(res.branch), periods_per_speed=res.evaluations / n,
        all_stable=bool(res.stable.all()), bifurcations=len(res.bifurcations))
    for name, jac in (("cosim_continuation", "coupled"),
                      ("cosim_continuation_differences", "differences")):
        cres, w, c = timed(continuation, speeds, r, "cosim", jac)
        row(name, cres.amplitude_m, w, c, speeds)
        rows[name].update(
            jacobian=jac, complete=bool(cres.complete), periods_per_speed=cres.evaluations / n,
            speeds_left_out=int(np.isnan(cres.amplitude_m).sum()),
            native_loop=cosim_kernel.load() is not None,
            ratio_to_coupledrig_continuation=rows[name]["ms_cpu_per_speed"]
            / rows["coupledrig_continuation"]["ms_cpu_per_speed"])
        print(f"    {rows[name]['ratio_to_coupledrig_continuation']:.1f}x CoupledRig "
              f"continuation's CPU, {cres.evaluations / n:.1f} periods per speed, "
              f"{rows[name]['speeds_left_out']} speed(s) left out", flush=True)
    amp, w, c = timed(lambda: np.array([scipy_point(s, INERTANCE_KG) for s in sub]))
    row("scipy_brute_force", amp, w, c, sub)
    amp, w, c = timed(scipy_shooting, speeds, INERTANCE_KG)
    row("scipy_shooting", amp, w, c, speeds)
    auto_res = "skipped (--no-auto)" if args.no_auto else auto_curve(speeds)
    if isinstance(auto_res, str):
        print(f"  AUTO-07p via bifpy: unavailable: {auto_res}", flush=True)
        ms_auto = math.nan
    else:
        amp, w, c, nb = auto_res
        row("auto07p", amp, w, c, speeds)
        rows["auto07p"]["branch_points"] = nb
        ms_auto = rows["auto07p"]["ms_wall_per_speed"]
    print(f"load average after the FRC rows: {load()}", flush=True)

    # accuracy against the independent oracle at rtol 1e-12
    starts = [np.array(list(p.state.values())[:4]) for p in cont.first()]
    idx = np.arange(0, n, every)
    ref, w_ref, _ = timed(oracle_reference, speeds[idx], [starts[i] for i in idx])
    print(f"oracle reference (Radau rtol 1e-12) at {idx.size} speeds: {w_ref:.1f} s",
          flush=True)
    ref_at = dict(zip(speeds[idx].tolist(), ref.tolist(), strict=True))
    print(f"{'row':<24}{'ms CPU/speed':>13}{'ms wall/speed':>14}{'max rel err':>13}")
    for name, d in rows.items():
        at = speeds if d["speeds"] == n else sub
        amps = np.asarray(d.pop("amplitude_m"))
        pick = [i for i, s in enumerate(at) if float(s) in ref_at]
        d["max_rel_err"] = rel_err(amps[pick], np.array([ref_at[float(at[i])] for i in pick]))
        print(f"{name:<24}{d['ms_cpu_per_speed']:>13.2f}{d['ms_wall_per_speed']:>14.2f}"
              f"{d['max_rel_err']:>13.2e}")

    n_I = 10 if args.quick else 200
    env_speeds = speeds
    env_s, env_cpu, env_pts = envelope(n_I, env_speeds)
    print(f"envelope {n_I} x {env_speeds.size} = {env_pts} steady states (continuation, 2 "
          f"workers): {env_s:.1f} s wall incl. cluster start, {env_cpu:.1f} s worker CPU; "
          f"load average {load()}", flush=True)
    a = rows["coupledrig_continuation"]["ms_cpu_per_speed"]
    b = rows["coupledrig_pointwise"]["ms_cpu_per_speed"]
    c = rows["scipy_shooting"]["ms_cpu_per_speed"]
    g = max(d["max_rel_err"] for k, d in rows.items()
            if k in ("coupledrig_continuation", "coupledrig_pointwise"))
    out = {"rows": rows, "flow": flow_kind(), "auto": auto_res if isinstance(auto_res, str)
           else "ok", "envelope_s": env_s, "envelope_cpu_s": env_cpu,
           "envelope_points": env_pts, "reference_speeds": speeds[idx].tolist(),
           "quick": args.quick, "load_average_end": load()}
    written = results.write("frc_speed", out, quick=args.quick, path=args.results, argv=argv)
    plot(out, Path(written).with_suffix(".png"))
    print(f"ms_cpu_continuation={a:.3f} ms_cpu_pointwise={b:.3f} "
          f"ms_cpu_scipy_shooting={c:.3f} ms_per_speed_auto={ms_auto:.3f} "
          f"envelope_cpu_s={env_cpu:.1f} envelope_s={env_s:.1f} max_rel_err={g:.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
