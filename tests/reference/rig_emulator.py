"""Withheld-effect rig emulator: makes datasets shaped like the paper's experiment (Sec 5).

Written independently of the RigEffects FMU that the diagnosis fits: absolute coordinates
(x, y and shaft angles) with a constant mass matrix from the Lagrangian (paper eqs 4-7), its
own effect laws, and its own integrator — a batched fixed-step 2-stage Radau IIA (order 3,
L-stable) over all points at once, with the steady state found by Newton shooting on the
period map (monodromy by forward differences, the perturbed copies integrated in the same
batch). Only tests and benchmarks use it.

Effect laws (deliberately not the FMU's):
- backlash: non-smooth dead zone, force k_c (|s| - b) sign(s) + c_c s' only while |s| > b,
  k_c = 1e6 N/m (a stiff mesh, engaged ~ rigid; PAPER["backlash_stiffness"]),
  c_c = 150 N s/m, gap s = (y - x) - d_p theta (rack minus pinion);
- belt_elasticity: torsional belt spring k_t = I_2 omega_b^2 plus a little belt damping
  (2 % of critical) between r theta_1 and theta_2;
- support_friction: F_s tanh(x'/1e-4 m/s) on the main mass;
- spring_nonlinearity: TMD spring k L sinh(u / L) (cubic + higher terms), with
  L = 0.01 m / sqrt(6 h) so that its cubic term equals h k u^3 / (0.01 m)^2;
- ratio_offset: the true CVT ratio r (1 + delta) in eqs 10-11;
- outside-library effect ``main_stiffness_error``: the main springs are K (1 + e).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

PAPER = {
    "main_mass": 102.66, "main_stiffness": 8181.0, "main_damping": 20.0,
    "crank_amplitude": 0.02955, "tmd_mass": 11.26, "tmd_stiffness": 10448.0,
    "c_const": 16.15, "c_I": 0.3583, "friction_force": 11.0, "friction_sharpness": 1.0e5,
    "pinion_diameter": 0.06, "inertia_drive": 0.00572, "inertia_driven": 0.01046,
    "backlash_stiffness": 1.0e6, "backlash_damping": 150.0,
}
INERTANCES_KG = (2.4, 4.2, 5.2, 7.2, 9.3, 12.0)
EFFECTS = ("none", "backlash", "belt_elasticity", "support_friction", "spring_nonlinearity",
           "ratio_offset", "main_stiffness_error")
#: Newton's last step (relative to the state scale) above which a point counts as not
#: converged and is re-solved by time marching (below it: chatter at a non-smooth contact)
LOOSE_TOL = 1e-4
#: periods marched in time before Newton is retried where shooting failed, and periods
#: averaged where it fails again
TRANSIENT_PERIODS = 60
AVERAGE_PERIODS = 10
STEPS_PER_PERIOD = 480   # 240 under-resolves the TMD's stick-slip at 150 rpm (2 %)
RADAU_A = np.array([[5.0 / 12.0, -1.0 / 12.0], [3.0 / 4.0, 1.0 / 4.0]])
RADAU_C = np.array([1.0 / 3.0, 1.0])
TWO_PI = 2.0 / math.pi


def ratio_of(inertance_kg: float, p: Mapping[str, float] = PAPER) -> float:
    """CVT ratio r with (I_1 + r^2 I_2)/d_p^2 = inertance [kg] (eq 10 inverted)."""
    return math.sqrt((inertance_kg * p["pinion_diameter"] ** 2 - p["inertia_drive"])
                     / p["inertia_driven"])


@dataclass
class _Batch:
    """Points of one configuration sharing the generalized coordinates."""

    omega: np.ndarray          # (P,) forcing [rad/s]
    Minv: np.ndarray           # (P, n, n) inverse mass matrix
    params: dict               # per-point arrays or scalars
    n: int


def _forces(b: _Batch, effect: str, mag: float, t: np.ndarray, q: np.ndarray,
            qd: np.ndarray) -> np.ndarray:
    """Generalized forces (P, n). Coordinates: no TMD (x); rigid (x, y); backlash
    (x, y, theta); belt (x, y, theta_2)."""
    p = b.params
    K = p["K"]
    x, xd = q[:, 0], qd[:, 0]
    f = np.zeros_like(q)
    f[:, 0] = K * p["A"] * np.cos(b.omega * t) - 7.0 * K * x - p["C"] * xd
    if effect == "support_friction":
        f[:, 0] -= mag * np.tanh(xd / 1e-4)
    if b.n == 1:
        return f
    y, yd = q[:, 1], qd[:, 1]
    u, ud = y - x, yd - xd
    if effect == "spring_nonlinearity" and mag > 0:
        L = 0.01 / math.sqrt(6.0 * mag)
        spring = p["k"] * L * np.sinh(u / L)
    else:
        spring = p["k"] * u
    # spring, TMD dashpot and the paper's dry friction (eq 7) act between x and y
    fs = spring + p["c_u"] * ud + p["d"] * TWO_PI * np.arctan(p["sigma"] * ud)
    f[:, 0] += fs
    f[:, 1] -= fs
    if effect == "backlash":
        th, thd = q[:, 2], qd[:, 2]
        s = u - p["dp"] * th
        sd = ud - p["dp"] * thd
        fc = np.where(np.abs(s) > mag, p["kc"] * (s - np.sign(s) * mag) + p["cc"] * sd, 0.0)
        f[:, 0] += fc
        f[:, 1] -= fc
        f[:, 2] = p["dp"] * fc - p["c_th"] * thd
    elif effect == "belt_elasticity":
        th2, th2d = q[:, 2], qd[:, 2]
        r = p["r"]
        th1, th1d = u / p["dp"], ud / p["dp"]
        kt = p["I2"] * mag ** 2
        ct = 0.04 * np.sqrt(kt * p["I2"])         # 2 % of critical
        torque = kt * (r * th1 - th2) + ct * (r * th1d - th2d)
        # drive shaft damping c_1' theta_1' acts on u through theta_1 = u / d_p
        tq1 = -p["c1"] * th1d - r * torque
        f[:, 0] -= tq1 / p["dp"]
        f[:, 1] += tq1 / p["dp"]
        f[:, 2] = torque - p["c2"] * th2d
    else:
        # rigid inerter: its damping (the c_I I part of eq 11) on u
        f[:, 0] += p["c_in"] * ud
        f[:, 1] -= p["c_in"] * ud
    return f


def _rhs(b: _Batch, effect: str, mag: float, t: np.ndarray, z: np.ndarray) -> np.ndarray:
    n = b.n
    q, qd = z[:, :n], z[:, n:]
    acc = np.einsum("pij,pj->pi", b.Minv, _forces(b, effect, mag, t, q, qd))
    return np.concatenate([qd, acc], axis=1)


def _jac(b: _Batch, effect: str, mag: float, t: np.ndarray, z: np.ndarray,
         f0: np.ndarray) -> np.ndarray:
    nz = z.shape[1]
    J = np.empty((z.shape[0], nz, nz))
    for j in range(nz):
        h = 1e-7 * (1e-3 + np.abs(z[:, j]))
        zp = z.copy()
        zp[:, j] += h
        J[:, :, j] = (_rhs(b, effect, mag, t, zp) - f0) / h[:, None]
    return J


def _period(b: _Batch, effect: str, mag: float, z0: np.ndarray,
            record: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
    """Integrate one forcing period from t = 0; returns z(T) and optionally x samples."""
    P, nz = z0.shape
    T = 2.0 * math.pi / b.omega
    h = T / STEPS_PER_PERIOD
    z = z0.copy()
    xs = np.empty((STEPS_PER_PERIOD + 1, P)) if record else None
    if record:
        xs[0] = z[:, 0]
    eye = np.eye(2 * nz)
    for k in range(STEPS_PER_PERIOD):
        t = k * h
        f0 = _rhs(b, effect, mag, t, z)
        J = _jac(b, effect, mag, t, z, f0)
        # simplified Newton matrix I - h (A kron J)
        Mn = np.empty((P, 2 * nz, 2 * nz))
        for i in range(2):
            for j in range(2):
                Mn[:, i * nz:(i + 1) * nz, j * nz:(j + 1) * nz] = \
                    -h[:, None, None] * RADAU_A[i, j] * J
        Mn += eye
        Zs = np.stack([z, z], axis=1) + h[:, None, None] * RADAU_C[None, :, None] * f0[:, None]
        for it in range(12):
            if it in (3, 6):                    # slow (friction switching): refresh J
                Jn = np.stack([_jac(b, effect, mag, t + RADAU_C[i] * h, Zs[:, i],
                                    _rhs(b, effect, mag, t + RADAU_C[i] * h, Zs[:, i]))
                               for i in range(2)], axis=1)
                for i in range(2):
                    for j in range(2):
                        Mn[:, i * nz:(i + 1) * nz, j * nz:(j + 1) * nz] = \
                            -h[:, None, None] * RADAU_A[i, j] * Jn[:, i]
                Mn += eye
            F = np.stack([_rhs(b, effect, mag, t + RADAU_C[i] * h, Zs[:, i])
                          for i in range(2)], axis=1)
            G = Zs - z[:, None, :] - h[:, None, None] * np.einsum("ij,pjk->pik", RADAU_A, F)
            dZ = np.linalg.solve(Mn, -G.reshape(P, 2 * nz)[..., None])[..., 0]
            Zs = Zs + dZ.reshape(P, 2, nz)
            scale = 1e-9 + 1e-7 * np.abs(Zs)
            if np.all(np.abs(dZ.reshape(P, 2, nz)) <= scale):
                break
        z = Zs[:, 1].copy()                     # Radau IIA: the last stage is the step
        if record:
            xs[k + 1] = z[:, 0]
    return z, xs


def _half_p2p(xs: np.ndarray) -> np.ndarray:
    """Half peak-to-peak over one period, extrema refined by a parabola through 3 samples."""
    def ext(sig: np.ndarray, sign: float) -> np.ndarray:
        s = sign * sig[:-1]                      # periodic: drop the repeated end point
        i = np.argmax(s, axis=0)
        n = s.shape[0]
        cols = np.arange(s.shape[1])
        y0, y1, y2 = s[(i - 1) % n, cols], s[i, cols], s[(i + 1) % n, cols]
        den = y0 - 2 * y1 + y2
        off = np.where(den != 0, 0.5 * (y0 - y2) / np.where(den != 0, den, 1.0), 0.0)
        return sign * (y1 - 0.25 * (y0 - y2) * off)
    return 0.5 * (ext(xs, 1.0) - ext(xs, -1.0))


def _batch(omega: np.ndarray, ratios: np.ndarray | None, effect: str, mag: float,
           p: Mapping[str, float]) -> _Batch:
    P = len(omega)
    K = p["main_stiffness"] * (1.0 + mag if effect == "main_stiffness_error" else 1.0)
    prm = {"K": K, "A": p["crank_amplitude"], "C": p["main_damping"]}
    M, m = p["main_mass"], p["tmd_mass"]
    if ratios is None:
        Minv = np.full((P, 1, 1), 1.0 / M)
        return _Batch(omega, Minv, prm, 1)
    r = np.asarray(ratios) * (1.0 + mag if effect == "ratio_offset" else 1.0)
    dp, I1, I2 = p["pinion_diameter"], p["inertia_drive"], p["inertia_driven"]
    I = (I1 + r ** 2 * I2) / dp ** 2                         # eq 10
    prm.update(k=p["tmd_stiffness"], c_u=p["c_const"], d=p["friction_force"],
               sigma=p["friction_sharpness"], dp=dp, r=r, I2=np.full(P, I2))
    # the fitted damping c_const + c_I I (eq 11): c_I I belongs to the shafts
    prm["c_in"] = p["c_I"] * I
    if effect == "backlash":
        prm["c_th"] = p["c_I"] * I * dp ** 2                 # shaft damping [N m s]
        prm["kc"], prm["cc"] = p["backlash_stiffness"], p["backlash_damping"]
        Mm = np.zeros((P, 3, 3))
        Mm[:, 0, 0], Mm[:, 1, 1], Mm[:, 2, 2] = M, m, I * dp ** 2
        n = 3
    elif effect == "belt_elasticity":
        prm["c1"] = p["c_I"] * I1 / dp ** 2 * dp ** 2        # [N m s] on theta_1
        prm["c2"] = p["c_I"] * I2 / dp ** 2 * dp ** 2        # [N m s] on theta_2
        Ia = I1 / dp ** 2
        Mm = np.zeros((P, 3, 3))
        Mm[:, 0, 0], Mm[:, 1, 1], Mm[:, 2, 2] = M + Ia, m + Ia, I2
        Mm[:, 0, 1] = Mm[:, 1, 0] = -Ia
        n = 3
    else:
        Mm = np.zeros((P, 2, 2))
        Mm[:, 0, 0], Mm[:, 1, 1] = M + I, m + I
        Mm[:, 0, 1] = Mm[:, 1, 0] = -I
        n = 2
    return _Batch(omega, np.linalg.inv(Mm), prm, n)


def _linear_guess(b: _Batch, p: Mapping[str, float], ratios: np.ndarray | None
                  ) -> np.ndarray:
    """Initial state from the linear (d = 0, rigid) complex solve, eqs 12-13 / 14."""
    w = b.omega
    P = len(w)
    K, A, C, M = b.params["K"], b.params["A"], b.params["C"], p["main_mass"]
    z = np.zeros((P, 2 * b.n))
    if ratios is None:
        X = K * A / (7 * K - M * w ** 2 + 1j * C * w)
        z[:, 0], z[:, 1] = X.real, -w * X.imag
        return z
    m, k = p["tmd_mass"], p["tmd_stiffness"]
    r = np.asarray(ratios)
    I = (p["inertia_drive"] + r ** 2 * p["inertia_driven"]) / p["pinion_diameter"] ** 2
    c = p["c_const"] + p["c_I"] * I
    link = k - I * w ** 2 + 1j * c * w
    Z11 = 7 * K + k - (M + I) * w ** 2 + 1j * (C + c) * w
    Z22 = k - (m + I) * w ** 2 + 1j * c * w
    det = Z11 * Z22 - link ** 2
    X, Y = K * A * Z22 / det, K * A * link / det
    n = b.n
    z[:, 0], z[:, 1] = X.real, Y.real
    z[:, n], z[:, n + 1] = -w * X.imag, -w * Y.imag
    if n == 3:
        U = Y - X
        th = U / p["pinion_diameter"]
        if "c_th" not in b.params:                # belt: theta_2 = r theta_1
            th = th * r
        z[:, 2], z[:, 5] = th.real, -w * th.imag
    return z


def steady_amplitudes(speeds_rpm: np.ndarray, ratios: np.ndarray | None, effect: str = "none",
                      magnitude: float = 0.0, params: Mapping[str, float] | None = None,
                      newton_iterations: int = 10) -> np.ndarray:
    """Main-mass steady-state amplitudes [m] (half peak-to-peak) at true servo speeds
    [rpm]; ratios None = no TMD. effect/magnitude as in the module docstring (SI units:
    backlash half gap [m], belt mode frequency [rad/s], friction [N], hardening h [-],
    ratio offset [-], stiffness error [-])."""
    if effect not in EFFECTS:
        raise ValueError(f"effect {effect!r} not one of {EFFECTS}")
    p = {**PAPER, **(params or {})}
    omega = np.asarray(speeds_rpm, float) * math.pi / 30.0
    b = _batch(omega, ratios, effect, magnitude, p)
    z, ok = _shoot(b, effect, magnitude, _linear_guess(b, p, ratios), newton_iterations,
                   LOOSE_TOL)
    fin = np.all(np.isfinite(z), axis=1)
    with np.errstate(all="ignore"):
        _, xs = _period(b, effect, magnitude, np.where(fin[:, None], z, 0.0), record=True)
    amp = np.where(fin, _half_p2p(xs), np.nan)
    if magnitude != 0.0 and not np.all(ok):
        # Newton from the linear guess diverged or did not converge (coexisting orbits of
        # the hardening spring, a rattling inerter in the backlash gap whose period map is
        # not smooth): do what the rig does. Start from the linear response, run
        # TRANSIENT_PERIODS forcing periods so that the transient decays onto an attracting
        # orbit, then Newton from there; where that still does not converge (rattling, not
        # periodic), the amplitude is the mean half peak-to-peak over AVERAGE_PERIODS more
        # periods, as a rig's amplitude reading averages.
        bad = np.where(~ok)[0]
        rb = None if ratios is None else np.asarray(ratios)[bad]
        sub = _batch(omega[bad], rb, effect, magnitude, p)
        zc = _linear_guess(sub, p, rb)
        with np.errstate(all="ignore"):
            for _ in range(TRANSIENT_PERIODS):
                zc, _x = _period(sub, effect, magnitude, zc)
            zn, okn = _shoot(sub, effect, magnitude, zc, newton_iterations, LOOSE_TOL)
            conv = okn & np.all(np.isfinite(zn), axis=1)
            _, xs = _period(sub, effect, magnitude, np.where(conv[:, None], zn, 0.0),
                            record=True)
            a_newton = _half_p2p(xs)
            acc = np.zeros(len(bad))
            for _ in range(AVERAGE_PERIODS):
                zc, xs = _period(sub, effect, magnitude, zc, record=True)
                acc += _half_p2p(xs) / AVERAGE_PERIODS
        a_bad = np.where(conv, a_newton, acc)
        # a point that still diverged: nan (reported, not scored)
        amp[bad] = np.where(np.isfinite(a_bad), a_bad, np.nan)
    return amp


def _shoot(b: _Batch, effect: str, magnitude: float, z: np.ndarray, newton_iterations: int,
           tol: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Newton shooting on the period map from z (P, nz); returns the orbits' initial states
    and a per-point convergence flag (last step below tol of the state scale, finite;
    the iteration itself runs to 1e-7 or newton_iterations)."""
    z = z.copy()
    P, nz = z.shape
    scale = np.maximum(np.abs(z), 1e-6)
    scale = np.maximum(scale, 1e-6 * np.max(scale, axis=1, keepdims=True))
    # batch of the base orbit and nz perturbed copies for the forward-difference monodromy
    big = _Batch(np.tile(b.omega, nz + 1), np.tile(b.Minv, (nz + 1, 1, 1)),
                 {k: (np.tile(v, nz + 1) if np.ndim(v) else v) for k, v in b.params.items()},
                 b.n)
    ok = np.zeros(P, bool)
    for _ in range(newton_iterations):
        eps = 1e-6 * scale
        zz = np.concatenate([z] + [z + eps[:, j:j + 1] * np.eye(nz)[j] for j in range(nz)])
        with np.errstate(all="ignore"):
            out, _ = _period(big, effect, magnitude, zz)
            f0 = out[:P]
            Jm = np.stack([(out[(j + 1) * P:(j + 2) * P] - f0) / eps[:, j:j + 1]
                           for j in range(nz)], axis=2)
            A = Jm - np.eye(nz)
            fin = np.all(np.isfinite(A), axis=(1, 2)) & np.all(np.isfinite(f0), axis=1)
            A[~fin] = -np.eye(nz)
            rhs = np.where(fin[:, None], -(f0 - z), 0.0)
            step = np.linalg.solve(A, rhs[..., None])[..., 0]
        step[~fin] = 0.0
        z = z + step
        ok = fin & np.all(np.abs(step) <= tol * scale, axis=1)
        if np.all(fin & np.all(np.abs(step) <= 1e-7 * scale, axis=1)):
            break
    return z, ok


