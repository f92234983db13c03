"""python -m pyfmu_wrapper VERB ...  — command-line verbs mirroring library functions.

Each verb lives in its own module and registers itself through a ``register(subparsers)``
function; this file only lists them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# verb -> its module, which provides register(subparsers) setting defaults(func=...)
VERBS: dict[str, str] = {verb: f"pyfmu_wrapper.cli.{verb}" for verb in (
    "rig", "paper", "frc", "sweep", "linearise", "runup", "diagnose", "build")}


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m pyfmu_wrapper",
        description="Co-simulation toolkit for the TMD with a CVT inerter (FMI 2.0).")
    sub = ap.add_subparsers(dest="verb", metavar="VERB")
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
        return int(args.func(args) or 0)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
