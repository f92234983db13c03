"""Steady-state FRC points per second, with dry friction, measured side by side in one run.

    python -m benchmarks.frc_speed [--quick] [--no-auto] [--results FILE]

Curve: I = 7.2 kg, 150-250 rpm, paper parameters (d = 11 N), forcing K A cos(w t) as printed.
Accuracy is measured against a tight reference computed here: CoupledRig shooting with its
internal solver at solver_rtol = 1e-11, solver_atol = 1e-14, rtol = 1e-9 and 192 samples per
period (tests/test_steady_state.py checks CoupledRig against the independent scipy Radau oracle).
Every method must land within 1e-3 relative of it; the error each achieves is printed.

(a) co-simulated pair: MainStructure + TMDCVT through pyfmu_wrapper.master (Gauss-Seidel,
    macro step 1e-3 s), shooting on the co-simulated period map, warm-started from the
    CoupledRig orbit and Jacobian (its cost included);
(b) CoupledRig: shooting (chord Newton on the FMU period map, default settings);
(c) scipy baseline: eqs 12-13 as the independent test oracle writes them
    (tests/reference/oracle.py, absolute coordinates), integrated as a user would: solve_ivp
    LSODA, rtol 1e-8, from rest, 250 periods to settle (slowest Floquet multiplier ~0.94-0.96
    per period), amplitude read off the last period sampled at 400 points;
(d) AUTO-07p continuation of the periodic orbit in s through bifpy (transpile=True), the
    forcing made autonomous by the usual appended oscillator; reported as unavailable (with
    the reason) when bifpy / gfortran cannot run it.

Then the full Fig 6 envelope (200 inertances x 101 speeds, CoupledRig, dask LocalCluster
with 2 workers; wall time incl. the cluster start, and the workers' CPU time, which tells
what 2 otherwise idle cores would take) and the 1 -> 2 worker scaling on a 20 x 101 subset.

Timings are wall-clock: concurrent load on the same cores perturbs them, so the load averages
are printed and recorded, and the envelope's worker CPU time is reported as well. The numbers
go to docs/results/frc_speed.json (benchmarks/results.py; --quick: frc_speed.quick.json).
The last line is exactly:
speedup_coupledrig=<x> speedup_cosim=<y> ms_per_point_coupledrig=<a> ms_per_point_auto=<b>
envelope_s=<z>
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
from pyfmu_wrapper import fmus, relations
from pyfmu_wrapper.analysis import frc, sweep
from pyfmu_wrapper.analysis.steady_state import CosimOptions, SteadyStateOptions, steady_state
from tests.reference import oracle

INERTANCE_KG = 7.2
TIGHT = {"solver_rtol": 1e-11, "solver_atol": 1e-14}


def reference(speeds: np.ndarray, r: float) -> np.ndarray:
    inst = fmus.Instance("CoupledRig")
    try:
        opts = SteadyStateOptions(rtol=1e-9, samples_per_period=192)
        return np.array([steady_state(s, r, TIGHT, instance=inst, options=opts).amplitude_m
                         for s in speeds])
    finally:
        inst.free()


def timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def coupled_points(speeds: np.ndarray, r: float) -> np.ndarray:
    inst = fmus.Instance("CoupledRig")
    try:
        pts = [steady_state(s, r, instance=inst) for s in speeds]
    finally:
        inst.free()
    assert all(p.converged for p in pts)
    return np.array([p.amplitude_m for p in pts])


def cosim_points(speeds: np.ndarray, r: float) -> np.ndarray:
    cosim = CosimOptions(h=1e-3, scheme="gauss_seidel")
    pts = [steady_state(s, r, path="cosim", cosim=cosim) for s in speeds]
    assert all(p.converged for p in pts)
    return np.array([p.amplitude_m for p in pts])


# -- (c) the scipy baseline: the oracle's eqs 12-13, integrated as a user would ------------
P = oracle.PAPER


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


def scipy_points(speeds: np.ndarray) -> np.ndarray:
    return np.array([scipy_point(s, INERTANCE_KG) for s in speeds])


# -- (d) AUTO-07p through bifpy --------------------------------------------------------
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


def auto_curve(speeds: np.ndarray, r: float) -> tuple[np.ndarray, float, int] | str:
    """auto_frc at the benchmark's inertance, or the reason it could not run."""
    try:
        import bifpy  # noqa: F401
    except ImportError as exc:
        return f"bifpy not installed ({exc}); pip install bifpy==0.3.0 (needs gfortran)"
    try:
        _, overhead_s, _ = auto_frc(speeds, INERTANCE_KG, nmx=2)   # compile + start, 2 steps
        amps, wall, n = auto_frc(speeds, INERTANCE_KG)
        print(f"(d) AUTO-07p: {n} branch points in {wall:.2f} s, of which ~{overhead_s:.2f} s "
              f"tracing + Fortran compile + start: {(wall - overhead_s) / n * 1e3:.1f} ms per "
              "point without it", flush=True)
        return amps, wall, n
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"


