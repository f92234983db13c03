"""The few closed-form relations of the rig, in one place.

The model equations live in the FMUs (fmu_src/blocks/); Python never integrates them. What
Python needs in closed form is collected here, each with the paper's equation number:

- the forcing frequency and period of a servo speed (eq 5, with the typo s pi/60 corrected);
- the inertance and the viscous damping of a CVT ratio (eqs 10, 11) and the inverse of eq 10;
- the TMD's velocity after a ratio change that keeps its generalised momentum (Lagrange);
- the linear (friction-free or describing-function) steady state of eqs 12-14, the start
  guess and state scale of the shooting solver.

Everything else reads the FMU's own outputs (``inertance``, ``damping``,
``applied_cvt_ratio``). Parameters are passed as mappings with the FMU's parameter names
(variables.toml), so the relations use exactly what the FMU is given.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

# slack when a ratio computed from an inertance is checked against the CVT range
RATIO_RANGE_SLACK = 1e-9


def forcing_frequency(speed_rpm: float | np.ndarray) -> float | np.ndarray:
    """Forcing frequency w = s pi/30 [rad/s] for a servo speed s [rpm] (eqs 8, 12, 14)."""
    return speed_rpm * math.pi / 30.0


def forcing_period(speed_rpm: float) -> float:
    """Forcing period T = 60 / s [s] for a servo speed s [rpm]."""
    return 60.0 / speed_rpm


def inertance_of(cvt_ratio: float, params: Mapping[str, float]) -> float:
    """Inertance I(r) = (I_1 + r^2 I_2) / d_p^2 [kg] (eq 10)."""
    return (params["inertia_drive"] + cvt_ratio ** 2 * params["inertia_driven"]) / \
        params["pinion_diameter"] ** 2


def damping_of(cvt_ratio: float, params: Mapping[str, float]) -> float:
    """TMD viscous damping c(r) [N s/m] (eq 11): fitted c_const + c_I I, or detailed."""
    if int(params.get("damping_model", 0)) == 1:
        return params["c_m"] + (params["c_1"] + cvt_ratio ** 2 * params["c_2"]) / \
            params["pinion_diameter"] ** 2
    return params["c_const"] + params["c_I"] * inertance_of(cvt_ratio, params)


def ratio_for_inertance(inertance_kg: float, params: Mapping[str, float] | None = None
                        ) -> float:
    """CVT ratio r giving inertance I [kg]: the inverse of eq 10, r = sqrt((I d_p^2 - I_1)/I_2).

    params: TMD parameters (defaults: the TMDCVT FMU's start values). ValueError if I is
    below I(r = 0) or the ratio is outside [cvt_ratio_min, cvt_ratio_max]."""
    p = _tmd_defaults()
    p.update(params or {})
    radicand = (inertance_kg * p["pinion_diameter"] ** 2 - p["inertia_drive"]) / p["inertia_driven"]
    if not math.isfinite(inertance_kg) or radicand < 0:
        raise ValueError(f"inertance {inertance_kg} kg is below I(r=0) = "
                         f"{p['inertia_drive'] / p['pinion_diameter'] ** 2:.4g} kg")
    r = math.sqrt(radicand)
    lo, hi = p["cvt_ratio_min"], p["cvt_ratio_max"]
    if not lo - RATIO_RANGE_SLACK <= r <= hi + RATIO_RANGE_SLACK:
        raise ValueError(f"inertance {inertance_kg} kg needs cvt_ratio {r:.4f}, outside "
                         f"[{lo}, {hi}]")
    return min(max(r, lo), hi)


def _tmd_defaults() -> dict[str, float]:
    from . import fmus

    return dict(fmus.info("TMDCVT").parameters())


def momentum_consistent_velocity(relative_velocity: float, tmd_mass: float,
                                 inertance_old: float, inertance_new: float) -> float:
    """TMD relative velocity u' [m/s] after an inertance change with the base held: the
    generalised momentum (m + I) u' of d/dt(I u') (Lagrange) is continuous."""
    return relative_velocity * (tmd_mass + inertance_old) / (tmd_mass + inertance_new)


def linear_steady_state(speed_rpm: float, cvt_ratio: float | None,
                        params: Mapping[str, float], *,
                        describing_function: bool = False) -> dict[str, float]:
    """States at t = 0 of the linear (friction d = 0) steady state, from the complex 2x2
    solve of eqs 12-13 (eq 14 when ``cvt_ratio`` is None), forcing K A cos(w t).

    describing_function: replace the dry friction d (2/pi) atan(sigma u') by its harmonic
    equivalent viscous damping 4 d / (pi w |U|) (fixed point in |U|, a few complex solves):
    a better start where friction matters (small relative motion, low speeds).

    Returns x [m], v [m/s] and, with a TMD, relative_displacement [m], relative_velocity
    [m/s]; plus the complex amplitudes under the keys "X" and "U" (u = y - x)."""
    M, K, C, A = (params[k] for k in ("main_mass", "main_stiffness", "main_damping",
                                      "crank_amplitude"))
    w = forcing_frequency(speed_rpm)
    if cvt_ratio is None:
        X = K * A / (7.0 * K - M * w * w + 1j * C * w)
        U = 0j
    else:
        m, k = params["tmd_mass"], params["tmd_stiffness"]
        I, c0 = inertance_of(cvt_ratio, params), damping_of(cvt_ratio, params)

        def solve(c: float) -> tuple[complex, complex]:
            # Z [X, Y] = [K A, 0] with the symmetric impedance matrix of eqs 12-13,
            # Z = [[z_x, -link], [-link, z_y]], by Cramer's rule
            link = k - I * w * w + 1j * c * w             # -(coupling impedance)
            z_x = 7.0 * K + k - (M + I) * w * w + 1j * (C + c) * w
            z_y = k - (m + I) * w * w + 1j * c * w
            f = K * A / (z_x * z_y - link * link)
            return f * z_y, f * (link - z_y)              # X, U = Y - X

        X, U = solve(c0)
        d = float(params.get("friction_force", 0.0))
        if describing_function and d > 0 and abs(U) > 0:
            u_amp = abs(U)
            for _ in range(30):
                X, U = solve(c0 + 4.0 * d / (math.pi * w * u_amp))
                new = math.sqrt(u_amp * abs(U))           # geometric mean: no ping-pong
                if abs(new / u_amp - 1.0) < 1e-6:
                    break
                u_amp = new
    out = {"x": X.real, "v": -w * X.imag, "X": X, "U": U}
    if cvt_ratio is not None:
        out.update(relative_displacement=U.real, relative_velocity=-w * U.imag)
    return out
