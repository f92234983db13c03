"""The FMUs' RODAS4 integrator (fmu_src/common/rosenbrock.c) on linear systems y' = A y,
against the matrix exponential (scipy.linalg.expm) as the oracle.

The systems are chosen so that the iteration matrix I/(h gamma) - A needs row exchanges in
its LU factorisation at the step sizes accuracy allows: a state in rack-equivalent units
next to one in other units gives Jacobian entries far larger than 1/(h gamma) (RigEffects'
belt: k_b / I_b = 1.6e4 1/s^2, so every step above 0.26 ms pivots). The module compiles the
integrator with a right-hand side y' = A y into a shared library (same flags as the FMUs)."""

from __future__ import annotations

import ctypes
import itertools
import subprocess
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.linalg import expm

from build_tools import package

SHIM_C = r"""
#include "rosenbrock.h"

typedef struct { int n; const double *A; } Linear;

static void linear_rhs(const void *ctx, double t, const double *y, double *f, double *J,
                       double *ft) {
    const Linear *s = (const Linear *)ctx;
    (void)t;
    for (int i = 0; i < s->n; i++) {
        f[i] = 0.0;
        for (int j = 0; j < s->n; j++) f[i] += s->A[i * s->n + j] * y[j];
        if (ft) ft[i] = 0.0;
    }
    if (J)
        for (int k = 0; k < s->n * s->n; k++) J[k] = s->A[k];
}

/* integrates y' = A y from 0 to t1 with first step *h; steps / rejections into counts */
__attribute__((visibility("default")))
int linear_integrate(int n, const double *A, double *y, double t1, double rtol, double atol,
                     double *h, long *counts) {
    Linear s = {n, A};
    RosOptions opt = {rtol, atol, 0.0, 10000000L, 0, 0, 0, 0, 0, 0};
    const int rc = ros_integrate(linear_rhs, &s, n, y, 0.0, t1, h, &opt);
    counts[0] = opt.n_steps;
    counts[1] = opt.n_rejected;
    return rc;
}
"""


@dataclass(frozen=True)
class Run:
    """End state, accepted and rejected steps of one integration."""

    y: np.ndarray
    steps: int
    rejected: int


@pytest.fixture(scope="module")
def integrator(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    out = tmp_path_factory.mktemp("rosenbrock")
    (out / "shim.c").write_text(SHIM_C)
    lib = out / f"linear{package.shared_lib_suffix()}"
    common = package.FMU_SRC / "common"
    cmd = ["gcc", *package.CFLAGS, "-shared", f"-I{common}", str(common / "rosenbrock.c"),
           str(out / "shim.c"), "-o", str(lib), "-lm"]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    dll = ctypes.CDLL(str(lib))
    dll.linear_integrate.restype = ctypes.c_int
    dll.linear_integrate.argtypes = [
        ctypes.c_int, ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double),
        ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.POINTER(ctypes.c_double),
        ctypes.POINTER(ctypes.c_long)]
    return dll


def _integrate(dll: ctypes.CDLL, A: np.ndarray, y0: np.ndarray, t1: float, rtol: float,
               atol: float, h0: float) -> Run:
    n = len(y0)
    a = (ctypes.c_double * (n * n))(*A.ravel())
    y = (ctypes.c_double * n)(*y0)
    h = ctypes.c_double(h0)
    counts = (ctypes.c_long * 2)()
    rc = dll.linear_integrate(n, a, y, t1, rtol, atol, ctypes.byref(h), counts)
    assert rc == 0, f"ros_integrate returned {rc}"
    return Run(np.array(y[:]), counts[0], counts[1])


def _scaled_oscillator(scale: float, omega: float = 10.0, zeta: float = 0.01) -> np.ndarray:
    """A damped oscillator at omega [rad/s] whose velocity is measured in units `scale`
    times smaller than the displacement: the same eigenvalues, an entry scale * omega^2."""
    return np.array([[0.0, 1.0 / scale], [-omega**2 * scale, -2.0 * zeta * omega]])