def cpu_timed_batch(cvt_ratio: float, speeds: list[float]) -> float:
    """One sweep task (sweep.run_batch) on a worker; returns its process CPU time [s]."""
    t0 = time.process_time()
    sweep.run_batch(cvt_ratio, speeds, None, path="coupled", identifier="CoupledRig")
    return time.process_time() - t0


def cluster_client(n_workers: int):
    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0")
    return Client(cluster), cluster


def load() -> str:
    """1/5/15-minute load averages (2 cores here: above 2 means shared, slower timings)."""
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def rel_err(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a / ref - 1.0)))


# long: one linear benchmark run whose sections print their numbers in the order they run
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small grids (smoke test)")
    ap.add_argument("--results", type=Path, default=None,
                    help="where to write the numbers (default docs/results/frc_speed.json, "
                         "with --quick frc_speed.quick.json)")
    ap.add_argument("--no-auto", action="store_true", help="skip (d) AUTO-07p")
    args = ap.parse_args(argv)
    r = relations.ratio_for_inertance(INERTANCE_KG)
    n_curve = 11 if args.quick else 41
    speeds = np.linspace(150.0, 250.0, n_curve)
    sub_scipy = speeds[[n_curve // 4, n_curve // 2, (3 * n_curve) // 4]] if args.quick else \
        speeds[::8]
    sub_cosim = speeds[::5] if args.quick else speeds[::2]
    print(f"FRC at I = {INERTANCE_KG} kg, {n_curve} speeds 150-250 rpm, dry friction 11 N; "
          "timings: concurrent load on the same cores perturbs them", flush=True)
    print(f"load average at start: {load()}", flush=True)

    ref = reference(speeds, r)
    fmus.Instance("CoupledRig").free()       # warm the FMU cache outside the timings
    amp_b, t_b = timed(coupled_points, speeds, r)
    amp_a, t_a = timed(cosim_points, sub_cosim, r)
    amp_c, t_c = timed(scipy_points, sub_scipy)
    ref_a = ref[np.searchsorted(speeds, sub_cosim)]
    ref_c = ref[np.searchsorted(speeds, sub_scipy)]
    rows = {
        "cosim": (t_a / sub_cosim.size * 1e3, rel_err(amp_a, ref_a), sub_cosim.size),
        "coupledrig": (t_b / speeds.size * 1e3, rel_err(amp_b, ref), speeds.size),
        "scipy_lsoda": (t_c / sub_scipy.size * 1e3, rel_err(amp_c, ref_c), sub_scipy.size),
    }
    auto_res = "skipped (--no-auto)" if args.no_auto else auto_curve(speeds, r)
    if isinstance(auto_res, str):
        ms_auto = math.nan
        print(f"(d) AUTO-07p via bifpy: unavailable: {auto_res}")
    else:
        amp_d, t_d, n_branch = auto_res
        ms_auto = t_d / n_branch * 1e3
        rows["auto07p"] = (ms_auto, rel_err(amp_d, ref), n_branch)
    print(f"load average after the per-point timings: {load()}", flush=True)
    base = rows["scipy_lsoda"][0]
    print(f"{'method':<14}{'ms/point':>10}{'points/s':>10}{'max rel err':>13}{'points':>8}"
          f"{'x scipy':>9}")
    for name, (ms, err, n) in rows.items():
        print(f"{name:<14}{ms:>10.2f}{1e3 / ms:>10.1f}{err:>13.2e}{n:>8d}{base / ms:>9.1f}")
        if err > 1e-3:
            print(f"  WARNING: {name} misses the 1e-3 accuracy target ({err:.2e})")

    n_I = 20 if args.quick else 200
    env_speeds = np.arange(150.0, 250.0 + 1e-9, 5.0 if args.quick else 1.0)
    grid = frc.inertance_grid(n=n_I)
    sub = frc.inertance_grid(n=4 if args.quick else 20)
    scaling: dict[int, float] = {}
    cpu_ms: dict[int, float] = {}
    envelope_s = math.nan
    env_cpu_s = math.nan
    for nw in (2, 1):
        t0 = time.perf_counter()
        client, cluster = cluster_client(nw)
        start_s = time.perf_counter() - t0
        try:
            warm = sweep.run_sweep(sweep.SweepGrid([220.0], inertances_kg=[7.2] * nw),
                                   execution=sweep.Execution(client=client, progress=False,
                                                             batch_speeds=1))
            assert warm.converged.all()
            if nw == 2:
                res = sweep.run_sweep(sweep.SweepGrid(env_speeds, inertances_kg=grid),
                                      execution=sweep.Execution(
                                          client=client, batch_speeds=env_speeds.size))
                assert res.converged.all()
                envelope_s = res.wall_s + start_s
                env_cpu_s = res.cpu_s
                print(f"envelope {n_I} x {env_speeds.size} = {res.amplitude_m.size} steady "
                      f"states on 2 workers: {res.wall_s:.1f} s + {start_s:.1f} s cluster "
                      f"start = {envelope_s:.1f} s ({res.wall_s / res.amplitude_m.size * 2e3:.2f}"
                      " ms per point per core); worker CPU time "
                      f"{res.cpu_s:.1f} s = {res.cpu_s / res.amplitude_m.size * 1e3:.2f} ms per "
                      f"point, i.e. {res.cpu_s / 2 + start_s:.1f} s on 2 otherwise idle cores")
            ratios = frc.ratios_for_inertances(sub)
            t0 = time.perf_counter()
            futs = [client.submit(cpu_timed_batch, float(r), env_speeds.tolist(), pure=False)
                    for r in ratios]
            cpu = sum(f.result() for f in futs)
            scaling[nw] = time.perf_counter() - t0
            cpu_ms[nw] = cpu / (ratios.size * env_speeds.size) * 1e3
        finally:
            client.close()
            cluster.close()
    print(f"load average after the envelope and scaling runs: {load()}")
    print(f"scaling on {sub.size} x {env_speeds.size} (running cluster): 1 worker "
          f"{scaling[1]:.2f} s, 2 workers {scaling[2]:.2f} s, speed-up "
          f"{scaling[1] / scaling[2]:.2f}; CPU time per point in the workers {cpu_ms[1]:.2f} "
          f"ms (1 worker) vs {cpu_ms[2]:.2f} ms (2 workers): the wall speed-up is bounded by the "
          "CPU share the other jobs leave")
    out = {"envelope_cpu_s": env_cpu_s,
           "rows": {k: dict(zip(("ms_per_point", "max_rel_err", "points"), v, strict=True))
                    for k, v in rows.items()},
           "auto": auto_res if isinstance(auto_res, str) else "ok",
           "envelope_s": envelope_s, "envelope_points": int(res.amplitude_m.size),
           "scaling_s": scaling, "scaling_cpu_ms_per_point": cpu_ms, "quick": args.quick,
           "load_average_end": load()}
    results.write("frc_speed", out, quick=args.quick, path=args.results, argv=argv)
    print(f"speedup_coupledrig={base / rows['coupledrig'][0]:.1f} "
          f"speedup_cosim={base / rows['cosim'][0]:.1f} "
          f"ms_per_point_coupledrig={rows['coupledrig'][0]:.2f} "
          f"ms_per_point_auto={ms_auto:.2f} envelope_s={envelope_s:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
