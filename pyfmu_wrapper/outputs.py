"""Writing result sets: strict JSON, refusing to overwrite, atomic publication.

Every verb that writes files stages them in a temporary folder next to the target
(``.NAME.partial-XXXX``) and moves them into place only when all of them have been written,
so a failure leaves neither a half-written result set nor stray files behind. An existing,
non-empty output folder (or an existing output file) is refused unless ``overwrite``. The
output folder is created, and so are its missing parents when they lie inside the current
folder (``--out out/rig`` on a fresh checkout); a missing parent anywhere else is an error,
so a mistyped absolute path never creates folders elsewhere on the file system.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def finite_or_none(obj: Any) -> Any:
    """``obj`` with every non-finite float (also numpy scalars and arrays) replaced by None."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_or_none(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, str | bytes):   # numpy scalar/array
        return finite_or_none(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def json_text(obj: Any, **kw: Any) -> str:
    """Strict JSON (RFC 8259): NaN and +-Infinity are written as null."""
    return json.dumps(finite_or_none(obj), allow_nan=False, **kw)


def _check_parent(path: Path, option: str) -> None:
    """ValueError naming ``option`` if the parent folder of ``path`` is missing and does not
    lie inside the current folder (where :func:`_make_parent` may create it)."""
    parent = path.absolute().parent
    if not parent.is_dir() and not parent.resolve().is_relative_to(Path.cwd().resolve()):
        raise ValueError(f"{option} {path}: parent folder {parent} does not exist")


def _make_parent(path: Path) -> Path:
    """The parent folder of ``path``, created if missing (checked by :func:`_check_parent`)."""
    parent = path.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    return parent


def check_out_dir(out: Path, overwrite: bool, option: str = "--out") -> None:
    """ValueError if ``out`` cannot take a new result set: it is a file, its parent folder
    does not exist outside the current folder, or it holds files already and ``overwrite``
    is off."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{option} {out}: exists and is not a folder")
    _check_parent(out, option)
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ValueError(f"{option} {out}: folder is not empty; pass --overwrite to replace "
                         "its outputs")


def check_out_file(path: Path, overwrite: bool, option: str,
                   suffixes: Sequence[str] = ()) -> None:
    """ValueError if ``path`` (or a sibling with one of ``suffixes``) exists and
    ``overwrite`` is off, or if its parent folder does not exist outside the current
    folder."""
    path = Path(path)
    _check_parent(path, option)
    for p in [path, *(path.with_suffix(s) for s in suffixes)]:
        if p.is_dir():
            raise ValueError(f"{option} {path}: {p} is a folder")
        if p.exists() and not overwrite:
            raise ValueError(f"{option} {path}: {p} exists; pass --overwrite to replace it")


def _publish(tmp: Path, out: Path) -> None:
    if not out.exists():
        os.rename(tmp, out)          # the whole set appears at once
        return
    for src in sorted(tmp.iterdir()):
        dst = out / src.name
        if dst.is_dir() and not dst.is_symlink():
            shutil.rmtree(dst)
        os.replace(src, dst)


@contextmanager
def staged_dir(out: Path, overwrite: bool = False, option: str = "--out") -> Iterator[Path]:
    """A temporary folder next to ``out`` to write the result set into; on success its files
    replace those of ``out`` (created if missing), on failure it is removed."""
    out = Path(out)
    check_out_dir(out, overwrite, option)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=_make_parent(out)))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)    # mkdtemp's 0700 would become the output folder's mode
    try:
        yield tmp
        _publish(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def staged_files(path: Path, overwrite: bool = False, option: str = "--plot",
                 suffixes: Sequence[str] = ()) -> Iterator[Path]:
    """Like :func:`staged_dir` for a file and its siblings (``path.with_suffix(s)``): yields
    the path to write to inside a temporary folder next to ``path``."""
    path = Path(path)
    check_out_file(path, overwrite, option, suffixes)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.partial-", dir=_make_parent(path)))
    try:
        yield tmp / path.name
        for src in sorted(tmp.iterdir()):
            os.replace(src, path.with_name(src.name))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
