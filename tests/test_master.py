"""Co-simulation master (pyfmu_wrapper.master) against CoupledRig and the analytic linear
steady state; loop convergence; schedules; the communication grid; bad arguments; the
example script and the `rig` verb."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pyfmu_wrapper import cli, master, relations
from tests.reference import oracle

REPO = Path(__file__).resolve().parent.parent
R72 = None


def ratio72() -> float:
    global R72
    if R72 is None:
        R72 = relations.ratio_for_inertance(7.2)
    return R72


# Tolerance on max |x_cosim - x_CoupledRig| over 4 s from rest at 220 rpm, I = 7.2 kg, at each
# scheme's default step, relative to the reference amplitude max |x| (~7e-3 m). Measured:
# 0.07-0.11 % of the amplitude (jacobi 8.3e-4, gauss_seidel 1.05e-3, iterative 6.6e-4);
# the tolerance leaves a margin of ~5 for other platforms' rounding.
REL_TOL_X = 0.005


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    return master.simulate_coupled(220.0, ratio72(), 4.0, 1e-3)


@pytest.mark.parametrize("scheme", master.SCHEMES)
def test_scheme_default_matches_coupledrig(scheme: str, reference: dict) -> None:
    h = master.DEFAULT_STEP[scheme]
    co = master.cosimulate(220.0, ratio72(), 4.0, master.scheme_options(scheme, h=h))
    stride = int(round(h / 1e-3))
    assert np.allclose(co["time"], reference["time"][::stride], rtol=0, atol=1e-12)
    amp = np.max(np.abs(reference["x"]))
    err = np.max(np.abs(co["x"] - reference["x"][::stride]))
    assert err <= REL_TOL_X * amp, f"{scheme}: error {err:.3e} m vs amplitude {amp:.3e} m"
    # the force and acceleration are the loop-solved coupling values, consistent with CoupledRig
    f_amp = np.max(np.abs(reference["relative_force"]))
    f_err = np.max(np.abs(co["relative_force"] - reference["relative_force"][::stride]))
    assert f_err <= 0.01 * f_amp


def test_no_coupling_iteration_is_worse(reference: dict) -> None:
    """Holding the inputs (order 0) must be clearly less accurate than the default order 2:
    the input derivatives are used and matter."""
    h = 4e-3
    errs = {}
    for p in (0, 2):
        co = master.cosimulate(220.0, ratio72(), 4.0,
                               master.JacobiOptions(h=h, extrapolation=p))
        errs[p] = np.max(np.abs(co["x"] - reference["x"][::4]))
    assert errs[2] * 10 < errs[0], errs


@pytest.mark.parametrize("scheme", master.SCHEMES)
def test_observed_order_three_without_friction(scheme: str) -> None:
    """d = 0 (no friction jumps): quadratic input polynomials (fmi2SetRealInputDerivatives
    orders 1 and 2) give third order in h for every scheme (measured 3.00)."""
    r = ratio72()
    ref = master.simulate_coupled(220.0, r, 2.0, 1e-3, params={"friction_force": 0.0})
    errs = []
    tight = {"tol": 1e-8} if scheme == "iterative" else {}
    for h in (4e-3, 2e-3):
        co = master.cosimulate(220.0, r, 2.0, master.scheme_options(scheme, h=h, **tight),
                               tmd_params={"friction_force": 0.0})
        errs.append(np.max(np.abs(co["x"] - ref["x"][::int(round(h / 1e-3))])))
    assert 2.7 <= math.log2(errs[0] / errs[1]) <= 3.3, errs


def test_substeps_at_friction_reversals_help(reference: dict) -> None:
    """Redoing the steps that contain a relative-velocity reversal as sub-steps must reduce
    the error of the iterative scheme (measured 2.5x at h = 4 ms)."""
    errs = {m: np.max(np.abs(master.cosimulate(220.0, ratio72(), 4.0,
                                               master.IterativeOptions(h=4e-3, refine=m))["x"]
                             - reference["x"][::4]))
            for m in (1, 8)}
    assert 1.5 * errs[8] < errs[1], errs


def test_widened_cvt_range() -> None:
    """Fig 7's widened ratio range (r_max = 2.48, I = 19.5 kg): loop gain 0.067, still
    within the default tolerance of CoupledRig."""
    p = {"cvt_ratio_max": 2.48}
    ref = master.simulate_coupled(200.0, 2.48, 3.0, 1e-3, params=p)
    co = master.cosimulate(200.0, 2.48, 3.0, tmd_params=p)
    stride = int(round(master.DEFAULT_H / 1e-3))
    assert np.max(np.abs(co["x"] - ref["x"][::stride])) <= REL_TOL_X * np.max(np.abs(ref["x"]))


def test_linear_case_stays_on_analytic_steady_state() -> None:
    """d = 0: started on the analytic steady state (oracle's complex 2x2 solve), the
    co-simulated pair must stay on it: an independent check of both FMUs and the coupling."""
    s, r = 210.0, relations.ratio_for_inertance(5.2)
    X, Y = oracle.linear_response(s, r)
    w = oracle.omega(s)
    U = Y - X
    init = {"x": X.real, "v": (1j * w * X).real, "relative_displacement": U.real,
            "relative_velocity": (1j * w * U).real}
    co = master.cosimulate(s, r, 1.5, "iterative", initial_state=init,
                           tmd_params={"friction_force": 0.0})
    x_exact = (X * np.exp(1j * w * co["time"])).real
    u_exact = (U * np.exp(1j * w * co["time"])).real
    assert np.max(np.abs(co["x"] - x_exact)) <= 1e-3 * abs(X)
    assert np.max(np.abs(co["relative_displacement"] - u_exact)) <= 1e-3 * abs(U)


def test_iterative_converges_the_loop() -> None:
    tol = 1e-8
    with master.CoSimPair(master.IterativeOptions(h=5e-3, tol=tol)) as pair:
        pair.reset(220.0, ratio72(), {"x": 0.01})
        assert pair.stats.init_residual_N <= 1e-9
        res0 = pair.coupling_residual()
        assert abs(res0["force_N"]) <= 1e-9 and abs(res0["acceleration_m_s2"]) <= 1e-11
        worst = 0.0
        for k in range(1, 11):
            pair.run(0.2 * k)
            res = pair.coupling_residual()
            worst = max(worst, abs(res["force_N"]), 100 * abs(res["acceleration_m_s2"]))
        assert worst <= 1e-9
        assert pair.stats.not_converged == 0
        assert 0.0 < pair.stats.max_step_residual_N <= tol
        assert pair.stats.max_iterations > 1  # it did iterate
    # and a loose tolerance changes the result by little: the iteration converges to a limit
    a = master.cosimulate(220.0, ratio72(), 2.0, master.IterativeOptions(h=5e-3, tol=1e-8))
    b = master.cosimulate(220.0, ratio72(), 2.0, master.IterativeOptions(h=5e-3, tol=1e-3))
    assert np.max(np.abs(a["x"] - b["x"])) <= 1e-6


def test_initialisation_exchange_is_consistent() -> None:
    """At t0 the recorded force must equal CoupledRig's (loop solved, not zero/delayed)."""
    init = {"x": 0.02, "v": -0.1, "relative_displacement": -0.01, "relative_velocity": 0.05}
    co = master.cosimulate(220.0, ratio72(), 0.0, master.scheme_options(h=5e-3),
                           initial_state=init)
    ref = master.simulate_coupled(220.0, ratio72(), 0.0, 5e-3, initial_state=init)
    assert co["time"].shape == (1,)
    assert co["relative_force"][0] == pytest.approx(ref["relative_force"][0], rel=1e-12)
    assert co["a"][0] == pytest.approx(ref["a"][0], rel=1e-12)


def schedule(t: float) -> float:
    """A slow CVT sweep across most of the ratio range (period 4 s)."""
    return 1.2 + 0.6 * math.sin(2 * math.pi * t / 4.0)


def test_time_varying_ratio_schedule() -> None:
    h = 2e-3
    ref = master.simulate_coupled(220.0, schedule, 3.0, h)
    co = master.cosimulate(220.0, schedule, 3.0, master.IterativeOptions(h=h))
    assert np.allclose(co["cvt_ratio"], [schedule(t) for t in co["time"]], rtol=0, atol=1e-14)
    assert np.allclose(ref["cvt_ratio"], co["cvt_ratio"], rtol=0, atol=1e-14)
    amp = np.max(np.abs(ref["x"]))
    err = np.max(np.abs(co["x"] - ref["x"]))
    assert err <= REL_TOL_X * amp
    # without the momentum transfer the structure misses the reaction of the TMD's
    # momentum-consistent jumps, and the total momentum drifts away from CoupledRig's
    co_nt = master.cosimulate(220.0, schedule, 3.0,
                              master.IterativeOptions(h=h, momentum_transfer=False))
    err_nt = np.max(np.abs(co_nt["x"] - ref["x"]))
    assert 5 * err < err_nt  # measured 1.3e-3 vs 2.3e-2 of the amplitude


def test_communication_points_are_t0_plus_n_h() -> None:
    t0, h = 0.7, 0.1 / 3.0
    with master.CoSimPair(master.JacobiOptions(h=h)) as pair:
        pair.reset(200.0, ratio72(), t0=t0)
        first = pair.run(t0 + 10 * h)
        second = pair.run(t0 + 25 * h + 0.5 * h, record_every=5)  # not on the grid: floor
        assert pair.time == t0 + 25 * h
    assert np.array_equal(first["time"], t0 + np.arange(11) * h)
    assert np.array_equal(second["time"], t0 + np.array([15, 20, 25]) * h)
    # reset returns to t0 without re-instantiation and reproduces the run exactly
    with master.CoSimPair("iterative") as pair:
        pair.reset(230.0, ratio72())
        a = pair.run(0.5)
        pair.reset(230.0, ratio72())
        b = pair.run(0.5)
        pair.free()  # a second free (by the context manager) must be harmless
    assert np.array_equal(a["x"], b["x"])


@pytest.mark.parametrize("call, exc, field", [
    (lambda: master.CoSimPair(master.scheme_options(h=0.0)), ValueError, "h"),
    (lambda: master.CoSimPair(master.scheme_options(h=-1e-3)), ValueError, "h"),
    (lambda: master.CoSimPair("newmark"), ValueError, "scheme"),
    (lambda: master.CoSimPair(structure_params={"no_such_param": 1.0}), KeyError,
     "no_such_param"),
    (lambda: master.CoSimPair(tmd_params={"main_mass": 1.0}), KeyError, "main_mass"),
    (lambda: master.CoSimPair(master.scheme_options(extrapolation=3)), ValueError,
     "extrapolation"),
    (lambda: master.CoSimPair(master.scheme_options(bogus_option=1)), KeyError,
     "bogus_option"),
    (lambda: master.scheme_options("jacobi", tol=1e-3), KeyError, "tol"),
    (lambda: master.IterativeOptions(tol=0.0), ValueError, "tol"),
    (lambda: master.IterativeOptions(max_iter=0), ValueError, "max_iter"),
    (lambda: master.IterativeOptions(relaxation=1.5), ValueError, "relaxation"),
    (lambda: master.GaussSeidelOptions(refine=0), ValueError, "refine"),
    (lambda: master.CoSimPair(3e-3), TypeError, "options"),  # type: ignore[arg-type]
    (lambda: master.simulate_coupled(220.0, 1.0, 1.0, 0.0), ValueError, "h"),
    (lambda: master.simulate_coupled(220.0, 1.0, 1.0, 1e-3, params={"nope": 1}), KeyError,
     "nope"),
    (lambda: master.cosimulate(220.0, 5.0, 1.0, master.scheme_options(h=1e-3)), ValueError,
     "cvt_ratio"),
    (lambda: master.cosimulate(-5.0, 1.0, 1.0, master.scheme_options(h=1e-3)), ValueError,
     "speed_rpm"),
    (lambda: master.cosimulate(220.0, 1.0, 1.0, master.scheme_options(h=1e-3),
                               initial_state={"y": 0.0}), KeyError, "y"),
])
def test_bad_arguments(call, exc, field) -> None:
    with pytest.raises(exc, match=field):
        call()


def test_scheme_options() -> None:
    for name, cls in master.SCHEMES.items():
        opts = master.scheme_options(name)
        assert type(opts) is cls and opts.scheme == name and opts.h == master.DEFAULT_STEP[name]
        assert master.scheme_options(name, h=None) == opts
    assert master.scheme_options() == master.IterativeOptions()
    assert master.scheme_options("gauss_seidel", h=2e-3, refine=4) == \
        master.GaussSeidelOptions(h=2e-3, refine=4)
    with master.CoSimPair(master.scheme_options("jacobi", h=2e-3)) as pair:
        assert (pair.scheme, pair.h) == ("jacobi", 2e-3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.h = 1e-3  # type: ignore[misc]


def test_bad_run_arguments() -> None:
    with master.CoSimPair("jacobi") as pair:
        with pytest.raises(RuntimeError, match="reset"):
            pair.run(1.0)
        pair.reset(220.0, 1.0)
        pair.run(0.1)
        with pytest.raises(ValueError, match="t_end"):
            pair.run(0.05)
        with pytest.raises(ValueError, match="record_every"):
            pair.run(0.2, record_every=0)
        with pytest.raises(ValueError, match="cvt_ratio"):
            pair.reset(220.0, lambda t: 1.0 if t < 0.05 else 9.0)
            pair.run(0.1)


def test_example_runs(tmp_path: Path) -> None:
    out = tmp_path / "pair"
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "cosimulate_pair.py"),
                           "--out", str(out), "--t-end", "0.5"], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert (out / "pair.png").stat().st_size > 1000
    data = np.loadtxt(out / "pair.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == 4 and data[-1, 0] == pytest.approx(0.5)


def test_rig_verb(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["rig", "--out", str(tmp_path), "--t-end", "0.5", "--speed-rpm", "215"]) == 0
    summary = json.loads((tmp_path / "rig.json").read_text())
    assert summary["max_abs_error_m"] < 1e-4
    assert (tmp_path / "rig.png").stat().st_size > 1000
