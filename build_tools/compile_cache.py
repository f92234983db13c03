"""A content-addressed cache of compiled model binaries, so that building the same sources with
the same compiler and flags again -- into another build folder, from an sdist, in a wheel
build -- copies the earlier binary instead of compiling it (what ccache does for object files,
here for a whole one-command compile-and-link).

The key is a SHA-256 over everything the command's result depends on: the compiler's
identity (its path, ``-dumpfullversion`` and ``-dumpmachine``), every argument in order with
each existing file replaced by its content and each ``-I`` folder by the names and contents
of the C sources and headers in it (recursively), the output path reduced to its suffix.
The build is reproducible (same inputs, byte-identical binary), so a hit yields the bytes the
compiler would write -- except for the debug information of a ``-g`` build (the sanitizer
variants), which names the source paths of the build that filled the entry. An entry is
stored with its own SHA-256 and checked on every read; a damaged entry is compiled again and
replaced. Entries are written to a temporary file and renamed into place, so concurrent
builds never see half an entry.

The cache lives in ``<user cache>/compile`` (``$XDG_CACHE_HOME/pyfmu_wrapper/compile``);
``PYFMU_COMPILE_CACHE=0`` turns it off, ``PYFMU_COMPILE_CACHE=DIR`` puts it elsewhere.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

#: file suffixes whose contents enter the key when they sit in an include folder
_SOURCE_SUFFIXES = (".c", ".h")
ENV = "PYFMU_COMPILE_CACHE"


def cache_dir() -> Path | None:
    """The cache folder, or None when ``PYFMU_COMPILE_CACHE=0``."""
    setting = os.environ.get(ENV, "")
    if setting == "0":
        return None
    if setting:
        return Path(setting)
    # the XDG rule of the build folder; imported here because package imports this module
    from .__main__ import user_cache_dir

    return user_cache_dir() / "compile"


@functools.cache
def _compiler_identity(cc: str) -> bytes:
    found = shutil.which(cc) or cc
    parts = [found.encode()]
    for flag in ("-dumpfullversion", "-dumpmachine"):
        try:
            proc = subprocess.run([cc, flag], capture_output=True)
        except OSError as e:    # no such compiler: the compile itself reports it
            parts.append(repr(e).encode())
            continue
        parts.append(proc.stdout + proc.stderr)
    return b"\0".join(parts)


def _folder_digest(folder: Path, h: hashlib._Hash) -> None:
    for path in sorted(folder.rglob("*")):
        if path.is_file() and path.suffix in _SOURCE_SUFFIXES:
            h.update(str(path.relative_to(folder)).encode() + b"\0")
            h.update(hashlib.sha256(path.read_bytes()).digest())


def key(cmd: Sequence[str], out: Path) -> str:
    """The cache key of compile command ``cmd`` writing ``out``."""
    h = hashlib.sha256(_compiler_identity(cmd[0]))
    for arg in cmd[1:]:
        if arg == str(out):
            h.update(b"\0out" + out.suffix.encode())
        elif arg.startswith("-I") and Path(arg[2:]).is_dir():
            h.update(b"\0-I")
            _folder_digest(Path(arg[2:]), h)
        elif Path(arg).is_file():
            h.update(b"\0file" + Path(arg).suffix.encode())
            h.update(hashlib.sha256(Path(arg).read_bytes()).digest())
        else:
            h.update(b"\0" + arg.encode())
    return h.hexdigest()


def _read(entry: Path) -> bytes | None:
    """The entry's bytes if it is there and intact."""
    try:
        data = entry.read_bytes()
        stored = entry.with_suffix(".sha256").read_text().strip()
    except OSError:
        return None
    return data if hashlib.sha256(data).hexdigest() == stored else None


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def compile_cached(cmd: Sequence[str], out: Path,
                   compile: Callable[[], None]) -> bool:
    """Produce ``out`` as ``cmd`` would: from the cache if it holds the result of the same
    inputs, else by ``compile()`` (which runs ``cmd`` and raises on failure), then stored.
    Returns whether it was a hit. A failed compile stores nothing."""
    root = cache_dir()
    if root is None:
        compile()
        return False
    k = key(cmd, out)
    entry = root / k[:2] / (k + out.suffix)
    data = _read(entry)
    if data is not None:
        _write_atomic(out, data)
        out.chmod(0o755)
        return True
    compile()
    try:
        data = out.read_bytes()
        _write_atomic(entry.with_suffix(".sha256"), hashlib.sha256(data).hexdigest().encode())
        _write_atomic(entry, data)
    except OSError:
        pass    # a read-only or full cache folder only costs the next build its compile
    return False