def paper_speeds(rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray]]:
    """Commanded integer speeds [rpm]: ~26 for no TMD over 150-250 skipping 221-230 (denser
    near resonance, as in Sec 5.2), ~25 per TMD setting over 150-250."""
    far = [150, 160, 170, 180, 190, 195, 200, 205, 208, 211, 214, 216, 218, 219, 220]
    near_hi = [231, 232, 233, 235, 237, 240, 243, 246, 250]
    extra = sorted(set(rng.choice(np.arange(185, 215), 2, replace=False)) - set(far))
    no_tmd = np.array(sorted(set(far + near_hi + list(extra))), float)
    tmd = [np.array(sorted(rng.choice(np.arange(150, 251), 25, replace=False)), float)
           for _ in INERTANCES_KG]
    return no_tmd, tmd


def make_dataset(effect: str, magnitude: float, seed: int, noise: float = 0.015,
                 speed_jitter_rpm: float = 0.5) -> list[dict]:
    """Rows {config, ratio, speed_rpm, amplitude_m} of a paper-shaped dataset with one
    effect injected. True speeds are the commanded ones + U(-jitter, jitter); measured
    amplitudes carry multiplicative log-normal noise of relative size ``noise``. Each row
    also holds the truth the CSV leaves out: ``true_speed_rpm`` and ``true_amplitude_m``
    (the amplitude there without noise)."""
    rng = np.random.default_rng(seed)
    no_tmd, tmd = paper_speeds(rng)
    rows: list[dict] = []
    true = no_tmd + rng.uniform(-speed_jitter_rpm, speed_jitter_rpm, len(no_tmd))
    amp = steady_amplitudes(true, None, effect, magnitude)
    for s, st, a in zip(no_tmd, true, amp, strict=True):
        rows.append({"config": "no_tmd", "ratio": None, "speed_rpm": float(s),
                     "amplitude_m": float(a * math.exp(noise * rng.standard_normal())),
                     "true_speed_rpm": float(st), "true_amplitude_m": float(a)})
    speeds, ratios, cmd = [], [], []
    for I, sp in zip(INERTANCES_KG, tmd, strict=True):
        r = round(ratio_of(I), 4)
        speeds.append(sp + rng.uniform(-speed_jitter_rpm, speed_jitter_rpm, len(sp)))
        ratios.append(np.full(len(sp), r))
        cmd.append(sp)
    amp = steady_amplitudes(np.concatenate(speeds), np.concatenate(ratios), effect, magnitude)
    for s, st, r, a in zip(np.concatenate(cmd), np.concatenate(speeds), np.concatenate(ratios),
                           amp, strict=True):
        rows.append({"config": "tmd", "ratio": float(r), "speed_rpm": float(s),
                     "amplitude_m": float(a * math.exp(noise * rng.standard_normal())),
                     "true_speed_rpm": float(st), "true_amplitude_m": float(a)})
    return rows


def write_csv(rows: list[dict], path: str) -> None:
    """Write rows in the diagnosis CSV format (config,ratio,speed_rpm,amplitude_m)."""
    with open(path, "w") as f:
        f.write("config,ratio,speed_rpm,amplitude_m\n")
        for r in rows:
            ratio = "" if r["ratio"] is None else f"{r['ratio']:.4f}"
            f.write(f"{r['config']},{ratio},{r['speed_rpm']:.0f},{r['amplitude_m']:.6e}\n")
