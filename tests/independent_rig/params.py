"""Rig parameters: nominal values (paper, Sec 3) and the effect fields, mapped to the C layout."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

R_MIN = 0.5283
R_MAX = 1.893

# indices of the C parameter vector (enum in rig.c)
_LAYOUT = (
    "M K C A m k c_rack c1 c2 d rho I1 I2 r has_tmd fric_scale "
    "bl_mode bl_half bl_k bl_c bl_eps belt_on belt_k belt_c "
    "sf_mode sf_fc sf_cv sf_fs sf_vs sf_veps k2 k3 "
    "k_main frame_on M_f K_f C_f crank_L"
).split()
PARAM_INDEX = {name: i for i, name in enumerate(_LAYOUT)}

BACKLASH_MODES = {"impact": 1, "dead_zone": 2, "hard_stop": 3}
SUPPORT_MODES = {"coulomb": 1, "coulomb_viscous": 2, "stribeck": 3}


@dataclass(frozen=True)
class RigParams:
    """Physical parameters of one rig; effect fields default to 'absent'."""

    M: float = 102.66
    K: float = 8181.0
    C: float = 20.0
    A: float = 0.02955
    m: float = 11.26
    k: float = 10448.0
    c_const: float = 16.15
    c_I: float = 0.3583
    d: float = 11.0
    d_p: float = 0.06
    I1: float = 0.00572
    I2: float = 0.01046
    fric_scale: float = 1e5
    # ratio_offset: actual ratio = set ratio * (1 + ratio_gain) + ratio_offset
    ratio_gain: float = 0.0
    ratio_offset: float = 0.0
    # backlash between rack and pinion
    backlash: str = ""
    bl_play: float = 0.0  # total free travel [m]
    bl_k: float = 0.0  # contact stiffness [N/m] (hard_stop: N/m^1.5)
    bl_c: float = 0.0  # contact damping [Ns/m] (hard_stop: Hunt-Crossley [s/m])
    bl_eps: float = 0.0  # dead-zone smoothing length [m]
    # belt elasticity
    belt: str = ""  # "driven", "drive" or "stretch"
    belt_stiff: float = 0.0  # Nm/rad (driven/drive) or N/m (stretch)
    belt_rsum: float = 0.0  # sum of the two wrap radii [m] (stretch)
    belt_zeta: float = 0.0  # damping ratio of the belt mode
    # guide friction on the main mass
    support: str = ""
    sf_fc: float = 0.0
    sf_cv: float = 0.0
    sf_fs: float = 0.0
    sf_vs: float = 0.0
    sf_veps: float = 1e-4
    # TMD spring nonlinearity: f = k u + k2 u^2 + k3 u^3
    k2: float = 0.0
    k3: float = 0.0
    # outside the library
    k_main: float = 1.0  # factor on the six main springs (not the excitation spring)
    M_f: float = 0.0  # frame mass (0: rigid frame)
    K_f: float = 0.0
    C_f: float = 0.0
    crank_L: float = 0.0  # connecting-rod length (0: ideal harmonic crank)

    def with_(self, **kw: object) -> RigParams:
        return replace(self, **kw)

    def as_dict(self) -> dict:
        return asdict(self)

    def inertance(self, r: float) -> float:
        return (self.I1 + r * r * self.I2) / self.d_p**2

    def actual_ratio(self, r_set: float) -> float:
        return r_set * (1.0 + self.ratio_gain) + self.ratio_offset

    def belt_torsional_stiffness(self, r: float) -> float:
        """Belt stiffness referred to the driven shaft, k_b in tau = k_b (r phi1 - phi2)."""
        if self.belt == "driven":
            return self.belt_stiff
        if self.belt == "drive":
            return self.belt_stiff / (r * r)
        if self.belt == "stretch":
            r2 = self.belt_rsum / (1.0 + r)
            return self.belt_stiff * r2 * r2
        raise ValueError(f"belt: unknown formulation {self.belt!r}")

    def belt_mode_inertia(self, r: float) -> float:
        """Reduced inertia of the belt mode referred to the driven shaft [kg m^2]."""
        j_drive = self.I1 + self.m * self.d_p**2
        return 1.0 / (1.0 / self.I2 + r * r / j_drive)

    def vector(self, config: str, r_set: float | None) -> list[float]:
        """C parameter vector for one measurement configuration."""
        v = [0.0] * len(_LAYOUT)

        def put(name: str, value: float) -> None:
            v[PARAM_INDEX[name]] = float(value)

        for name in ("M", "K", "C", "A", "d", "I1", "I2", "fric_scale", "k2", "k3"):
            put(name, getattr(self, name))
        put("m", self.m)
        put("k", self.k)
        put("rho", self.d_p)
        put("c_rack", self.c_const)
        put("c1", self.c_I * self.I1)
        put("c2", self.c_I * self.I2)
        put("k_main", self.k_main)
        put("crank_L", self.crank_L)
        if self.M_f > 0.0:
            put("frame_on", 1.0)
            put("M_f", self.M_f)
            put("K_f", self.K_f)
            put("C_f", self.C_f)
        if self.support:
            put("sf_mode", SUPPORT_MODES[self.support])
            put("sf_fc", self.sf_fc)
            put("sf_cv", self.sf_cv)
            put("sf_fs", self.sf_fs)
            put("sf_vs", self.sf_vs)
            put("sf_veps", self.sf_veps)
        if config == "no_tmd":
            return v
        if config != "tmd":
            raise ValueError(f"config: expected 'no_tmd' or 'tmd', got {config!r}")
        if r_set is None or not (R_MIN - 1e-9 <= r_set <= R_MAX + 1e-9):
            raise ValueError(f"ratio: {r_set!r} outside [{R_MIN}, {R_MAX}]")
        r = self.actual_ratio(r_set)
        if r <= 0.0:
            raise ValueError(f"ratio: actual ratio {r} not positive")
        put("has_tmd", 1.0)
        put("r", r)
        if self.backlash:
            put("bl_mode", BACKLASH_MODES[self.backlash])
            put("bl_half", 0.5 * self.bl_play)
            put("bl_k", self.bl_k)
            put("bl_c", self.bl_c)
            put("bl_eps", self.bl_eps)
        if self.belt:
            kb = self.belt_torsional_stiffness(r)
            put("belt_on", 1.0)
            put("belt_k", kb)
            put("belt_c", 2.0 * self.belt_zeta * math.sqrt(kb * self.belt_mode_inertia(r)))
        return v


NOMINAL = RigParams()


def ratio_for_inertance(I: float, p: RigParams = NOMINAL) -> float:
    """Set CVT ratio for an inertance I from eq 10 solved for r (nominal calibration)."""
    r2 = (I * p.d_p**2 - p.I1) / p.I2
    if r2 <= 0.0:
        raise ValueError(f"inertance: {I} kg below the drive-shaft share {p.I1 / p.d_p**2:.3f} kg")
    return min(max(math.sqrt(r2), R_MIN), R_MAX)
