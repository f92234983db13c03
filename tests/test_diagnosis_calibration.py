"""Calibration of the nominal parameters (calibration.py) on data made by the RigEffects FMU
with noise: it recovers a perturbed parameter, leaves the parameters at nominal on nominal
data, keeps within its trust region, and its Jacobian matches the FMU's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pyfmu_wrapper.apps.diagnosis import calibration, data, fitting

NOISE = 0.01


def _design() -> data.Dataset:
    pts = [data.Point("no_tmd", None, float(s), 1.0, line=2) for s in np.linspace(170, 240, 12)]
    for r in (0.8, 1.6):
        pts += [data.Point("tmd", r, float(s), 1.0, line=2) for s in np.linspace(170, 235, 10)]
    return data.Dataset(pts)


def _fmu_data(seed: int, **true: float) -> tuple[data.Dataset, dict, np.ndarray, dict]:
    """Dataset of FMU steady states at the nominal parameters with ``true`` overrides, with
    log-normal noise NOISE; plus the nominal parameters, the nominal ln A and orbits."""
    ds = _design()
    pnom = fitting._nominal_params(ds)
    la, _ = calibration.evaluate(ds, {**pnom, **true}, {})
    la = la + NOISE * np.random.default_rng(seed).standard_normal(len(la))
    ds = data.Dataset([data.Point(q.config, q.ratio, q.speed_rpm, float(math.exp(v)), line=2)
                       for q, v in zip(ds.points, la, strict=True)])
    nom, init = calibration.evaluate(ds, pnom, {})
    return ds, pnom, nom, init


def test_recovers_a_perturbed_main_damping() -> None:
    ds, pnom, nom, init = _fmu_data(1, main_damping=25.0)
    cal = calibration.calibrate(ds, pnom, nom, init, np.full(len(ds.points), NOISE))
    moved = cal.moved()
    assert set(moved) == {"main_damping"}
    c = moved["main_damping"]
    assert c["nominal"] == 20.0
    assert abs(c["fitted"] - 25.0) < max(3 * c["se"], 0.5)
    y = np.log([q.amplitude_m for q in ds.points])
    rms_cal = np.sqrt(np.mean((y - cal.log_amplitude) ** 2))
    assert rms_cal < 1.2 * NOISE < np.sqrt(np.mean((y - nom) ** 2))


def test_leaves_nominal_data_at_nominal() -> None:
    ds, pnom, nom, init = _fmu_data(2)
    cal = calibration.calibrate(ds, pnom, nom, init, np.full(len(ds.points), NOISE))
    assert cal.moved() == {}
    assert np.all(np.abs(cal.z) < calibration.MOVED_SE * cal.se_z)


def test_stays_within_the_trust_region() -> None:
    """A gap no calibration can explain (main damping 3x, far outside its +-25 % box): the
    bounded step keeps every parameter within BOUND_SD prior standard deviations."""
    ds, pnom, nom, init = _fmu_data(3, main_damping=60.0)
    cal = calibration.calibrate(ds, pnom, nom, init, np.full(len(ds.points), NOISE))
    s = calibration.prior_sd()
    assert np.all(np.abs(cal.z) <= calibration.BOUND_SD * s + 1e-9)
    j = [p.parameter for p in calibration.PRIORS].index("main_damping")
    assert cal.z[j] == pytest.approx(calibration.BOUND_SD * s[j], abs=1e-6)


def test_describing_function_jacobian_matches_fmu_differences() -> None:
    """d ln A / d z of the describing-function model (the calibration's Jacobian) against
    central differences of the FMU's steady states, for the TMD stiffness and damping."""
    ds = _design()
    pnom = fitting._nominal_params(ds)
    J = calibration.jacobian(ds, pnom, np.zeros(len(calibration.PRIORS)))
    names = [p.parameter for p in calibration.PRIORS]
    for name in ("tmd_stiffness", "c_I", "main_damping"):
        j = names.index(name)
        h = 0.02
        hi, _ = calibration.evaluate(ds, {**pnom, name: pnom[name] * math.exp(h)}, {})
        lo, _ = calibration.evaluate(ds, {**pnom, name: pnom[name] * math.exp(-h)}, {})
        fd = (hi - lo) / (2 * h)
        err = np.sqrt(np.mean((J[:, j] - fd) ** 2))
        assert err < 0.15 * np.sqrt(np.mean(fd ** 2)) + 0.01, (name, err)
