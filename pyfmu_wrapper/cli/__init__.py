"""python -m pyfmu_wrapper VERB ...  — command-line verbs mirroring library functions.

Each verb lives in its own module and registers itself through a ``register(subparsers)``
function; this file only lists them.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys

from ..fmus import FmuError
from .common import VerbParser

# verb -> its module, which provides register(subparsers) setting defaults(func=...)
VERBS: dict[str, str] = {verb: f"pyfmu_wrapper.cli.{verb}" for verb in (
    "rig", "paper", "frc", "sweep", "linearise", "runup", "diagnose", "build")}


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m pyfmu_wrapper",
        description="Co-simulation toolkit for the TMD with a CVT inerter (FMI 2.0).")
    sub = ap.add_subparsers(dest="verb", metavar="VERB", parser_class=VerbParser)
    for module in VERBS.values():
        importlib.import_module(module).register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if not getattr(args, "func", None):
        ap.print_help()
        return 0 if args.verb is None else 2
    try:
        if getattr(args, "quiet", False):   # errors go to stderr, results nowhere
            with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
                return int(args.func(args) or 0)
        return int(args.func(args) or 0)
    except (ValueError, KeyError, OSError, FmuError) as exc:
        print(f"error: {message(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:
        if type(exc).__name__ != "KilledWorker":   # distributed.scheduler.KilledWorker
            raise
        print(f"error: {message(exc)}", file=sys.stderr)
        return 2


def message(exc: BaseException) -> str:
    """The one-line text of an error the CLI reports (exit status 2)."""
    if type(exc).__name__ == "KilledWorker":
        task = getattr(exc, "task", None)
        return (f"a dask worker died while computing task {task!r} (it crashed or ran out "
                "of memory); rerun with --workers 0 to see the failing point's error")
    if isinstance(exc, OSError) and exc.strerror:
        where = f"{exc.filename}: " if exc.filename is not None else ""
        return f"{where}{exc.strerror}"
    if isinstance(exc, KeyError) and len(exc.args) == 1 and isinstance(exc.args[0], str):
        return exc.args[0]
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
