"""The amplitude convention of the kinematic excitation K A cos(w t) (eqs 12 and 14).

The paper prints A = 0.02955 m (``crank_amplitude``, the FMUs' default), but its own figures
and no-TMD numbers (0.044 / 0.256 / 0.051 m) match an effective amplitude of A / 2 (see
MODEL_NOTES and pyfmu_wrapper.apps.paper). Two named conventions:

``as_printed``   crank_amplitude = 0.02955 m, A as eq 14 prints it (the FMU default);
``paper_scale``  crank_amplitude = 0.014775 m, A / 2, the scale of the paper's figures.

A convention is simulated with its own crank_amplitude: dry friction makes the response
nonlinear in the excitation, so results are never rescaled from one convention to the other.
An explicit ``crank_amplitude`` (``--crank-amplitude``) is the convention ``custom``; giving
it together with a named convention is an error naming both.

Every output states its convention with one rule: every JSON document carries the fields of
:meth:`Convention.fields` (``convention``, ``crank_amplitude_m``, ``convention_description``);
every CSV ``NAME.csv`` has a JSON ``NAME.json`` next to it carrying the same fields (the
verb's own JSON where it writes one of that name, otherwise a sidecar from
:func:`write_csv_sidecar`); every plot names it in its title (:attr:`Convention.label`).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CRANK_AMPLITUDE_M = 0.02955          # A as printed in Sec 3 and eq 14 [m]
DEFAULT = "as_printed"


@dataclass(frozen=True)
class Convention:
    """A named excitation amplitude: ``crank_amplitude_m`` [m] is what the FMUs simulate."""

    name: str
    crank_amplitude_m: float
    description: str

    @property
    def label(self) -> str:
        """Short text for plot titles, e.g. ``A as printed (0.02955 m)``."""
        what = {"as_printed": "A as printed", "paper_scale": "A/2, paper scale"}
        return f"{what.get(self.name, 'A set explicitly')} ({self.crank_amplitude_m:g} m)"

    def params(self) -> dict[str, float]:
        """The FMU parameter that realises the convention."""
        return {"crank_amplitude": self.crank_amplitude_m}

    def fields(self) -> dict[str, Any]:
        """The fields every output document carries."""
        return {"convention": self.name, "crank_amplitude_m": self.crank_amplitude_m,
                "convention_description": self.description}


CONVENTIONS: dict[str, Convention] = {
    "as_printed": Convention(
        "as_printed", CRANK_AMPLITUDE_M,
        "excitation K*A*cos(wt) with A = 0.02955 m as printed in eq 14 (the FMU default)"),
    "paper_scale": Convention(
        "paper_scale", CRANK_AMPLITUDE_M / 2,
        "excitation with A/2 = 0.014775 m, the scale the paper's figures and numbers match"),
}


def get(name: str, option: str = "convention") -> Convention:
    """The named convention; ValueError naming ``option`` for an unknown name."""
    try:
        return CONVENTIONS[name]
    except (KeyError, TypeError):
        raise ValueError(f"{option} {name!r}: unknown; choose one of "
                         f"{', '.join(CONVENTIONS)}") from None


def resolve(name: str | None, crank_amplitude: float | None = None, *,
            option: str = "convention", amplitude_option: str = "crank_amplitude"
            ) -> Convention:
    """The convention of a run: ``name`` (default ``as_printed``), or ``custom`` for an
    explicit ``crank_amplitude`` [m]. ValueError naming both options if both are given, and
    naming ``amplitude_option`` for a non-finite or non-positive amplitude."""
    if name is not None and crank_amplitude is not None:
        raise ValueError(f"{option} {name} and {amplitude_option} {crank_amplitude:g}: give "
                         f"one of them (the convention sets crank_amplitude)")
    if crank_amplitude is None:
        return get(DEFAULT if name is None else name, option)
    a = float(crank_amplitude)
    if not (math.isfinite(a) and a > 0):
        raise ValueError(f"{amplitude_option} {crank_amplitude!r}: must be a finite number "
                         "> 0 [m]")
    return Convention("custom", a, f"excitation with crank_amplitude = {a:g} m set "
                      "explicitly")


def from_params(name: str | None, params: Mapping[str, float] | None = None, *,
                option: str = "convention") -> tuple[Convention, dict[str, float]]:
    """Library form of :func:`resolve`: the convention and the parameters to simulate
    (``params`` with the convention's crank_amplitude). A ``crank_amplitude`` in ``params``
    together with ``name`` is an error naming both."""
    p = dict(params or {})
    conv = resolve(name, p.get("crank_amplitude"), option=option)
    p.update(conv.params())
    return conv, p


def add_convention(parser: argparse.ArgumentParser) -> None:
    """``--convention as_printed|paper_scale`` (omitted: as_printed, the FMU default)."""
    parser.add_argument(
        "--convention", choices=tuple(CONVENTIONS), default=None,
        help="excitation amplitude convention: as_printed = A = 0.02955 m as eq 14 prints it "
             "(default, the FMU default), paper_scale = A/2 = 0.014775 m, the scale of the "
             "paper's figures; simulated with that amplitude, never rescaled; not together "
             "with --crank-amplitude")


def from_args(args: argparse.Namespace) -> Convention:
    """The convention of parsed CLI arguments (``--convention``, ``--crank-amplitude`` if
    the verb has it)."""
    return resolve(getattr(args, "convention", None), getattr(args, "crank_amplitude", None),
                   option="--convention", amplitude_option="--crank-amplitude")


def stamp(doc: Mapping[str, Any], conv: Convention) -> dict[str, Any]:
    """``doc`` with the convention's fields first."""
    return {**conv.fields(), **doc}


def write_csv_sidecar(csv_path: Path | str, conv: Convention,
                      extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``NAME.json`` next to ``NAME.csv`` stating the CSV's convention (and ``extra``
    fields); returns its path."""
    csv_path = Path(csv_path)
    doc = stamp({"csv": csv_path.name, **(extra or {})}, conv)
    side = csv_path.with_suffix(".json")
    from .outputs import json_text

    side.write_text(json_text(doc, indent=1) + "\n")
    return side


def read_csv_convention(csv_path: Path | str) -> str:
    """The convention name stated for ``NAME.csv`` (in ``NAME.json``); ValueError if none."""
    side = Path(csv_path).with_suffix(".json")
    try:
        doc = json.loads(side.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{side}: no convention sidecar ({exc})") from None
    if not isinstance(doc, dict) or "convention" not in doc:
        raise ValueError(f"{side}: key 'convention' missing")
    return str(doc["convention"])


def stamp_json_file(path: Path | str, conv: Convention) -> Path:
    """Add the convention's fields to the JSON object in ``path`` (written by a writer that
    does not know conventions, e.g. SweepResult.to_json)."""
    from .outputs import json_text

    path = Path(path)
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: not a JSON object")
    path.write_text(json_text(stamp(doc, conv), indent=1))
    return path