def _belt_like(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A random stable n x n system A = D B D^-1 and its units D (diagonal, 1e-3..1e3): the
    eigenvalues of B, off-diagonal entries up to ~1e6 times the diagonal ones."""
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(n, n)) * 5.0
    B -= (np.max(np.linalg.eigvals(B).real) + 1.0) * np.eye(n)
    units = 10.0 ** rng.uniform(-3, 3, n)
    return np.diag(units) @ B @ np.diag(1.0 / units), units


@pytest.mark.parametrize("n,seed", [(2, 0), (3, 1), (8, 2)])
def test_one_step_is_fourth_order_when_the_iteration_matrix_pivots(integrator, n: int,
                                                                   seed: int) -> None:
    """One RODAS4 step of size h has a local error O(h^5) against expm(h A): halving h
    divides it by ~32. The LU of I/(h gamma) - A exchanges rows at these h (entries of A
    up to 1e6 times 1/(h gamma)); n = 2 is the scaled oscillator."""
    if n == 2:
        A, units = _scaled_oscillator(1e4), np.array([1.0, 1e5])
    else:
        A, units = _belt_like(seed, n)
    y0 = units * np.random.default_rng(seed).normal(size=n)
    rho = np.max(np.abs(np.linalg.eigvals(A)))
    errors = []
    for h in np.array([0.4, 0.2, 0.1]) / rho:
        # tolerances so loose that the first (and only) step of size h is accepted
        run = _integrate(integrator, A, y0, h, 1e6, 1e6, h)
        assert run.steps == 1 and run.rejected == 0
        errors.append(np.max(np.abs(run.y - expm(A * h) @ y0) / units))
    scale = np.max(np.abs(y0) / units)
    assert errors[0] < 1e-3 * scale, errors
    for big, small in itertools.pairwise(errors):
        assert big / small > 24.0, errors   # order 4 locally: ratio 2^5


@pytest.mark.parametrize("scale", [1.0, 1e-4, 1e4])
def test_step_size_does_not_depend_on_the_units_of_the_states(integrator,
                                                              scale: float) -> None:
    """The same oscillator in three sets of units (error control per component, relative):
    the same accuracy against expm, and the step count of the unscaled one (row exchanges
    in the LU cost no steps)."""
    t1, rtol = 2.0, 1e-7
    runs = {}
    for s in (1.0, scale):
        A = _scaled_oscillator(s)
        y0 = np.array([1.0, 0.0])
        run = _integrate(integrator, A, y0, t1, rtol, 1e-14, 1e-4)
        exact = expm(A * t1) @ y0
        rel = np.abs(run.y - exact) / np.array([1.0, 10.0 * s])
        assert np.max(rel) < 1e-5, (s, run, exact)
        runs[s] = run
    assert runs[scale].steps <= 1.2 * runs[1.0].steps + 5, runs
    assert runs[scale].rejected <= 0.2 * runs[scale].steps + 3, runs


@pytest.mark.parametrize("n,seed", [(2, 1), (3, 2), (4, 3), (8, 4), (8, 5)])
def test_badly_scaled_systems_match_the_matrix_exponential(integrator, n: int,
                                                           seed: int) -> None:
    """Random stable systems of the state counts the FMUs use (2, 4, 8: the specialised
    loops; 3: the generic path), similarity-scaled so that the LU pivots."""
    A, _ = _belt_like(seed, n)
    rng = np.random.default_rng(seed + 100)
    y0 = rng.normal(size=n)
    t1 = 1.0
    run = _integrate(integrator, A, y0, t1, 1e-8, 1e-12, 1e-4)
    exact = expm(A * t1) @ y0
    sc = 1e-12 + np.maximum(np.abs(exact), np.abs(y0))
    assert np.max(np.abs(run.y - exact) / sc) < 1e-5, (run, exact)
    assert run.rejected <= 0.25 * run.steps + 3, run
