"""Effects a real rig may have: formulations and magnitude priors, and nominal perturbations."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .params import NOMINAL, RigParams

LIBRARY_EFFECTS = ("backlash", "belt_elasticity", "support_friction", "spring_nonlinearity",
                   "ratio_offset")
OUTSIDE_EFFECTS = ("frame_mode", "main_spring_error")

FORMULATIONS = {
    "backlash": ("impact", "dead_zone", "hard_stop"),
    "belt_elasticity": ("driven", "drive", "stretch"),
    "support_friction": ("coulomb", "coulomb_viscous", "stribeck"),
    "spring_nonlinearity": ("cubic", "quadratic", "cubic_quadratic"),
    "ratio_offset": ("offset", "gain", "offset_gain"),
    "frame_mode": ("frame_mode",),
    "main_spring_error": ("main_spring_error",),
}

# nominal perturbation priors: uniform, relative half-widths
PERTURBATION = {"d": 0.30, "c_const": 0.20, "c_I": 0.20, "k": 0.03, "m": 0.02, "M": 0.01,
                "K": 0.015, "C": 0.25, "I1": 0.05, "I2": 0.05}

U_REF = 0.1  # reference TMD stroke for the spring-nonlinearity strengths [m]
V_REF = 0.1  # reference impact velocity for the Hunt-Crossley damping [m/s]
I_REF = 7.0  # inertance used to size contact damping [kg]


@dataclass(frozen=True)
class EffectDraw:
    effect: str
    formulation: str
    magnitudes: dict = field(default_factory=dict)  # the drawn physical parameters
    fields: dict = field(default_factory=dict)  # RigParams fields to set


def perturb(rng: np.random.Generator, base: RigParams = NOMINAL) -> tuple[RigParams, dict]:
    """Nominal parameters drawn uniformly within PERTURBATION; returns params and the values."""
    vals = {n: getattr(base, n) * (1.0 + rng.uniform(-w, w)) for n, w in PERTURBATION.items()}
    return base.with_(**vals), vals


def _sign(rng: np.random.Generator) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def _loguniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_effect(rng: np.random.Generator, effect: str, p: RigParams,
                formulation: str | None = None, strength: float | None = None) -> EffectDraw:
    """Draw one effect. strength in [0, 1] places the magnitude inside its prior (None: random)."""
    forms = FORMULATIONS.get(effect)
    if forms is None:
        raise ValueError(f"effect: unknown effect {effect!r}")
    form = formulation or forms[int(rng.integers(len(forms)))]
    if form not in forms:
        raise ValueError(f"formulation: {form!r} is not one of {forms} for {effect}")
    u = float(rng.random()) if strength is None else float(strength)

    def lin(lo: float, hi: float) -> float:
        return lo + u * (hi - lo)

    def log(lo: float, hi: float) -> float:
        return math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))

    mu = I_REF * p.m / (I_REF + p.m)
    if effect == "backlash":
        play = lin(0.5e-3, 3.0e-3)
        if form == "impact":
            kc = _loguniform(rng, 1e6, 5e6)
            e = rng.uniform(0.3, 0.8)
            zeta = -math.log(e) / math.sqrt(math.pi**2 + math.log(e) ** 2)
            cc = 2.0 * zeta * math.sqrt(kc * mu)
            mags = {"play_m": play, "k_contact_N_per_m": kc, "restitution": e}
            flds = {"bl_k": kc, "bl_c": cc}
        elif form == "dead_zone":
            kc = _loguniform(rng, 3e4, 3e5)
            zeta = rng.uniform(0.05, 0.3)
            eps = 0.5 * play * rng.uniform(0.05, 0.2)
            mags = {"play_m": play, "k_contact_N_per_m": kc, "damping_ratio": zeta,
                    "smoothing_m": eps}
            flds = {"bl_k": kc, "bl_c": 2.0 * zeta * math.sqrt(kc * mu), "bl_eps": eps}
        else:
            kh = _loguniform(rng, 3e8, 3e9)
            e = rng.uniform(0.6, 0.9)
            mags = {"play_m": play, "k_hertz_N_per_m1.5": kh, "restitution_at_0.1m_per_s": e}
            flds = {"bl_k": kh, "bl_c": 1.5 * (1.0 - e) / V_REF}
        return EffectDraw(effect, form, mags, {"backlash": form, "bl_play": play, **flds})
    if effect == "belt_elasticity":
        f_rpm = log(3000.0, 350.0)  # belt-mode frequency at the reference ratio (low: strong)
        r_ref = rng.uniform(0.6, 1.8)
        zeta = _loguniform(rng, 0.02, 0.25)
        w = f_rpm * math.pi / 30.0
        kb = w * w * p.belt_mode_inertia(r_ref)
        flds: dict = {"belt": form, "belt_zeta": zeta}
        if form == "driven":
            flds["belt_stiff"] = kb
        elif form == "drive":
            flds["belt_stiff"] = kb * r_ref * r_ref
        else:
            rsum = rng.uniform(0.08, 0.15)
            r2 = rsum / (1.0 + r_ref)
            flds["belt_stiff"] = kb / (r2 * r2)
            flds["belt_rsum"] = rsum
        mags = {"belt_mode_rpm_at_ref": f_rpm, "ref_ratio": r_ref, "damping_ratio": zeta,
                "stiffness": flds["belt_stiff"]}
        return EffectDraw(effect, form, mags, flds)
    if effect == "support_friction":
        fc = lin(1.0, 15.0)
        flds = {"support": form, "sf_fc": fc}
        mags = {"coulomb_N": fc}
        if form == "coulomb_viscous":
            flds["sf_cv"] = mags["viscous_Ns_per_m"] = rng.uniform(5.0, 25.0)
        if form == "stribeck":
            flds["sf_fs"] = mags["static_N"] = fc * rng.uniform(1.3, 2.5)
            flds["sf_vs"] = mags["stribeck_velocity_m_per_s"] = _loguniform(rng, 0.005, 0.05)
        return EffectDraw(effect, form, mags, flds)
    if effect == "spring_nonlinearity":
        flds = {"k3": 0.0}
        mags = {}
        if "cubic" in form:
            e3 = lin(0.05, 0.5)
            flds["k3"] = e3 * p.k / U_REF**2
            mags["cubic_stiffening_at_100mm"] = e3
        if "quadratic" in form:
            e2 = _sign(rng) * lin(0.05, 0.25)
            k2 = e2 * p.k / U_REF
            flds["k2"] = k2
            # an asymmetric spring stays a spring: k + 2 k2 u + 3 k3 u^2 > 0 needs k3 > k2^2/(3k)
            flds["k3"] = max(flds["k3"], k2 * k2 / (2.0 * p.k))
            mags["quadratic_asymmetry_at_100mm"] = e2
        mags["k3_N_per_m3"] = flds["k3"]
        return EffectDraw(effect, form, mags, flds)
    if effect == "ratio_offset":
        flds = {}
        mags = {}
        if "offset" in form:
            flds["ratio_offset"] = mags["offset"] = _sign(rng) * lin(0.02, 0.06)
        if "gain" in form:
            flds["ratio_gain"] = mags["gain"] = _sign(rng) * lin(0.01, 0.04)
        return EffectDraw(effect, form, mags, flds)
    if effect == "frame_mode":
        mf = rng.uniform(80.0, 250.0)
        f_rpm = lin(420.0, 290.0)
        zeta = rng.uniform(0.01, 0.05)
        kf = mf * (f_rpm * math.pi / 30.0) ** 2
        mags = {"frame_mass_kg": mf, "frame_mode_rpm": f_rpm, "damping_ratio": zeta}
        return EffectDraw(effect, form, mags,
                          {"M_f": mf, "K_f": kf, "C_f": 2.0 * zeta * math.sqrt(kf * mf)})
    # main_spring_error
    err = _sign(rng) * lin(0.06, 0.12)
    return EffectDraw(effect, form, {"main_spring_factor_error": err}, {"k_main": 1.0 + err})


def apply(p: RigParams, draws: list[EffectDraw]) -> RigParams:
    fields: dict = {}
    for d in draws:
        fields.update(d.fields)
    return p.with_(**fields)
