"""python -m build_tools [--out DIR] [--sanitize] [--only ID ...] [--cross-check XC]

Builds every model in fmu_src/ into DIR/fmus/<ModelIdentifier>.fmu (FMI 2.0) and
DIR/fmus/fmi3/<ModelIdentifier>.fmu (FMI 3.0), both Model Exchange + Co-Simulation (offline,
reproducible: same sources -> byte-identical FMUs on the same compiler), and the co-simulation
master's native loop into DIR/host/ (build_tools/host.py). DIR defaults to
build/ in a source checkout; installed from the wheel (as pyfmu_wrapper._build) to the
per-user cache folder $XDG_CACHE_HOME/pyfmu_wrapper (~/.cache/pyfmu_wrapper), never into
site-packages. --cross-check XC also writes the FMI 2.0 FMUs in the layout of the FMI
cross-check repository under XC (build_tools/crosscheck.py)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from . import cross, crosscheck, docs, host, package, ssp, tables

VERSION = "0.1.0"


def user_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/pyfmu_wrapper``, or ``~/.cache/pyfmu_wrapper`` when it is unset or
    empty (the XDG base-directory rule)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pyfmu_wrapper"


def default_out() -> Path:
    """build/ of a source checkout (the folder holding pyproject.toml and fmu_src/), else
    :func:`user_cache_dir`."""
    if (tables.ROOT / "pyproject.toml").is_file():
        return tables.ROOT / "build"
    return user_cache_dir()


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The build options (also those of ``python -m pyfmu_wrapper build``)."""
    ap.add_argument("--out", type=Path, default=default_out(),
                    help=f"build directory (default: {default_out()})")
    ap.add_argument("--sanitize", action="store_true",
                    help="ASan+UBSan build into <out>/fmus-asan/ (for the compliance suite)")
    ap.add_argument("--only", nargs="*", default=None,
                    help="model identifiers to build (default: all)")
    ap.add_argument("--no-fmi3", action="store_true",
                    help="skip the FMI 3.0 variants (<out>/fmus/fmi3/) and <out>/CoupledRig.ssp")
    ap.add_argument("--cross-check", type=Path, default=None, metavar="DIR",
                    help="also export the FMI 2.0 FMUs in the FMI cross-check layout under "
                         "DIR (fmus/2.0/{cs,me}/<platform>/tmd-cvt/<version>/<model>/; "
                         "default: no export)")
    ap.add_argument("--fmucheck", default=os.environ.get("FMUCHECK"), metavar="EXE",
                    help="FMI Compliance Checker for --cross-check (default: $FMUCHECK; "
                         "without it no _cc.log is written)")
    ap.add_argument("--docs", action="store_true",
                    help="also rewrite the generated variable tables "
                         "(docs/variables.md, README.md)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m build_tools", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return run(ap.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """Build what ``args`` (the options of add_arguments) asks for; 1 on a build error,
    2 on contradictory options."""
    if args.cross_check is not None and args.sanitize:
        print("build_tools: error: --cross-check exports the regular FMUs, not the --sanitize "
              "build", file=sys.stderr)
        return 2
    try:
        models = tables.all_models()
        if args.only:
            models = [m for m in models if m.identifier in args.only]
        fmu_dir = args.out / ("fmus-asan" if args.sanitize else "fmus")
        if not args.sanitize and cross.missing_line():
            print(cross.missing_line())
        for m in models:
            fmu = package.package(m, args.out, fmu_dir, VERSION, sanitize=args.sanitize)
            print(f"built {fmu}")
        if not args.sanitize and {"MainStructure", "TMDCVT"} <= {m.identifier for m in models}:
            print(f"built {host.build(args.out)}")   # the co-simulation master's loop
        if not args.no_fmi3:
            for m in models:
                fmu = package.package(m, args.out, fmu_dir / "fmi3", VERSION,
                                      sanitize=args.sanitize, fmi_version=3)
                print(f"built {fmu}")
            if not args.sanitize and {"MainStructure", "TMDCVT"} <= {m.identifier
                                                                     for m in models}:
                print(f"wrote {ssp.write(models, fmu_dir, args.out / 'CoupledRig.ssp')}")
        if args.cross_check is not None:
            done = crosscheck.export(fmu_dir, args.cross_check, VERSION, args.fmucheck,
                                     models=[m.identifier for m in models])
            failed = [f"{m.fmi_type}/{m.model}" for m in done.models if m.import_problem]
            print(f"wrote {len(done.models)} cross-check folders under {args.cross_check}"
                  + (f"; import failed: {', '.join(failed)}" if failed else ""))
        if args.docs:
            print(f"wrote {docs.write(tables.all_models())}")
            print(f"updated {docs.update_readme(tables.all_models())}")
    except (tables.TableError, package.BuildError, ValueError) as exc:
        print(f"build_tools: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
