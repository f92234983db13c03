"""Host-side native code: the co-simulation master's macro-step loop (fmu_src/host/), a
shared library loaded by pyfmu_wrapper.cosim_kernel through ctypes, built for the build
machine only (it runs in the importer's process, not in an FMU).

Compiled with the FMUs' warning flags plus -ffp-contract=off: no fused multiply-adds, so
its arithmetic is the Python loop's, operation for operation (bitwise the same results)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from .package import CFLAGS, BuildError, shared_lib_suffix
from .tables import FMU_SRC

SOURCE = FMU_SRC / "host" / "cosim_kernel.c"
FLAGS = [*CFLAGS, "-ffp-contract=off"]


def library_name() -> str:
    """File name of the kernel library on this platform."""
    return "pyfmu_cosim_kernel" + shared_lib_suffix()


def library_path(out: Path) -> Path:
    """Where :func:`build` puts the library under the build folder ``out``."""
    return out / "host" / library_name()


def build(out: Path, cc: str | None = None) -> Path:
    """Compile the kernel into <out>/host/ (BuildError with the compiler output on failure);
    written under a temporary name and renamed, so a reader never sees half a library."""
    cc = cc or os.environ.get("CC", "gcc")
    dest = library_path(out)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    cmd = [cc, *FLAGS, "-shared", str(SOURCE), "-o", str(tmp), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as exc:
        raise BuildError(f"compiling the co-simulation kernel: {cc}: {exc}") from None
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise BuildError(f"compiling the co-simulation kernel failed:\n{' '.join(cmd)}\n"
                         f"{proc.stderr}")
    tmp.replace(dest)
    return dest
