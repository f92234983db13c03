"""Argument helpers shared by several verbs; the valid ranges are in pyfmu_wrapper.limits.

Every verb's parser uses :class:`VerbParser`, whose help shows each option's default.
Options every verb has: ``--quiet`` (print nothing but errors). Verbs that run long also have
``--progress`` (:func:`add_output_control`); verbs that compute many steady states have
``--workers`` and ``--scheduler`` (:func:`add_execution`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import limits

# the options of every verb (tests/test_cli_help.py checks each verb's --help lists them)
COMMON_OPTIONS = ("--quiet",)
# the options of every verb that computes many steady states on dask
EXECUTION_OPTIONS = ("--workers", "--scheduler", "--progress")


class DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help with ``(default: VALUE)`` after every option whose help does not state its
    default itself; flags (store_true) and options without a value (None) explain their
    default in their help text instead."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        unset = any(action.default is v for v in (None, False, argparse.SUPPRESS))
        if "default" in text or unset or isinstance(action.default, (tuple, list)):
            return text
        return super()._get_help_string(action)


class VerbParser(argparse.ArgumentParser):
    """The parser of one verb: defaults shown in --help, and ``--quiet``."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", DefaultsFormatter)
        super().__init__(*args, **kwargs)
        if kwargs.get("add_help", True):
            self.add_argument("--quiet", action="store_true",
                              help="print nothing but errors (default: print the results)")


def add_speed_grid(p: argparse.ArgumentParser) -> None:
    """``--speeds FIRST LAST STEP`` [rpm], default 150 250 1."""
    p.add_argument("--speeds", type=float, nargs=3, default=(150.0, 250.0, 1.0),
                   metavar=("FIRST", "LAST", "STEP"),
                   help="speed grid [rpm] (default: 150 250 1)")


def add_output_control(p: argparse.ArgumentParser) -> None:
    """``--progress``: progress bars also when stderr is not a terminal (``--quiet``, which
    every verb has, turns them off)."""
    p.add_argument("--progress", action="store_true",
                   help="show progress bars also when stderr is not a terminal (default: "
                        "bars on a terminal only; none with --quiet)")


def progress_setting(args: argparse.Namespace) -> bool | None:
    """The ``enabled`` of pyfmu_wrapper.progress: False with --quiet, True with --progress,
    else None (bars on a terminal only)."""
    if getattr(args, "quiet", False):
        return False
    return True if getattr(args, "progress", False) else None


def add_execution(p: argparse.ArgumentParser, default_workers: int = 2,
                  serial: bool = True) -> None:
    """``--workers N`` (dask LocalCluster processes; 0 = serially in this process when
    ``serial``), ``--scheduler ADDRESS`` and ``--progress``."""
    what = "0 = serially, without dask" if serial else "at least 1"
    p.add_argument("--workers", type=int, default=default_workers,
                   help=f"dask LocalCluster worker processes ({what}; default: "
                        f"{default_workers})")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of a running dask scheduler to use instead of a "
                        "LocalCluster (default: start a LocalCluster of --workers)")
    add_output_control(p)


def check_execution(args: argparse.Namespace, serial: bool = True) -> None:
    """ValueError naming --workers when it is out of range (unchecked with --scheduler)."""
    if args.scheduler is None:
        limits.check_workers("--workers", args.workers, minimum=0 if serial else 1)


def workers_text(n_workers: int) -> str:
    """``serially`` for 0 workers, else ``on N worker(s)``."""
    if n_workers == 0:
        return "serially"
    return f"on {n_workers} worker{'s' if n_workers != 1 else ''}"


def add_overwrite(p: argparse.ArgumentParser) -> None:
    """``--overwrite``: replace the outputs of an earlier run in the output folder."""
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing outputs (default: refuse a non-empty output folder)")


def add_steady_outputs(p: argparse.ArgumentParser, default_out: str) -> None:
    """The options of the steady-state verbs after their settings: ``--crank-amplitude``,
    ``--path``, ``--out`` and ``--overwrite``."""
    p.add_argument("--crank-amplitude", type=float, default=None,
                   help="crank amplitude A [m] (default: the FMU's, 0.02955)")
    p.add_argument("--path", choices=("coupled", "cosim"), default="coupled",
                   help="CoupledRig or the co-simulated MainStructure + TMDCVT pair")
    p.add_argument("--out", type=Path, default=Path(default_out), help="output folder")
    add_overwrite(p)


def speed_grid(speeds: tuple[float, float, float]) -> np.ndarray:
    """FIRST, FIRST + STEP, ... up to LAST [rpm]; ValueError naming --speeds if a value lies
    outside limits.SPEED_RPM, STEP <= 0 or the grid exceeds limits.MAX_GRID_POINTS."""
    return limits.speed_grid(*speeds)


def excitation_params(crank_amplitude: float | None) -> dict[str, float]:
    """FMU parameters from ``--crank-amplitude`` (empty: the FMU's default); ValueError
    outside limits.AMPLITUDE_M."""
    if crank_amplitude is None:
        return {}
    return {"crank_amplitude": limits.check("--crank-amplitude", crank_amplitude,
                                            limits.AMPLITUDE_M)}
