"""The effect library on the Python side: for each candidate effect its RigEffects
parameter, the magnitude grid the surrogate is built on, and the map magnitude -> FMU
parameters. Equations: docs/diagnosis.md. A magnitude of 0 is always the nominal model."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: reference frequency of the belt flexibility magnitude phi = (OMEGA_REF / omega_b)^2 [rad/s]
OMEGA_REF = 25.0


@dataclass(frozen=True)
class Shape:
    """A shape parameter of an effect's law (a RigEffects parameter): ``base`` is its value in
    the single-parameter law, ``alt`` the value of the second surrogate table. The fitted
    shape is base + t (alt - base) with t in LEVELS, the model's ln A interpolated in t
    between the tables: linearly between base and alt, or (``mid_table``, a law whose ln A
    bends in t) quadratically through a third table at t = 1/2 (docs/diagnosis.md, "Effect
    families")."""

    parameter: str
    base: float
    alt: float
    mid_table: bool = False

    def value(self, t: float) -> float:
        return self.base + t * (self.alt - self.base)


#: fractions t of a shape's range [base, alt] the fits try
LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: ratio_bias values the ratio_offset family tries (no table: the true ratio r_set (1 + delta)
#: + beta is the table's at delta' = delta + beta / r_set, exact)
RATIO_BIAS_LEVELS = (-0.06, -0.04, -0.025, -0.012, 0.0, 0.012, 0.025, 0.04, 0.06)


@dataclass(frozen=True)
class Effect:
    """One candidate effect with a single fitted magnitude.

    name: effect name (diagnosis.json); parameter: the RigEffects parameter reported;
    unit: its unit; grid: magnitudes of the surrogate (fit coordinate, includes 0);
    to_fmu: magnitude -> {FMU parameter: value}; to_reported: magnitude -> reported value;
    affects_no_tmd: whether the no-TMD configuration sees the effect; speed_stride: evaluate
    every n-th speed of a setting and interpolate the log change in speed (costly DOFs);
    branch_jumps: the orbit may jump between coexisting branches as the magnitude grows
    (fitting.BranchAwareInterpolant)."""

    name: str
    parameter: str
    unit: str
    grid: tuple[float, ...]
    to_fmu: Callable[[float], dict[str, float]]
    to_reported: Callable[[float], float]
    affects_no_tmd: bool = False
    speed_stride: int = 1
    description: str = ""
    warm_start: bool = True
    branch_jumps: bool = False
    shapes: tuple[Shape, ...] = ()

    def variants(self) -> list[dict[str, float]]:
        """The FMU parameters of every surrogate table beyond the magnitude: {} for the base
        law, then one per shape at its alt value, then one per shape with a mid table at
        t = 1/2 (Surrogates.shape_tables in this order)."""
        return [{}, *({sh.parameter: sh.alt} for sh in self.shapes),
                *({sh.parameter: sh.value(0.5)} for sh in self.shapes if sh.mid_table)]

    def mid_variant(self, j: int) -> int | None:
        """The table variant (as in variants) of shape j's mid table, None without one."""
        if not self.shapes[j].mid_table:
            return None
        return 1 + len(self.shapes) + sum(sh.mid_table for sh in self.shapes[:j])


def _belt_fmu(phi: float) -> dict[str, float]:
    return {"belt_mode_frequency": OMEGA_REF / math.sqrt(phi) if phi > 0 else 0.0}


#: belt damping ratio of the belt family's second table: the damping of a rubber or
#: polymer belt span, ~0.02-0.2 of critical (a damping ratio of the belt mode; its loss
#: below the mode grows linearly with it, so a linear interpolant in it suffices)
BELT_DAMPING_ALT = 0.2

#: contact of the backlash candidate (the FMU's defaults are 1e5 N/m, 0.3 mm): stiffer and
#: sharper, so that the engaged teeth are nearer rigid (a soft contact is itself a series
#: compliance, which is the belt candidate's signature), as far as the solver cost allows.
#: Measured against the emulator's non-smooth 1e6 N/m dead zone at b = 1 mm, I = 7.2 / 12 kg
#: (13 speeds each): the shape of the log change agrees to 0.012 / 0.020 RMS once scaled
#: (1e5 N/m: 0.014 / 0.026; 3e5 N/m, 0.1 mm: 0.010 / 0.015 at 2x the cost), but the change is
#: ~1.7-2x the emulator's at the same b, so the fitted b is an effective gap for this contact
#: law (about half the true gap of a rigid mesh).
BACKLASH_CONTACT = {"backlash_contact_stiffness": 2e5, "backlash_smoothing": 1.5e-4}


def _backlash_fmu(b: float) -> dict[str, float]:
    return {"backlash_half_gap": b, **BACKLASH_CONTACT}


EFFECTS: dict[str, Effect] = {e.name: e for e in (
    Effect("backlash", "backlash_half_gap", "m", (0.0, 0.3e-3, 0.75e-3, 2e-3),
           _backlash_fmu, lambda b: b, speed_stride=3, branch_jumps=True,
           description="play 2b in the rack-and-pinion; the inerter is its own DOF, engaged "
                       "through a smooth stiff contact only across the gap"),
    Effect("belt_elasticity", "belt_mode_frequency", "rad/s", (0.0, 0.04, 0.1, 0.2, 0.35, 0.6),
           _belt_fmu, lambda phi: OMEGA_REF / math.sqrt(phi) if phi > 0 else math.inf,
           description="torsional belt spring between drive shaft and driven shaft + "
                       "flywheel; fitted as flexibility phi = (25 rad/s / omega_b)^2",
           shapes=(Shape("belt_ratio_exponent", 2.0, 0.0, mid_table=True),
                   Shape("belt_damping_ratio", 0.0, BELT_DAMPING_ALT))),
    Effect("support_friction", "support_friction_force", "N", (0.0, 3.0, 8.0, 16.0, 28.0),
           lambda f: {"support_friction_force": f}, lambda f: f, affects_no_tmd=True,
           description="dry friction F_s (2/pi) atan(v / v_s) in the main mass's bearings"),
    Effect("spring_nonlinearity", "tmd_spring_hardening", "1",
           (-0.0002, -0.0001, 0.0, 0.00015, 0.0003, 0.00045, 0.0006, 0.0008, 0.0011, 0.0015,
            0.0021, 0.003, 0.004, 0.0055),
           lambda h: {"tmd_spring_hardening": h}, lambda h: h, branch_jumps=True,
           description="TMD spring k u (1 + h (u / 0.01 m)^2), hardening (h > 0) or "
                       "softening (h < 0)"),
    Effect("ratio_offset", "ratio_offset", "1", (-0.06, -0.03, 0.0, 0.03, 0.06),
           lambda d: {"ratio_offset": d}, lambda d: d,
           description="CVT read-out mis-calibration: true r = r_set (1 + delta)"),
)}

INERTER_STATES = ("inerter_displacement", "inerter_velocity")
FLYWHEEL_STATES = ("flywheel_displacement", "flywheel_velocity")


def relaxed_states(params: dict[str, float]) -> tuple[str, ...]:
    """RigEffects states that do not act on the motion for these parameters: a degree of
    freedom whose effect is off relaxes to zero within ~1 ms (fmu_src/rig_effects/model.c,
    RELAX_TIME), so its period-map Jacobian column vanishes (steady_state inactive_states)."""
    out: tuple[str, ...] = ()
    if not params.get("tmd_attached", True):
        return ("relative_displacement", "relative_velocity") + INERTER_STATES + FLYWHEEL_STATES
    if not params.get("backlash_half_gap", 0.0) > 0.0:
        out += INERTER_STATES
    if not params.get("belt_mode_frequency", 0.0) > 0.0:
        out += FLYWHEEL_STATES
    return out


#: fixed solver/contact settings for the diagnosis' evaluations
EVAL_PARAMS = {"solver_rtol": 1e-6}


def fine_grid(effect: Effect, n: int = 241) -> np.ndarray:
    """Dense magnitudes over the surrogate range for the 1-D fits."""
    return np.linspace(min(effect.grid), max(effect.grid), n)
