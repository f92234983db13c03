"""Locate, build, load and instantiate the project's FMUs.

Where the FMUs are (:func:`build_dir`, the one place that decides; docs/installation.md):

1. ``$PYFMU_BUILD_DIR`` when set: that folder's ``fmus/`` (built there if missing).
2. In a source checkout (``fmu_src/`` and ``build_tools/`` next to the package):
   ``build/fmus/`` of the checkout, built on first use by ``python -m build_tools``.
3. Installed from the wheel: the FMUs it ships as package data, ``pyfmu_wrapper/_data/fmus/``
   (found through ``importlib.resources``; read-only, never rebuilt in place).
4. Otherwise the per-user cache folder ``$XDG_CACHE_HOME/pyfmu_wrapper`` (default
   ``~/.cache/pyfmu_wrapper``), built there on first use from the ``fmu_src/`` the wheel
   carries. ``pyfmu-wrapper build`` (any options, e.g. ``--sanitize``) of an installed
   package also writes there, never into site-packages.

``build_tools`` is the top-level package ``build_tools`` in a checkout and
``pyfmu_wrapper._build`` in an installed wheel; :func:`build_tools` imports the right one.

Everything else here is a thin layer over fmpy's ``FMU2Slave`` / ``FMU2Model``: value
references are looked up by name once, start values are applied by name with a clear error
for an unknown one, and FMU log messages are collected on the instance instead of being
printed.
"""

from __future__ import annotations

import atexit
import importlib
import importlib.resources
import math
import os
import shutil
import tempfile
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Literal

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import ModelDescription

REPO = Path(__file__).resolve().parent.parent   # the checkout (site-packages when installed)
FMU_IDS = ("TMDCVT", "MainStructure", "CoupledRig", "RigEffects", "CVTController")
PAPER_INERTANCES_KG = (2.4, 4.2, 5.2, 7.2, 9.3, 12.0)
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")

_lock = threading.Lock()
_cache: dict[Path, FmuInfo] = {}
#: the resolved FMU path of (identifier, FMI version, the environment build_dir() reads): the
#: steady-state solvers ask for an FMU's info several times per solve, and resolving its path
#: (environment, file system) cost more than the lookup
_resolved: dict[tuple[str, int, str | None, str | None], Path] = {}


class FmuError(RuntimeError):
    """An FMU could not be found, built or driven; the message says which and why."""


class FmuCallError(FmuError, FMICallException):
    """A failed FMI call; the message holds the FMU's own error messages. Also an fmpy
    ``FMICallException`` (``function``, ``status``) for callers that catch that."""

    def __init__(self, function: str, status: int, message: str) -> None:
        Exception.__init__(self, message)
        self.function = function
        self.status = status


MAX_MESSAGES = 1000


class MessageLog(list):
    """The log messages ``(status, category, message)`` of one instance, bounded: a message
    identical to the previous one is counted in ``repeats`` instead of stored again, and
    only the last ``maxlen`` distinct entries are kept (``dropped`` counts the others)."""

    def __init__(self, maxlen: int = MAX_MESSAGES) -> None:
        super().__init__()
        self.maxlen = maxlen
        self.repeats = 0
        self.dropped = 0

    def append(self, item: tuple[str, str, str]) -> None:
        if self and self[-1] == item:
            self.repeats += 1
            return
        super().append(item)
        if len(self) > self.maxlen:
            n = len(self) - self.maxlen
            del self[:n]
            self.dropped += n

    def clear(self) -> None:
        super().clear()
        self.repeats = self.dropped = 0

    def errors(self) -> list[str]:
        """The messages with status error or fatal, oldest first."""
        return [m for s, _, m in self if s in ("error", "fatal")]


def in_checkout() -> bool:
    """True when this package runs from a source checkout (fmu_src/ and build_tools/ beside it)."""
    return (REPO / "fmu_src").is_dir() and (REPO / "build_tools" / "__main__.py").is_file()


def build_tools(module: str = "__main__") -> ModuleType:
    """A module of the FMU builder: ``build_tools.<module>`` in a source checkout,
    ``pyfmu_wrapper._build.<module>`` when installed from the wheel."""
    package = "build_tools" if in_checkout() else "pyfmu_wrapper._build"
    return importlib.import_module(f"{package}.{module}")


FMU_SRC: Path = build_tools("tables").FMU_SRC   # the models' sources (shipped in the wheel)


def packaged_dir() -> Path | None:
    """The folder of FMUs shipped inside the installed package (``pyfmu_wrapper/_data``), or
    None when there is none (a checkout, or a wheel built without them)."""
    data = importlib.resources.files("pyfmu_wrapper") / "_data"
    if not isinstance(data, Path) or not data.is_dir():
        return None
    return data


