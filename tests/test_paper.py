"""The paper's numbers (Sec 5.4), cheaply: no TMD at 220 rpm / resonance / 230 rpm and the
envelope there, in both amplitude conventions; and the shape of `paper`'s summary.json.

Tolerances: no TMD within 3 % (eq 14 is linear; the only model uncertainty is the paper's
rounding to 2-3 digits). Envelope within 20 % (the issue's criterion): the envelope minimum is
a nonlinear quantity — dry friction (d = 11 N) changes it by tens of percent at these ~4 mm
amplitudes (asserted below), so it is sensitive to the fitted friction and damping, and the
paper reads it off a continuation of 200 FRCs printed to two digits.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from pyfmu_wrapper import fmus, relations
from pyfmu_wrapper.analysis import frc
from pyfmu_wrapper.analysis.steady_state import steady_state
from pyfmu_wrapper.apps import paper


@pytest.fixture(scope="module")
def rig():
    inst = fmus.Instance("CoupledRig")
    yield inst
    inst.free()


def envelope_min(speed: float, params: dict, rig) -> tuple[float, float]:
    """Minimum over I in [2.4, 12] kg (bounded Brent, 0.02 kg) of the steady amplitude."""
    def amp(I: float) -> float:
        return steady_state(speed, relations.ratio_for_inertance(I), params,
                            instance=rig).amplitude_m
    res = minimize_scalar(amp, bounds=(2.4, 12.0), method="bounded",
                          options={"xatol": 0.02})
    # the bounded search found a minimum: neighbours on a coarse grid are not lower
    for dI in (-0.5, 0.5):
        I = float(np.clip(res.x + dI, 2.4, 12.0))
        assert amp(I) >= res.fun * (1 - 1e-9)
    return float(res.fun), float(res.x)


@pytest.fixture(scope="module")
def numbers(rig):
    out = {}
    for conv in paper.CONVENTIONS:
        p = paper._params(conv)
        peak = frc.resonance(None, p)
        s_res, a_res = peak.speed_rpm, peak.amplitude_m
        no_tmd = {"220": frc.frc([220.0], None, p)[0], "resonance": a_res,
                  "230": frc.frc([230.0], None, p)[0]}
        env = {k: envelope_min(s, p, rig)[0]
               for k, s in (("220", 220.0), ("resonance", s_res), ("230", 230.0))}
        out[conv] = {"no_tmd_m": no_tmd, "envelope_m": env, "resonance_rpm": s_res}
    return out


@pytest.mark.parametrize("key", paper.KEYS)
def test_paper_scale_no_tmd_within_3_percent(numbers, key):
    got = numbers["paper_scale"]["no_tmd_m"][key]
    assert got == pytest.approx(paper.PAPER["no_tmd_m"][key], rel=0.03)


@pytest.mark.parametrize("key", paper.KEYS)
def test_paper_scale_envelope_within_20_percent(numbers, key):
    got = numbers["paper_scale"]["envelope_m"][key]
    assert got == pytest.approx(paper.PAPER["envelope_m"][key], rel=0.20)


def test_as_printed_is_twice_the_paper_and_does_not_match(numbers):
    ratio = [numbers["as_printed"]["no_tmd_m"][k] / paper.PAPER["no_tmd_m"][k]
             for k in paper.KEYS]
    assert all(1.9 < q < 2.1 for q in ratio)
    assert not paper.matches({q: numbers["as_printed"][q]
                              for q in ("no_tmd_m", "envelope_m")})
    assert paper.matches({q: numbers["paper_scale"][q] for q in ("no_tmd_m", "envelope_m")})


def test_resonance_is_the_no_tmd_peak(numbers):
    for conv in paper.CONVENTIONS:
        assert 225.0 < numbers[conv]["resonance_rpm"] < 226.0


def test_friction_matters_for_the_envelope_not_a_rescaling(numbers, rig):
    """Halving A is not a rescaling: the envelope at A/2 is not half the one at A."""
    half = numbers["paper_scale"]["envelope_m"]["220"]
    full = numbers["as_printed"]["envelope_m"]["220"]
    assert abs(full / half - 2.0) > 0.3
    lin = envelope_min(220.0, paper._params("paper_scale") | {"friction_force": 0.0}, rig)[0]
    assert abs(half / lin - 1.0) > 0.1


@pytest.mark.slow
def test_reproduce_writes_the_summary_and_figures(tmp_path):
    st = paper.Settings(speeds_rpm=np.array([200.0, 225.0, 250.0]),
                        frc_speeds_rpm=np.array([200.0, 225.0, 250.0]), n_inertances=4,
                        n_workers=1, progress=False, cosim_check=False)
    summary = paper.reproduce(tmp_path, st)
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc == json.loads(json.dumps(summary))
    assert set(doc) == {"as_printed", "paper_scale", "paper", "matched_convention"}
    for conv in ("as_printed", "paper_scale"):
        assert set(doc[conv]) == {"no_tmd_m", "envelope_m", "envelope_inertance_kg",
                                  "reduction"}
        for q in doc[conv].values():
            assert set(q) == {"220", "resonance", "230"}
        red = doc[conv]["reduction"]["220"]
        assert red == pytest.approx(doc[conv]["no_tmd_m"]["220"] / doc[conv]["envelope_m"]["220"])
    assert doc["paper"]["envelope_m"]["resonance"] == 0.0036
    for name in ("fig4_no_tmd", "fig5_six_frcs", "fig6_envelope", "fig7_widened"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
        assert (tmp_path / f"{name}.csv").exists()
    assert (tmp_path / "envelope_grid.csv").exists()
