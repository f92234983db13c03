"""Rig data format: CSV ``config,ratio,speed_rpm,amplitude_m`` (+ optional
``tmd_amplitude_m``, ``repeat``, ``direction``) with an optional JSON sidecar of nominal
parameter overrides. Any malformed input raises :class:`DataError` naming line and column.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

REQUIRED = ("config", "ratio", "speed_rpm", "amplitude_m")
OPTIONAL = ("tmd_amplitude_m", "repeat", "direction")
CONFIGS = ("no_tmd", "tmd")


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
        """A setting = config + ratio (the unit of leave-one-setting-out)."""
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


def sidecar_path(csv_path: Path) -> Path | None:
    """``DATA.json`` or ``DATA.csv.json`` next to ``DATA.csv``, if present."""
    for cand in (csv_path.with_suffix(".json"), csv_path.with_name(csv_path.name + ".json")):
        if cand.exists():
            return cand
    return None


def _float(text: str, where: str, col: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise DataError(f"{where}, column '{col}': {text!r} is not a number") from None
    if not math.isfinite(v):
        raise DataError(f"{where}, column '{col}': {text!r} is not finite")
    return v


def read_dataset(path: str | Path, known_params: Mapping[str, float] | None = None
                 ) -> Dataset:
    """Read and validate a rig data CSV (and its sidecar). ``known_params``: the model's
    nominal parameters (defaults: RigEffects' start values), used for the ratio range and
    to reject unknown sidecar keys."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such data file")
    if known_params is None:
        from ... import fmus

        known_params = fmus.info("RigEffects").parameters()
    params: dict[str, float] = {}
    side = sidecar_path(path)
    if side is not None:
        try:
            raw = json.loads(side.read_text())
        except json.JSONDecodeError as exc:
            raise DataError(f"{side}: line {exc.lineno}, column {exc.colno}: invalid JSON: "
                            f"{exc.msg}") from None
        if not isinstance(raw, dict):
            raise DataError(f"{side}: line 1, column 1: must be a JSON object of parameters")
        for k, v in raw.items():
            if k not in known_params:
                raise DataError(f"{side}: key '{k}': unknown parameter; known: "
                                f"{', '.join(sorted(known_params))}")
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise DataError(f"{side}: key '{k}': {v!r} is not a finite number")
            params[k] = float(v)
    p = {**known_params, **params}
    r_lo, r_hi = p["cvt_ratio_min"], p["cvt_ratio_max"]
    points: list[Point] = []
    seen: dict[tuple, int] = {}
    with path.open(newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise DataError(f"{path}: line 1: empty file, expected header "
                            f"{','.join(REQUIRED)}") from None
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
        idx = {c: header.index(c) for c in header}
        for lineno, row in enumerate(reader, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            where = f"{path}: line {lineno}"
            if len(row) != len(header):
                raise DataError(f"{where}: {len(row)} fields, header has {len(header)}")
            cell = {c: row[i].strip() for c, i in idx.items()}
            config = cell["config"]
            if config not in CONFIGS:
                raise DataError(f"{where}, column 'config': {config!r} must be one of "
                                f"{', '.join(CONFIGS)}")
            if config == "no_tmd":
                if cell["ratio"]:
                    raise DataError(f"{where}, column 'ratio': must be empty for no_tmd")
                ratio = None
            else:
                if not cell["ratio"]:
                    raise DataError(f"{where}, column 'ratio': required for tmd")
                ratio = _float(cell["ratio"], where, "ratio")
                if not r_lo <= ratio <= r_hi:
                    raise DataError(f"{where}, column 'ratio': {ratio} is outside the CVT "
                                    f"range [{r_lo}, {r_hi}]")
            speed = _float(cell["speed_rpm"], where, "speed_rpm")
            if speed <= 0:
                raise DataError(f"{where}, column 'speed_rpm': {speed} must be > 0")
            amp = _float(cell["amplitude_m"], where, "amplitude_m")
            if amp <= 0:
                raise DataError(f"{where}, column 'amplitude_m': {amp} must be > 0 "
                                "(negative or zero amplitude)")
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
            if direction not in ("", "up", "down"):
                raise DataError(f"{where}, column 'direction': {direction!r} must be up, "
                                "down or empty")
            key = (config, ratio, speed, repeat, direction)
            if key in seen:
                raise DataError(f"{where}, column 'speed_rpm': duplicate row (same config, "
                                f"ratio, speed_rpm, repeat, direction as line {seen[key]})")
            seen[key] = lineno
            points.append(Point(config, ratio, speed, amp, lineno, tmd_amp, repeat,
                                direction))
    if not points:
        raise DataError(f"{path}: line 2: no data rows")
    return Dataset(points, params, path)
