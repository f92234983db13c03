"""`build`: compile and package the FMUs (same as `python -m build_tools`, same options)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from build_tools.__main__ import add_arguments

    p = sub.add_parser("build", help="build the FMUs into build/fmus/",
                       description="Compile and package the FMUs (FMI 2.0 into build/fmus/, "
                                   "FMI 3.0 into build/fmus/fmi3/, the SSP into build/); the "
                                   "same as python -m build_tools.")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from build_tools.__main__ import run as build_run

    return build_run(args)
