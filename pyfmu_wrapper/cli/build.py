"""`build`: compile and package the FMUs (same as `python -m build_tools`, same options)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from ..fmus import build_tools

    p = sub.add_parser("build",
                       help="build the FMUs (build/fmus/ of a checkout, else the user cache)",
                       description="Compile and package the FMUs (FMI 2.0 into DIR/fmus/, "
                                   "FMI 3.0 into DIR/fmus/fmi3/, the SSP into DIR/); the same "
                                   "as python -m build_tools.")
    build_tools().add_arguments(p)
    # the form ``build -- --sanitize``: everything after ``--`` is parsed as build options
    p.add_argument("after_dashes", nargs="*", help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..fmus import build_tools

    if args.after_dashes:
        return build_tools().main(args.after_dashes)
    return build_tools().run(args)
