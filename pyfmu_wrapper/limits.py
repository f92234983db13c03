"""The valid physical and computational ranges of every user input, in one place.

The command line (``pyfmu_wrapper.cli``) and the rig-data reader
(``pyfmu_wrapper.apps.diagnosis.data``) check their inputs against these ranges and reject
what lies outside with a message naming the option (or the file, line and column).

Why these ranges:

* Servo speed 10-2500 rpm. The paper's experiments cover 150-250 rpm; the crank-slider
  model holds for any speed, but below 10 rpm the excitation period (6 s) is so long that a
  steady state needs minutes of simulated time per point, and above 2500 rpm (42 Hz, 11x
  the main structure's natural frequency sqrt(7K/M) = 3.76 Hz = 226 rpm) the response is
  far above every resonance the TMD acts on and the default communication steps resolve a
  period with fewer than 10 points. That is a factor of 15 below and 10 above the paper's
  range.
* Amplitudes (crank amplitude, measured main-mass amplitude) > 0 and < 1 m: the rig's
  crank is 29.55 mm; a metre is far beyond any displacement the rig (or the linear spring
  model) can have.
* Simulated time: t_end > step > 0, at most MAX_STEPS communication steps per run.
* Grids: at most MAX_GRID_POINTS speeds per curve and MAX_SWEEP_POINTS steady states per
  sweep (one steady state takes 10-100 ms; the limits keep a run under a few hours).
* Workers: 0 (serial) up to MAX_WORKERS processes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Range:
    """An interval of valid values with its unit; ``lo_open``/``hi_open``: exclusive ends."""

    lo: float
    hi: float
    unit: str
    lo_open: bool = False
    hi_open: bool = False

    def text(self) -> str:
        lo = "(" if self.lo_open else "["
        hi = ")" if self.hi_open else "]"
        return f"{lo}{self.lo:g}, {self.hi:g}{hi} {self.unit}".rstrip()

    def contains(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below


SPEED_RPM = Range(10.0, 2500.0, "rpm")
AMPLITUDE_M = Range(0.0, 1.0, "m", lo_open=True, hi_open=True)
STEP_S = Range(1e-6, 1.0, "s")
T_END_S = Range(0.0, 1e5, "s", lo_open=True)
MAX_STEPS = 10_000_000
MAX_GRID_POINTS = 10_000
MAX_SWEEP_POINTS = 100_000
MAX_WORKERS = 256
DURATION_S = Range(0.0, 1e4, "s", lo_open=True)      # run-up ramp
HOLD_S = Range(0.0, 1e4, "s")                        # constant speed before/after a ramp


def check(option: str, value: float, rng: Range) -> float:
    """``value`` if it lies in ``rng``, else ValueError naming ``option``."""
    v = float(value)
    if not rng.contains(v):
        raise ValueError(f"{option} {value:g}: outside the valid range {rng.text()}")
    return v


def check_workers(option: str, n: int, minimum: int = 0) -> int:
    """``minimum`` (0: serial) .. MAX_WORKERS; a cluster without workers would wait forever."""
    if not minimum <= n <= MAX_WORKERS:
        lo = "0 (serial)" if minimum == 0 else str(minimum)
        raise ValueError(f"{option} {n}: must be {lo} .. {MAX_WORKERS} worker processes "
                         "(a cluster without workers never finishes)")
    return n


def check_time(t_end: float, step: float | None, t_end_option: str = "--t-end",
               step_option: str = "--step") -> None:
    """t_end in T_END_S, step in STEP_S, t_end > step, at most MAX_STEPS steps."""
    check(t_end_option, t_end, T_END_S)
    if step is None:
        return
    check(step_option, step, STEP_S)
    if t_end <= step:
        raise ValueError(f"{t_end_option} {t_end:g} must be > {step_option} {step:g} "
                         "(at least two communication points)")
    if t_end / step > MAX_STEPS:
        raise ValueError(f"{t_end_option} {t_end:g} / {step_option} {step:g} = "
                         f"{t_end / step:.3g} steps: more than the maximum {MAX_STEPS}")


def speed_grid(first: float, last: float, step: float, option: str = "--speeds"
               ) -> np.ndarray:
    """FIRST, FIRST + STEP, ... up to LAST [rpm]: FIRST and LAST in SPEED_RPM, FIRST <= LAST,
    STEP > 0 and at most MAX_GRID_POINTS points."""
    for name, v in (("FIRST", first), ("LAST", last), ("STEP", step)):
        if not math.isfinite(v):
            raise ValueError(f"{option} {name} {v}: not a finite number")
    for name, v in (("FIRST", first), ("LAST", last)):
        if not SPEED_RPM.contains(v):
            raise ValueError(f"{option} {name} {v:g}: outside the valid speeds_rpm range "
                             f"{SPEED_RPM.text()}")
    if last < first:
        raise ValueError(f"{option}: LAST {last:g} < FIRST {first:g}")
    if step <= 0:
        raise ValueError(f"{option} STEP {step:g} must be > 0")
    n = math.floor((last - first) / step + 1e-9) + 1
    if n > MAX_GRID_POINTS:
        raise ValueError(f"{option} {first:g} {last:g} {step:g}: {n} speeds, more than the "
                         f"maximum grid size {MAX_GRID_POINTS}")
    return first + step * np.arange(n)
