"""The linearised FMUs confirm paper eq 1, omega_TMD(I) = sqrt(k/(m+I)).

References are independent of pyfmu_wrapper.analysis.linearise: the paper's parameters and eqs
10-13 (tests/reference/oracle.py), the model description parsed with xml.etree, numpy/scipy
eigen-solves of the 2x2 mass/damping/stiffness matrices, and the time-domain steady state of
the FMUs (pyfmu_wrapper.analysis.steady_state: co-simulation and CoupledRig).
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from scipy.linalg import eigh

from pyfmu_wrapper import cli, fmus, relations
from pyfmu_wrapper.analysis import linearise as L
from tests.reference import oracle

P = oracle.PAPER
OFF = {"friction_force": 0.0}


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# -- names from the model description -------------------------------------------------------

# the continuous-time physics models (CVTController has no continuous states)
PHYSICS_FMUS = [i for i in fmus.FMU_IDS if i != "CVTController"]


@pytest.mark.parametrize("ident", PHYSICS_FMUS)
def test_names_come_from_model_description(ident: str) -> None:
    with zipfile.ZipFile(fmus.fmu_path(ident)) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    svs = root.find("ModelVariables").findall("ScalarVariable")
    ders = root.find("ModelStructure/Derivatives").findall("Unknown")
    outs = root.find("ModelStructure/Outputs").findall("Unknown")
    states = [svs[int(svs[int(u.get("index")) - 1].find("Real").get("derivative")) - 1]
              .get("name") for u in ders]
    inputs = [v.get("name") for v in svs if v.get("causality") == "input"
              and v.find("Real") is not None]
    outputs = [svs[int(u.get("index")) - 1].get("name") for u in outs
               if svs[int(u.get("index")) - 1].get("variability", "continuous") == "continuous"]
    assert len(outputs) < len(outs)    # the discrete sensitivity outputs are left out
    sys = L.linearise(ident, OFF if ident != "MainStructure" else None)
    assert list(sys.state_labels) == states and len(states) >= 2
    assert list(sys.input_labels) == inputs
    assert list(sys.output_labels) == outputs
    assert sys.A.shape == (len(states), len(states))
    assert sys.D.shape == (len(outputs), len(inputs))


# -- directional derivatives against finite differences -------------------------------------

CASES = [
    ("TMDCVT", OFF, {"cvt_ratio": 1.3, "base_acceleration": 2.5},
     {"relative_displacement": 0.01, "relative_velocity": -0.2}, 0.0),
    # friction on, away from the velocity reversal: atan is smooth there
    ("TMDCVT", {"damping_model": 1}, {"cvt_ratio": 0.8, "base_acceleration": -1.0},
     {"relative_displacement": -0.02, "relative_velocity": 0.05}, 0.0),
    ("MainStructure", {"speed_rpm": 210.0}, {"tmd_force": 12.0},
     {"x": 0.01, "v": 0.3}, 0.37),
    ("CoupledRig", {"speed_rpm": 230.0}, {"cvt_ratio": 1.6},
     {"x": 0.02, "v": -0.1, "relative_displacement": 0.005, "relative_velocity": 0.3}, 1.234),
]


@pytest.mark.parametrize("ident,params,inputs,states,time", CASES)
def test_directional_matches_finite_difference(ident, params, inputs, states, time) -> None:
    dd = L.linearise(ident, params, inputs, states, time=time, method="directional")
    fd = L.linearise(ident, params, inputs, states, time=time, method="finite_difference")
    for m in "ABCD":
        a, b = getattr(dd, m), getattr(fd, m)
        assert np.all(np.isfinite(a))
        assert np.allclose(a, b, rtol=1e-6, atol=1e-7 * max(np.max(np.abs(a)), 1.0)), m
    # the TMD's ratio column is non-trivial off equilibrium: it must not be all zero
    if ident == "TMDCVT":
        assert np.max(np.abs(dd.B[:, 0])) > 1e-3


def test_tmd_linearisation_matches_eq13_matrices() -> None:
    r = 1.1
    sys = L.linearise("TMDCVT", OFF, {"cvt_ratio": r})
    I, c = oracle.inertance(r), oracle.damping(r)
    A = np.array([[0.0, 1.0], [-P["k"] / (P["m"] + I), -c / (P["m"] + I)]])
    assert _rel(sys.A, A) < 1e-12
    j = list(sys.input_labels).index("base_acceleration")
    assert sys.B[1, j] == pytest.approx(-P["m"] / (P["m"] + I), rel=1e-12)
    o = list(sys.output_labels).index("relative_force")
    assert sys.D[o, j] == pytest.approx(-P["m"] * I / (P["m"] + I), rel=1e-12)


# -- eq 1 over the CVT range ----------------------------------------------------------------

@pytest.mark.parametrize("damping_model", [0, 1])
@pytest.mark.parametrize("method", ["directional", "finite_difference"])
def test_eq1_natural_frequency_and_damping_ratio(damping_model: int, method: str) -> None:
    rows = L.tmd_frequency_check(50, {"damping_model": damping_model}, method=method)
    prm = fmus.info("TMDCVT").parameters()
    ratios = np.array([r.cvt_ratio for r in rows])
    assert len(rows) >= 50
    assert ratios[0] == prm["cvt_ratio_min"] and ratios[-1] == prm["cvt_ratio_max"]
    assert np.all(np.diff(ratios) > 0)
    tol = 1e-9 if method == "directional" else 1e-8
    detailed = damping_model == 1
    for row in rows:
        # the FMU's I(r) and c(r) against eqs 10-11, written independently in the oracle
        assert row.inertance_kg == pytest.approx(oracle.inertance(row.cvt_ratio), rel=1e-12)
        assert row.damping_Ns_m == pytest.approx(oracle.damping(row.cvt_ratio, P, detailed),
                                                 rel=1e-12)
        assert row.rel_error <= tol and row.zeta_rel_error <= tol
        # and against eq 1 with the paper's k, m (not the FMU's parameters)
        w = math.sqrt(P["k"] / (P["m"] + oracle.inertance(row.cvt_ratio)))
        assert row.omega_fmu_rad_s == pytest.approx(w, rel=tol)
        z = oracle.damping(row.cvt_ratio, P, detailed) / (2 * w * (P["m"] + oracle.inertance(
            row.cvt_ratio)))
        assert row.zeta_fmu == pytest.approx(z, rel=tol)
    # the TMD's range straddles the main oscillator (paper Sec 2): the check is not vacuous
    wn_main = math.sqrt(7 * P["K"] / P["M"])
    assert rows[0].omega_fmu_rad_s > wn_main > rows[-1].omega_fmu_rad_s


def test_eq1_widened_range_fig7() -> None:
    rows = L.tmd_frequency_check(5, {"cvt_ratio_max": 2.48})
    assert rows[-1].inertance_kg == pytest.approx(19.5, abs=0.05)
    assert max(r.rel_error for r in rows) <= 1e-9


def test_friction_on_linearisation_locks_the_tmd() -> None:
    """With d = 11 N the slope of d (2/pi) atan(1e5 v) at v = 0 is a 7e5 N.s/m damper:
    the linear TMD is overdamped, one pole near -k/c_f (it creeps), no eq 1 frequency."""
    r = 1.0
    sys = L.linearise("TMDCVT", None, {"cvt_ratio": r})
    I, c = oracle.inertance(r), oracle.damping(r)
    c_f = c + 2 * P["d"] * P["sigma"] / math.pi
    assert 2 * P["d"] * P["sigma"] / math.pi == pytest.approx(7.0e5, rel=0.001)
    assert -sys.A[1, 1] * (P["m"] + I) == pytest.approx(c_f, rel=1e-12)
    poles = np.sort(np.linalg.eigvals(sys.A).real)
    assert np.all(np.abs(np.linalg.eigvals(sys.A).imag) == 0)
    assert poles[1] == pytest.approx(-P["k"] / c_f, rel=1e-6)
    with pytest.raises(ValueError, match="modal|oscillatory"):
        L.modal_pair(sys)
    with pytest.raises(ValueError, match="friction_force"):
        L.tmd_frequency_check(50, {"friction_force": 11.0})


# -- the rig: two modes and the FRC ---------------------------------------------------------

def _matrices(r: float, damped: bool = True):
    I, c = oracle.inertance(r), oracle.damping(r)
    M, K, C, m, k = P["M"], P["K"], P["C"], P["m"], P["k"]
    if not damped:
        C, c = 0.0, 0.0
    Mm = np.array([[M + I, -I], [-I, m + I]])                      # eqs 12-13, d = 0
    Km = np.array([[7 * K + k, -k], [-k, k]])
    Cm = np.array([[C + c, -c], [-c, c]])
    return Mm, Cm, Km


@pytest.mark.parametrize("source", ["interconnect", "coupled"])
@pytest.mark.parametrize("I_kg", fmus.PAPER_INERTANCES_KG)
def test_rig_modes_match_two_dof_eigenvalues(source: str, I_kg: float) -> None:
    r = oracle.ratio_for(I_kg)
    # undamped: generalized symmetric eigenproblem K phi = w^2 M phi
    Mm, _, Km = _matrices(r, damped=False)
    w_exact = np.sqrt(eigh(Km, Mm, eigvals_only=True))
    undamped = dict(OFF, main_damping=0.0, c_const=0.0, c_I=0.0)
    sys0 = L.rig_linear_model(r, undamped, source=source)
    assert _rel(L.natural_frequencies(sys0), w_exact) < 1e-9
    # damped: the poles of M q'' + C q' + K q = 0 and |pole| as control.damp's omega_n
    Mm, Cm, Km = _matrices(r)
    Mi = np.linalg.inv(Mm)
    poles = np.linalg.eigvals(np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ Km, -Mi @ Cm]]))
    sys = L.rig_linear_model(r, OFF, source=source)
    got = np.linalg.eigvals(sys.A)
    key = np.lexsort
    assert _rel(got[key((got.imag, got.real))], poles[key((poles.imag, poles.real))]) < 1e-9
    wn = np.sort(np.abs(poles[poles.imag > 0]))
    assert _rel(L.natural_frequencies(sys), wn) < 1e-9
    # the main mode is split around omega_n = sqrt(7K/M) by the TMD
    assert wn[0] < math.sqrt(7 * P["K"] / P["M"]) < wn[1]


def test_forcing_column_is_eq14_force() -> None:
    """The crank force enters MainStructure exactly like tmd_force (both act on M, eq 14)."""
    sys = L.linearise("MainStructure", {"speed_rpm": 200.0})
    b, d = L.forcing_column("MainStructure", {"speed_rpm": 200.0})
    j = list(sys.input_labels).index("tmd_force")
    assert _rel(b, sys.B[:, j]) < 1e-9
    assert b[list(sys.state_labels).index("v")] == pytest.approx(1 / P["M"], rel=1e-9)
    assert L.forcing_amplitude() == pytest.approx(P["K"] * P["A"], rel=1e-12)


SPEEDS = np.linspace(150.0, 250.0, 41)


@pytest.mark.parametrize("source", ["interconnect", "coupled"])
@pytest.mark.parametrize("I_kg", [2.4, 7.2, 12.0])
def test_linear_frc_matches_analytic_2x2_solve(source: str, I_kg: float) -> None:
    r = oracle.ratio_for(I_kg)
    sys = L.rig_linear_model(r, OFF, source=source)
    got = L.linear_amplitude(sys, SPEEDS, L.forcing_amplitude(OFF))
    exact = np.array([abs(oracle.linear_response(s, r)[0]) for s in SPEEDS])
    assert np.max(np.abs(got / exact - 1)) < 1e-9
    got_u = L.linear_amplitude(sys, SPEEDS, L.forcing_amplitude(OFF), "relative_displacement")
    exact_u = [abs(np.subtract(*oracle.linear_response(s, r)[::-1])) for s in SPEEDS]
    assert np.max(np.abs(got_u / exact_u - 1)) < 1e-9


@pytest.mark.parametrize("I_kg,speed", [(2.4, 240.0), (7.2, 190.0), (7.2, 222.0),
                                        (9.3, 226.0), (12.0, 205.0)])
def test_linear_frc_matches_cosimulated_frc(I_kg: float, speed: float) -> None:
    from pyfmu_wrapper.analysis.steady_state import steady_state

    r = relations.ratio_for_inertance(I_kg)
    ss = steady_state(speed, r, OFF, path="cosim")
    assert ss.converged
    sys = L.rig_linear_model(r, OFF)
    lin = L.linear_amplitude(sys, [speed], L.forcing_amplitude(OFF))[0]
    assert abs(lin / ss.amplitude_m - 1) < 0.005
    lin_u = L.linear_amplitude(sys, [speed], L.forcing_amplitude(OFF),
                               "relative_displacement")[0]
    assert abs(lin_u / ss.tmd_relative_amplitude_m - 1) < 0.005


# -- friction: describing function ----------------------------------------------------------

@pytest.mark.parametrize("a", [1e-6, 1e-3, 0.3, 1.0, 7.0, 1e2, 1e4])
def test_describing_function_closed_form_matches_quadrature(a: float) -> None:
    d, sigma = 11.0, 1e5
    V = a / sigma
    c = L.friction_equivalent_damping(d, sigma, V)
    assert c == pytest.approx(L.friction_equivalent_damping_quad(d, sigma, V), rel=1e-8)
    assert c <= 2 * d * sigma / math.pi * (1 + 1e-12)          # below the v = 0 slope
    assert c <= 4 * d / (math.pi * V) * (1 + 1e-12)            # below ideal Coulomb


def test_describing_function_limits_and_bad_input() -> None:
    d, V = 11.0, 0.2
    # ideal Coulomb friction c_eq = 4 d/(pi omega U): sigma V = 2e4, error ~ 1/(sigma V)
    assert L.friction_equivalent_damping(d, 1e5, V) == pytest.approx(4 * d / (math.pi * V),
                                                                     rel=1e-4)
    assert L.friction_equivalent_damping(d, 1e5, 0.0) == pytest.approx(2 * d * 1e5 / math.pi)
    for bad in ({"friction_force_N": -1.0}, {"sharpness_s_m": math.nan},
                {"velocity_amplitude_m_s": -0.1}):
        kw = dict(friction_force_N=d, sharpness_s_m=1e5, velocity_amplitude_m_s=V) | bad
        with pytest.raises(ValueError, match=next(iter(bad))):
            L.friction_equivalent_damping(**kw)


@pytest.mark.parametrize("I_kg,speed", [(2.4, 222.0), (7.2, 215.0), (12.0, 190.0)])
def test_equivalent_linearisation_matches_time_domain_frc(I_kg: float, speed: float) -> None:
    """Friction on (d = 11 N): the describing-function damper reproduces the nonlinear
    steady state of CoupledRig within 1 % (the TMD slides the whole cycle here)."""
    from pyfmu_wrapper.analysis.steady_state import steady_state

    r = relations.ratio_for_inertance(I_kg)
    ss = steady_state(speed, r, None, path="coupled")
    assert ss.converged
    eq = L.equivalent_linear_response(speed, r)
    assert abs(eq.amplitude_m / ss.amplitude_m - 1) < 0.01
    assert abs(eq.relative_amplitude_m / ss.tmd_relative_amplitude_m - 1) < 0.01
    # and the friction matters: without it the amplitudes are much further off
    sys = L.rig_linear_model(r, OFF)
    free_x = L.linear_amplitude(sys, [speed], L.forcing_amplitude(OFF))[0]
    free_u = L.linear_amplitude(sys, [speed], L.forcing_amplitude(OFF),
                                "relative_displacement")[0]
    err_eq = max(abs(eq.amplitude_m / ss.amplitude_m - 1),
                 abs(eq.relative_amplitude_m / ss.tmd_relative_amplitude_m - 1))
    err_free = max(abs(free_x / ss.amplitude_m - 1),
                   abs(free_u / ss.tmd_relative_amplitude_m - 1))
    assert err_free > max(0.02, 5 * err_eq)
    assert eq.friction_damping_Ns_m == pytest.approx(L.friction_equivalent_damping(
        P["d"], P["sigma"], speed * math.pi / 30 * eq.relative_amplitude_m))


# -- CLI ------------------------------------------------------------------------------------

def test_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["linearise", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"rows", "max_rel_error"}
    assert len(doc["rows"]) >= 50
    keys = {"cvt_ratio", "inertance_kg", "omega_fmu_rad_s", "omega_formula_rad_s", "rel_error"}
    assert all(set(row) == keys for row in doc["rows"])
    assert doc["max_rel_error"] == max(row["rel_error"] for row in doc["rows"])
    assert doc["max_rel_error"] <= 1e-9
    for row in doc["rows"]:
        w = math.sqrt(P["k"] / (P["m"] + oracle.inertance(row["cvt_ratio"])))
        assert row["omega_fmu_rad_s"] == pytest.approx(w, rel=1e-9)


def test_cli_plot_writes_png_csv_json(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "omega.png"
    assert cli.main(["linearise", "--plot", str(png), "--n-ratios", "12",
                     "--damping-model", "1"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    with png.with_suffix(".csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12 and float(rows[0]["zeta_fmu"]) > 0
    doc = json.loads(png.with_suffix(".json").read_text())
    assert doc["omega_n_main_rad_s"] == pytest.approx(math.sqrt(7 * P["K"] / P["M"]))
    assert len(doc["rows"]) == 12
    capsys.readouterr()
    assert cli.main(["linearise", "--plot", str(tmp_path / "omega.txt")]) == 2
    assert "png" in capsys.readouterr().err


# -- bad input ------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,exc,word", [
    ({"method": "secant"}, ValueError, "method"),
    ({"parameters": {"tmd_masss": 1.0}}, KeyError, "tmd_masss"),
    ({"inputs": {"tmd_force": 1.0}}, KeyError, "tmd_force"),
    ({"states": {"x": 0.0}}, KeyError, "'x'"),
    ({"inputs": {"cvt_ratio": math.inf}}, ValueError, "cvt_ratio"),
    ({"parameters": {"tmd_mass": -1.0}}, ValueError, "tmd_mass"),
    ({"rel_step": 0.0}, ValueError, "rel_step"),
])
def test_bad_input_names_the_field(kwargs: dict, exc: type, word: str) -> None:
    with pytest.raises(exc, match=word):
        L.linearise("TMDCVT", **kwargs)


def test_bad_rig_input() -> None:
    with pytest.raises(KeyError, match="no_such"):
        L.rig_linear_model(1.0, {"no_such": 1.0})
    with pytest.raises(ValueError, match="source"):
        L.rig_linear_model(1.0, OFF, source="magic")
    with pytest.raises(ValueError, match="speeds_rpm"):
        L.linear_amplitude(L.rig_linear_model(1.0, OFF), [-5.0], 1.0)
    with pytest.raises(fmus.FmuError, match="unknown FMU"):
        L.linearise("NoSuchFMU")