def user_cache_dir() -> Path:
    """The per-user folder for FMUs built outside a checkout: ``$XDG_CACHE_HOME/pyfmu_wrapper``,
    ``~/.cache/pyfmu_wrapper`` when XDG_CACHE_HOME is unset or empty."""
    return build_tools().user_cache_dir()


def build_dir() -> Path:
    """The folder whose ``fmus/`` holds the FMUs, in this order: ``$PYFMU_BUILD_DIR``; the
    checkout's ``build/``; the FMUs shipped in the installed package (when all FMI 2 FMUs are
    there); the per-user cache folder (:func:`user_cache_dir`)."""
    env = os.environ.get("PYFMU_BUILD_DIR")
    if env:
        return Path(env)
    if in_checkout():
        return REPO / "build"
    shipped = packaged_dir()
    if shipped is not None and all((shipped / "fmus" / f"{i}.fmu").is_file() for i in FMU_IDS):
        return shipped
    return user_cache_dir()


def how_to_build() -> str:
    """How to get missing FMUs, for error messages: the build command for this layout."""
    if in_checkout() and not os.environ.get("PYFMU_BUILD_DIR"):
        return "build the FMUs with `python -m build_tools`"
    return ("build the FMUs with `pyfmu-wrapper build -- --out DIR` (needs a C compiler) and "
            "set PYFMU_BUILD_DIR=DIR")


def fmu_path(identifier: str, fmi_version: int = 2) -> Path:
    """Path of <build_dir()>/fmus/<identifier>.fmu (fmus/fmi3/ for FMI 3.0), building all FMUs
    if the FMI 2 ones are missing; FmuError (one line: what is missing, how to get it) if the
    file is still not there."""
    if identifier not in FMU_IDS and not identifier.endswith(".fmu"):
        raise FmuError(f"unknown FMU {identifier!r}; known: {', '.join(FMU_IDS)}")
    sub = "fmus" if fmi_version == 2 else "fmus/fmi3"
    if identifier.endswith(".fmu"):
        path = Path(identifier)
        what = f"FMU file {path}"
    else:
        path = build_dir() / sub / f"{identifier}.fmu"
        what = f"FMI {fmi_version} FMU {identifier} (looked for {path})"
    if not path.exists():
        ensure_built()
    if not path.exists():
        raise FmuError(f"no {what}; {how_to_build()}")
    return path


def ensure_built() -> None:
    """Build all FMUs into build_dir() unless its FMI 2 FMUs are there already (FmuError naming
    the cause if that fails: no compiler, no fmu_src/, a build error)."""
    out = build_dir()
    if all((out / "fmus" / f"{i}.fmu").exists() for i in FMU_IDS):
        return
    with _lock:
        try:
            status = build_tools().main(["--out", str(out)])
        except OSError as exc:
            raise FmuError(f"cannot build the FMUs into {out}: {exc}; building needs a C "
                           "compiler (gcc, or set CC) and a writable folder, or set "
                           "PYFMU_BUILD_DIR to a folder holding built FMUs") from None
        if status != 0:
            raise FmuError(f"building the FMUs into {out} failed (see the messages above)")


@dataclass
class FmuInfo:
    """An FMU unpacked once per process: model description and name -> variable."""

    path: Path
    unzipdir: Path
    md: ModelDescription
    variables: dict = field(default_factory=dict)

    def vr(self, name: str) -> int:
        try:
            return self.variables[name].valueReference
        except KeyError:
            raise KeyError(f"{self.md.modelName} has no variable {name!r}; known: "
                           f"{', '.join(sorted(self.variables))}") from None

    def start(self, name: str) -> float:
        v = self.variables[name]
        if v.start is None:
            raise KeyError(f"{self.md.modelName}.{name} has no start value")
        return float(v.start) if v.type == "Real" else int(v.start == "true" or v.start == "1"
                                                         if v.type == "Boolean" else v.start)

    def parameters(self) -> dict[str, float]:
        """Default values of all parameters (the paper's, from the variable tables)."""
        out: dict[str, float] = {}
        for name, v in self.variables.items():
            if v.causality == "parameter":
                out[name] = float(v.start) if v.type == "Real" else (
                    (v.start in ("true", "1", True)) if v.type == "Boolean" else int(v.start))
        return out


