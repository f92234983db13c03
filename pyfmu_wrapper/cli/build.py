"""`build`: compile and package the FMUs (same as `python -m build_tools`)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build",
                       help="build the FMUs (build/fmus/ of a checkout, else the user cache)")
    p.add_argument("build_args", nargs=argparse.REMAINDER,
                   help="arguments passed to build_tools after `--` (e.g. -- --sanitize)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..fmus import build_tools

    argv = args.build_args[1:] if args.build_args[:1] == ["--"] else args.build_args
    return build_tools().main(argv)
