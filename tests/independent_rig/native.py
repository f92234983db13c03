"""Build (at first use, with gcc) and bind the C integrator/shooting library."""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).with_name("rig.c")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared"]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(tempfile.gettempdir(),
                                                            f"u{os.getuid()}")
    return Path(base) / "independent_rig"


@lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """Compile rig.c into a per-source-hash shared library and load it."""
    src = SOURCE.read_bytes()
    tag = hashlib.sha256(src + " ".join(CFLAGS).encode()).hexdigest()[:16]
    out = _cache_dir() / f"rig_{tag}.so"
    if not out.exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        cmd = ["gcc", *CFLAGS, "-o", str(tmp), str(SOURCE), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"gcc failed building {SOURCE.name}:\n{res.stderr}")
        os.replace(tmp, out)
    lib = ctypes.CDLL(str(out))
    dp = ctypes.POINTER(ctypes.c_double)
    lib.rig_ndof.argtypes = [dp]
    lib.rig_ndof.restype = ctypes.c_int
    lib.rig_param_count.restype = ctypes.c_int
    lib.rig_march.argtypes = [dp, ctypes.c_double, ctypes.c_double, ctypes.c_int, dp, dp, dp, dp]
    lib.rig_march.restype = ctypes.c_int
    lib.rig_shoot.argtypes = [
        dp, ctypes.c_double, ctypes.c_double, ctypes.c_double, ctypes.c_int, dp, dp, dp, dp,
    ]
    lib.rig_shoot.restype = ctypes.c_int
    lib.rig_linear.argtypes = [dp, dp, dp, dp, dp]
    lib.rig_linear.restype = ctypes.c_int
    return lib


def _ptr(a: np.ndarray) -> ctypes._Pointer:
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class Native:
    """Thin typed wrapper around the C functions for one parameter vector."""

    def __init__(self, par: list[float]) -> None:
        self.lib = library()
        if len(par) != self.lib.rig_param_count():
            raise ValueError(f"parameter vector: {len(par)} entries, C expects "
                             f"{self.lib.rig_param_count()}")
        self.par = np.ascontiguousarray(par, dtype=float)
        self.ndof = int(self.lib.rig_ndof(_ptr(self.par)))
        self.nz = 2 * self.ndof

    def linear_state(self, omega: float) -> np.ndarray:
        """State at t=0 of the harmonic solution of the linear surrogate (a starting guess)."""
        n = self.ndof
        if not hasattr(self, "_lin"):
            m, k, c, f = np.zeros(n * n), np.zeros(n * n), np.zeros(n * n), np.zeros(n)
            if self.lib.rig_linear(_ptr(self.par), _ptr(m), _ptr(k), _ptr(c), _ptr(f)) != 0:
                raise ValueError("parameter vector: singular mass matrix")
            self._lin = (m.reshape(n, n), k.reshape(n, n), c.reshape(n, n), f)
        m, k, c, f = self._lin
        q = np.linalg.solve(k - omega * omega * m + 1j * omega * c, f.astype(complex))
        return np.concatenate([q.real, -omega * q.imag])

    def march(self, omega: float, z: np.ndarray, nper: int, rtol: float
              ) -> tuple[int, np.ndarray, float, np.ndarray]:
        ext = np.zeros(4)
        change = np.zeros(1)
        stats = np.zeros(2)
        rc = self.lib.rig_march(_ptr(self.par), omega, rtol, nper, _ptr(z), _ptr(ext),
                                _ptr(change), _ptr(stats))
        return int(rc), ext, float(change[0]), stats

    def shoot(self, omega: float, z: np.ndarray, rtol: float, tol: float, maxit: int
              ) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        ext = np.zeros(4)
        mono = np.zeros(self.nz * self.nz)
        info = np.zeros(4)
        rc = self.lib.rig_shoot(_ptr(self.par), omega, rtol, tol, maxit, _ptr(z), _ptr(ext),
                                _ptr(mono), _ptr(info))
        return int(rc), ext, mono.reshape(self.nz, self.nz), info