def info(identifier: str, fmi_version: int = 2) -> FmuInfo:
    """The FMU of ``identifier`` (a name of FMU_IDS or an .fmu file), unpacked once per
    process."""
    by_name = not identifier.endswith(".fmu")   # a file path is resolved every time
    key_id = (identifier, fmi_version, os.environ.get("PYFMU_BUILD_DIR"),
              os.environ.get("XDG_CACHE_HOME"))
    path = _resolved.get(key_id) if by_name else None
    if path is None or path not in _cache:
        path = fmu_path(identifier, fmi_version).resolve()
        if by_name:
            _resolved[key_id] = path
    with _lock:
        key = path
        cached = _cache.get(key)
        if cached is not None and cached.unzipdir.exists():
            return cached
        unzipdir = Path(tempfile.mkdtemp(prefix=f"pyfmu_{path.stem}_"))
        extract(str(path), unzipdir=str(unzipdir))
        md = read_model_description(str(unzipdir))
        fi = FmuInfo(path, unzipdir, md, {v.name: v for v in md.modelVariables})
        _cache[key] = fi
        return fi


def clear_cache() -> None:
    """Remove the extracted FMUs of this process (also run at interpreter exit: every process
    that loads an FMU -- each dask worker, each CLI run -- extracts it once to a temporary
    directory, which otherwise stayed behind in /tmp)."""
    with _lock:
        for fi in _cache.values():
            shutil.rmtree(fi.unzipdir, ignore_errors=True)
        _cache.clear()
        _resolved.clear()


atexit.register(clear_cache)


class Instance:
    """One FMI 2.0 instance (CS or ME) with name-based access and collected log messages."""

    def __init__(self, identifier: str, kind: Literal["CS", "ME"] = "CS",
                 name: str | None = None, logging_on: bool = False) -> None:
        self.info = info(identifier)
        self.kind = kind
        self.messages = MessageLog()  # (status, category, message), bounded
        cls = FMU2Slave if kind == "CS" else FMU2Model
        md = self.info.md
        model_identifier = (md.coSimulation if kind == "CS" else md.modelExchange).modelIdentifier
        self.fmu = cls(guid=md.guid, unzipDirectory=str(self.info.unzipdir),
                       modelIdentifier=model_identifier,
                       instanceName=name or f"{md.modelName}_{id(self):x}")
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        from fmpy import calloc, free

        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # No fmpy.logging.addLoggerProxy: its native proxy keeps ONE process-wide logger, so
        # it would redirect every other FMU's messages here and dangle once this instance is
        # gone. Our FMUs send the complete message as the format string (no varargs).
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        self.time = 0.0

    def _log(self, env, instance_name, status, category, message) -> None:
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        text = (message or b"").decode(errors="replace").replace("%%", "%").replace("##", "#")
        self.messages.append((label, (category or b"").decode(errors="replace"), text))

    def call(self, fn, *args, **kw):
        """``fn(*args, **kw)`` of the fmpy instance; an FMI call that fails raises FmuError
        carrying the FMU's own error messages (fmpy's exception names only the function)."""
        try:
            return fn(*args, **kw)
        except FMICallException as exc:
            errors = self.messages.errors()
            detail = "; ".join(errors[-3:]) if errors else "no message from the FMU"
            raise FmuCallError(exc.function, exc.status,
                               f"{self.info.md.modelName}: {exc.function} failed: {detail}"
                               ) from None

    # -- values by name --------------------------------------------------------------
    def vr(self, name: str) -> int:
        return self.info.vr(name)

    def set(self, values: Mapping[str, float | int | bool]) -> None:
        """Set variables by name (Real, Integer or Boolean, from the model description)."""
        for name, value in values.items():
            var = self.info.variables.get(name)
            if var is None:
                raise KeyError(f"{self.info.md.modelName} has no variable {name!r}")
            if var.type == "Real":
                value = float(value)
                if not math.isfinite(value):
                    raise ValueError(f"{self.info.md.modelName}.{name}: value {value} is not "
                                     "finite")
                self.call(self.fmu.setReal, [var.valueReference], [value])
            elif var.type == "Integer":
                self.call(self.fmu.setInteger, [var.valueReference], [int(value)])
            elif var.type == "Boolean":
                self.call(self.fmu.setBoolean, [var.valueReference], [bool(value)])
            else:
                raise KeyError(f"{name}: unsupported type {var.type}")

    def get(self, *names: str) -> list[float]:
        return self.fmu.getReal([self.vr(n) for n in names])

    def initialize(self, values: Mapping[str, float | int | bool] | None = None,
                   start_time: float = 0.0) -> None:
        """setupExperiment, start values, enter + exit initialization mode."""
        self.fmu.setupExperiment(startTime=start_time)
        if values:
            self.set(values)
        self.call(self.fmu.enterInitializationMode)
        self.call(self.fmu.exitInitializationMode)
        self.time = start_time

    def reset(self) -> None:
        self.fmu.reset()
        self.messages.clear()
        self.time = 0.0

    def free(self) -> None:
        """Terminate and free the instance (a second call does nothing)."""
        if getattr(self, "_freed", False):
            return
        self._freed = True
        try:
            self.fmu.terminate()
        except Exception:
            pass
        self.fmu.freeInstance()

    def __enter__(self) -> Instance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.free()
