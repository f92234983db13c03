"""Rig data format: CSV ``config,ratio,speed_rpm,amplitude_m`` (+ optional
``tmd_amplitude_m``, ``repeat``, ``direction``) with an optional JSON sidecar of nominal
parameter overrides. Any malformed input raises :class:`DataError` naming line and column.

Reading is split by concern: :func:`read_sidecar` (the JSON overrides), :func:`read_rows`
(header and raw rows of the CSV, with the line-level checks), :func:`parse_row` (one row's
values) and :func:`build_dataset` (rows -> points, duplicates, the non-empty check);
:func:`read_dataset` runs them in that order.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from ... import limits

REQUIRED = ("config", "ratio", "speed_rpm", "amplitude_m")
OPTIONAL = ("tmd_amplitude_m", "repeat", "direction")
CONFIGS = ("no_tmd", "tmd")
DIRECTIONS = ("", "up", "down")
MAX_FIELD_CHARS = 1000          # no valid cell is longer; a longer one is reported, not read
# sidecar parameters that are amplitudes [m]: limits.AMPLITUDE_M
AMPLITUDE_PARAMS = ("crank_amplitude",)


class DataError(ValueError):
    """A malformed data file; the message names the file, line and column."""


@dataclass(frozen=True)
class Point:
    """One measured steady state.

    config: "no_tmd" or "tmd"; ratio: CVT ratio setting [-] (None without TMD);
    speed_rpm: commanded servo speed [rpm]; amplitude_m: main-mass amplitude, half
    peak-to-peak [m]; line: line number in the CSV file."""

    config: str
    ratio: float | None
    speed_rpm: float
    amplitude_m: float
    line: int
    tmd_amplitude_m: float | None = None
    repeat: int = 0
    direction: str = ""

    @property
    def setting(self) -> tuple[str, float | None]:
        """A setting = config + ratio (held out in two halves, selection.cv_groups)."""
        return (self.config, self.ratio)


@dataclass
class Dataset:
    """Points of one rig data file plus the nominal parameter overrides [SI]."""

    points: list[Point]
    params: dict[str, float] = field(default_factory=dict)
    path: Path | None = None

    def settings(self) -> list[tuple[str, float | None]]:
        """Distinct settings, no_tmd first, then by ratio."""
        s = {p.setting for p in self.points}
        return sorted(s, key=lambda k: (k[0] != "no_tmd", k[1] or 0.0))


@dataclass(frozen=True)
class Sidecar:
    """The JSON sidecar of a data file: its path (None: no sidecar) and the parameter
    overrides it holds [SI]."""

    path: Path | None
    params: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Row:
    """One non-blank data row of the CSV: its line number (the header is line 1) and its
    cells by column name, stripped of surrounding blanks."""

    line: int
    cells: dict[str, str]


@dataclass(frozen=True)
class RatioRange:
    """The CVT ratio range [cvt_ratio_min, cvt_ratio_max] a ``tmd`` row must lie in."""

    lo: float
    hi: float


# -- sidecar ---------------------------------------------------------------------------------

def sidecar_path(csv_path: Path) -> Path | None:
    """``DATA.json`` or ``DATA.csv.json`` next to ``DATA.csv``, if present."""
    for cand in (csv_path.with_suffix(".json"), csv_path.with_name(csv_path.name + ".json")):
        if cand.exists():
            return cand
    return None


def read_sidecar(csv_path: Path, known_params: Mapping[str, float],
                 bounds: Mapping[str, tuple[float | None, float | None]] | None = None
                 ) -> Sidecar:
    """The sidecar of ``csv_path`` (none: no overrides). Its keys must be known parameters,
    its values finite numbers within ``bounds`` (the model's min, max; None: unbounded)
    and, for amplitudes, within limits.AMPLITUDE_M."""
    side = sidecar_path(csv_path)
    if side is None:
        return Sidecar(None)
    if side.is_dir():
        raise DataError(f"{side}: is a folder, not a JSON sidecar")
    try:
        raw = json.loads(_decode(side.read_bytes(), side))
    except json.JSONDecodeError as exc:
        raise DataError(f"{side}: line {exc.lineno}, column {exc.colno}: invalid JSON: "
                        f"{exc.msg}") from None
    if not isinstance(raw, dict):
        raise DataError(f"{side}: line 1, column 1: must be a JSON object of parameters")
    params: dict[str, float] = {}
    for k, v in raw.items():
        if k not in known_params:
            raise DataError(f"{side}: key '{k}': unknown parameter; known: "
                            f"{', '.join(sorted(known_params))}")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise DataError(f"{side}: key '{k}': {v!r} is not a finite number")
        if k in AMPLITUDE_PARAMS and not limits.AMPLITUDE_M.contains(v):
            raise DataError(f"{side}: key '{k}': {v!r} is outside the valid range "
                            f"{limits.AMPLITUDE_M.text()}")
        lo, hi = (bounds or {}).get(k, (None, None))
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise DataError(f"{side}: key '{k}': {v!r} is outside the model's range "
                            f"[{'-inf' if lo is None else f'{lo:g}'}, "
                            f"{'inf' if hi is None else f'{hi:g}'}]")
        params[k] = float(v)
    return Sidecar(side, params)


# -- CSV rows --------------------------------------------------------------------------------

def _decode(raw: bytes, path: Path) -> str:
    """UTF-8 text (a leading byte-order mark, as spreadsheet programs write it, is dropped);
    DataError naming line and column of the first byte that is not UTF-8."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        start = 3 if raw.startswith(b"\xef\xbb\xbf") else 0
        before = raw[start:exc.start]
        line = before.count(b"\n") + 1
        col = len(before[before.rfind(b"\n") + 1:].decode("utf-8", errors="replace")) + 1
        raise DataError(f"{path}: line {line}, column {col}: byte 0x{raw[exc.start]:02x} "
                        "is not UTF-8 text (save the file as UTF-8)") from None

def _check_header(header: list[str], path: Path) -> None:
    """Every required column present; no unknown or duplicate column."""
    for col in REQUIRED:
        if col not in header:
            raise DataError(f"{path}: line 1, column '{col}': missing required column "
                            f"(header must contain {','.join(REQUIRED)})")
    for i, col in enumerate(header):
        if col not in REQUIRED + OPTIONAL:
            raise DataError(f"{path}: line 1, column {i + 1} '{col}': unknown column; "
                            f"allowed: {', '.join(REQUIRED + OPTIONAL)}")
        if header.count(col) > 1:
            raise DataError(f"{path}: line 1, column '{col}': duplicate column")


def read_rows(f: TextIO, path: Path) -> Iterator[Row]:
    """The data rows of an open CSV file, after checking its header (line 1). Blank rows are
    skipped; a row with a field count other than the header's is an error. Lazy: an error
    in a row is raised when that row is reached."""
    reader = csv.reader(f)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise DataError(f"{path}: line 1: empty file, expected header "
                        f"{','.join(REQUIRED)}") from None
    except csv.Error as exc:
        raise DataError(f"{path}: line 1: {exc}") from None
    if header:
        header[0] = header[0].lstrip("\ufeff")   # a BOM that survived decoding
    _check_header(header, path)
    idx = {c: header.index(c) for c in header}
    rows = iter(reader)
    lineno = 1
    while True:
        try:
            row = next(rows)
        except StopIteration:
            return
        except csv.Error as exc:
            raise DataError(f"{path}: line {reader.line_num}: {exc}") from None
        lineno += 1
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise DataError(f"{path}: line {lineno}: {len(row)} fields, header has "
                            f"{len(header)}")
        for c, i in idx.items():
            if len(row[i]) > MAX_FIELD_CHARS:
                raise DataError(f"{path}: line {lineno}, column '{c}': field of "
                                f"{len(row[i])} characters, more than {MAX_FIELD_CHARS}")
        yield Row(lineno, {c: row[i].strip() for c, i in idx.items()})


# -- one row ---------------------------------------------------------------------------------

def _float(text: str, where: str, col: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DataError(f"{where}, column '{col}': {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DataError(f"{where}, column '{col}': {text!r} is not finite")
    return v


def _ratio(cell: Mapping[str, str], where: str, rng: RatioRange) -> float | None:
    """None for no_tmd (the cell must be empty); for tmd a number within the CVT range."""
    if cell["config"] == "no_tmd":
        if cell["ratio"]:
            raise DataError(f"{where}, column 'ratio': must be empty for no_tmd")
        return None
    if not cell["ratio"]:
        raise DataError(f"{where}, column 'ratio': required for tmd")
    ratio = _float(cell["ratio"], where, "ratio")
    if not rng.lo <= ratio <= rng.hi:
        raise DataError(f"{where}, column 'ratio': {ratio} is outside the CVT "
                        f"range [{rng.lo}, {rng.hi}]")
    return ratio


def _optional_cells(cell: Mapping[str, str], where: str
                    ) -> tuple[float | None, int, str]:
    """tmd_amplitude_m (>= 0, None if empty), repeat (non-negative integer, 0 if empty) and
    direction (up, down or empty)."""
    tmd_amp = None
    if cell.get("tmd_amplitude_m"):
        tmd_amp = _float(cell["tmd_amplitude_m"], where, "tmd_amplitude_m")
        if tmd_amp < 0:
            raise DataError(f"{where}, column 'tmd_amplitude_m': {tmd_amp} < 0")
    repeat = 0
    if cell.get("repeat"):
        rv = _float(cell["repeat"], where, "repeat")
        if rv != int(rv) or rv < 0:
            raise DataError(f"{where}, column 'repeat': {cell['repeat']!r} must be "
                            "a non-negative integer")
        repeat = int(rv)
    direction = cell.get("direction", "")
    if direction not in DIRECTIONS:
        raise DataError(f"{where}, column 'direction': {direction!r} must be up, "
                        "down or empty")
    return tmd_amp, repeat, direction


def parse_row(row: Row, path: Path, rng: RatioRange) -> Point:
    """The measured point of one row, every value checked (config, ratio in ``rng`` for tmd,
    speed and amplitude > 0, the optional columns)."""
    where = f"{path}: line {row.line}"
    cell = row.cells
    config = cell["config"]
    if config not in CONFIGS:
        raise DataError(f"{where}, column 'config': {config!r} must be one of "
                        f"{', '.join(CONFIGS)}")
    ratio = _ratio(cell, where, rng)
    speed = _float(cell["speed_rpm"], where, "speed_rpm")
    if speed <= 0:
        raise DataError(f"{where}, column 'speed_rpm': {speed} must be > 0")
    if not limits.SPEED_RPM.contains(speed):
        raise DataError(f"{where}, column 'speed_rpm': {speed:g} is outside the valid range "
                        f"{limits.SPEED_RPM.text()}")
    amp = _float(cell["amplitude_m"], where, "amplitude_m")
    if amp <= 0:
        raise DataError(f"{where}, column 'amplitude_m': {amp} must be > 0 "
                        "(negative or zero amplitude)")
    if not limits.AMPLITUDE_M.contains(amp):
        raise DataError(f"{where}, column 'amplitude_m': {amp:g} is outside the valid range "
                        f"{limits.AMPLITUDE_M.text()}")
    tmd_amp, repeat, direction = _optional_cells(cell, where)
    return Point(config, ratio, speed, amp, row.line, tmd_amp, repeat, direction)


# -- dataset ---------------------------------------------------------------------------------

def build_dataset(rows: Iterable[Row], path: Path, params: dict[str, float],
                  rng: RatioRange) -> Dataset:
    """Parse every row into a point; a second row with the same config, ratio, speed,
    repeat and direction is an error, and so is a file without data rows."""
    points: list[Point] = []
    seen: dict[tuple, int] = {}
    for row in rows:
        pt = parse_row(row, path, rng)
        key = (pt.config, pt.ratio, pt.speed_rpm, pt.repeat, pt.direction)
        if key in seen:
            raise DataError(f"{path}: line {row.line}, column 'speed_rpm': duplicate row "
                            f"(same config, ratio, speed_rpm, repeat, direction as line "
                            f"{seen[key]})")
        seen[key] = row.line
        points.append(pt)
    if not points:
        raise DataError(f"{path}: line 2: no data rows")
    return Dataset(points, params, path)


def _bound(v: object) -> float | None:
    try:
        return None if v is None else float(v)
    except (TypeError, ValueError):
        return None


def read_dataset(path: str | Path, known_params: Mapping[str, float] | None = None
                 ) -> Dataset:
    """Read and validate a rig data CSV (and its sidecar). ``known_params``: the model's
    nominal parameters (defaults: RigEffects' start values), used for the ratio range and
    to reject unknown sidecar keys."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such data file")
    if path.is_dir():
        raise DataError(f"{path}: is a folder, not a data file (CSV)")
    bounds = None
    if known_params is None:
        from ... import fmus

        fi = fmus.info("RigEffects")
        known_params = fi.parameters()
        bounds = {n: (_bound(v.min), _bound(v.max)) for n, v in fi.variables.items()}
    side = read_sidecar(path, known_params, bounds)
    p = {**known_params, **side.params}
    rng = RatioRange(p["cvt_ratio_min"], p["cvt_ratio_max"])
    text = _decode(path.read_bytes(), path)
    return build_dataset(read_rows(io.StringIO(text, newline=""), path), path, side.params,
                         rng)
