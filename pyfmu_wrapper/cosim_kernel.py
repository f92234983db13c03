"""The co-simulation master's macro-step loop in C (fmu_src/host/cosim_kernel.c).

:class:`pyfmu_wrapper.master.CoSimPair` runs its macro steps here at a constant CVT ratio: the
same arithmetic as its Python loop in the same order (bitwise the same trajectories,
tests/test_cosim_kernel.py), without the interpreter and ctypes overhead of ~10 FMI calls per
step from Python (docs/cosimulation.md, "Native loop"). The kernel calls the FMUs' own FMI
functions through the pointers fmpy resolved, so it works with any FMI 2.0 CS pair that the
Python master accepts.

The library is built with the FMUs (``python -m build_tools``: <build dir>/host/) and shipped
in the wheel beside them; in a checkout or the per-user cache a missing library is compiled on
first use. :func:`load` returns None when it cannot be had (no compiler) or when
``PYFMU_COSIM_KERNEL=python`` asks for the Python loop; :func:`unavailable_reason` says why.
"""

from __future__ import annotations

import ctypes
import os
import threading
from ctypes import (
    POINTER,
    Structure,
    c_double,
    c_int,
    c_long,
    c_size_t,
    c_uint,
    c_uint64,
    c_void_p,
)
from pathlib import Path

from . import fmus

#: environment variable: "python" forces the Python loop, anything else (or unset) the kernel
ENV = "PYFMU_COSIM_KERNEL"

SCHEMES = {"jacobi": 0, "gauss_seidel": 1, "iterative": 2}
CALLS = {1: "fmi2DoStep", 2: "fmi2SetReal", 3: "fmi2GetReal", 4: "fmi2SetRealInputDerivatives",
         5: "fmi2GetFMUstate", 6: "fmi2SetFMUstate"}


class Fmu(Structure):
    """cosim_fmu: one instance's FMI functions and the master's buffers for it."""

    _fields_ = [("component", c_void_p), ("do_step", c_void_p), ("set_real", c_void_p),
                ("get_real", c_void_p), ("set_der", c_void_p), ("get_state", c_void_p),
                ("set_state", c_void_p), ("out_vr", c_void_p), ("n_out", c_size_t),
                ("out", c_void_p), ("in_vr", c_uint), ("in_val", c_void_p),
                ("state", c_void_p)]


class Loop(Structure):
    """cosim_loop: the loop's settings, its state between calls, counters, the failed call."""

    _fields_ = [("t0", c_double), ("h", c_double), ("scheme", c_int), ("p_max", c_int),
                ("refine", c_int), ("restart", c_int), ("Js", c_double), ("Jt", c_double),
                ("M", c_double), ("tol", c_double), ("max_iter", c_int),
                ("relaxation", c_double),
                ("s_a", c_int), ("t_F", c_int), ("t_w", c_int),
                ("s_x", c_int), ("s_v", c_int), ("t_u", c_int), ("t_ratio", c_int),
                ("n", c_long), ("ha", c_double * 3), ("hF", c_double * 3), ("nhist", c_int),
                ("w", c_double),
                ("a", c_double), ("F", c_double),
                ("fmu_steps", c_long), ("refined_steps", c_long), ("iterations", c_long),
                ("max_iterations", c_long), ("not_converged", c_long),
                ("max_step_residual", c_double), ("switching", c_uint64),
                ("err_fmu", c_int), ("err_call", c_int), ("err_status", c_int),
                ("err_t", c_double), ("err_h", c_double)]


_lock = threading.Lock()
_cache: dict[str, object] = {}


def library_path() -> Path:
    """Where the kernel library of the FMUs in use is (beside them, in <build dir>/host/)."""
    return fmus.build_tools("host").library_path(fmus.build_dir())


def _python_forced() -> bool:
    """The environment asks for the Python loop (ENV=python)."""
    return os.environ.get(ENV, "").strip().lower() == "python"


def _open() -> ctypes.CDLL | str:
    path = library_path()
    if not path.is_file():
        if fmus.build_dir() == fmus.packaged_dir():
            return f"{path} is not in the installed package"   # never build into it
        try:
            fmus.build_tools("host").build(fmus.build_dir())
        except Exception as exc:   # any failure means: use the Python loop
            return f"{path} is missing and could not be built: {str(exc).splitlines()[0]}"
    try:
        lib = ctypes.CDLL(str(path))
    except OSError as exc:
        return f"cannot load {path}: {exc}"
    fn = lib.cosim_run
    fn.argtypes = [POINTER(Fmu), POINTER(Fmu), POINTER(Loop), c_long, c_long, c_long,
                   c_void_p, POINTER(c_long)]
    fn.restype = c_int
    return lib


def load() -> ctypes.CDLL | None:
    """The kernel library (loaded once per process), or None: see :func:`unavailable_reason`."""
    if _python_forced():
        return None
    with _lock:
        if "lib" not in _cache:
            _cache["lib"] = _open()
    lib = _cache["lib"]
    return lib if isinstance(lib, ctypes.CDLL) else None


def unavailable_reason() -> str | None:
    """Why :func:`load` gives None (None when the kernel is in use)."""
    if _python_forced():
        return f"{ENV}=python"
    load()
    lib = _cache.get("lib")
    return lib if isinstance(lib, str) else None
