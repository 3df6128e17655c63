"""npsauv2 against the MSS-toolbox reference (npsauv.m, GNU Octave), plus physical checks.

Reference data: tests/data/npsauv_reference_cases.json, a copy of
/work/shared/reference/npsauv2/npsauv_reference_cases.json (README there gives the conventions).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from subeps.sim.models import npsauv
from subeps.sim.vehicle import load_vehicle

DATA = Path(__file__).resolve().parents[1] / "data" / "npsauv_reference_cases.json"
REF = json.loads(DATA.read_text())
RTOL = 1e-12
ATOL_REL = 1e-15  # absolute tolerance as a fraction of max|xdot| of the case

TAU_KEYS = ("tau_control", "tau_hydrodynamic", "tau_crossflow", "tau_hydrostatic")
SCALAR_KEYS = ("prop", "Xprop", "Ct", "epsilon")


@pytest.fixture(scope="module")
def veh():
    return load_vehicle("npsauv2")


def P(veh):
    """The vehicle's parameter record (fields by name)."""
    return npsauv.record(veh.params)


def _close(actual, expected, what: str) -> float:
    """Assert |a - e| <= RTOL |e| + ATOL_REL max|e|; return the worst error in units of that."""
    a = np.atleast_1d(np.asarray(actual, dtype=float))
    e = np.atleast_1d(np.asarray(expected, dtype=float))
    assert a.shape == e.shape, what
    scale = np.max(np.abs(e))
    tol = RTOL * np.abs(e) + ATOL_REL * scale
    err = np.abs(a - e)
    bad = err > tol
    if np.any(bad):
        i = int(np.argmax(err / np.where(tol > 0, tol, np.inf) + bad))
        raise AssertionError(f"{what}: element {i}: got {a[i]!r}, reference {e[i]!r} "
                             f"(|diff| {err[i]:.3g} > tol {tol[i]:.3g})")
    return float(np.max(np.where(tol > 0, err / np.where(tol > 0, tol, 1.0), 0.0)))


def _ids(cases):
    return [f"{c['id']}-{c['tag']}" for c in cases]


def test_reference_file_shape():
    assert len(REF["cases"]) == 50
    assert len(REF["current_cases"]) == 3
    assert REF["state_order"][0].startswith("u") and len(REF["state_order"]) == 17
    assert len(REF["input_order"]) == 5


def test_names(veh):
    assert veh.n_state == 17 and veh.n_input == 5
    assert veh.state_names[:3] == ("u_mps", "v_mps", "w_mps")
    assert veh.state_names[8] == "z_m" and veh.state_names[10] == "theta_rad"
    assert veh.state_names[16] == "n_rpm"
    assert veh.input_names[4] == "n_cmd_rpm"


@pytest.mark.parametrize("case", REF["cases"], ids=_ids(REF["cases"]))
def test_derivative_matches_reference(veh, case):
    x, ui = np.array(case["x"]), np.array(case["ui"])
    npsauv.check_input(veh.params, x, ui)
    _close(veh.derivative(x, ui), case["xdot"], f"case {case['id']} xdot")


@pytest.mark.parametrize("case", REF["cases"] + REF["current_cases"],
                         ids=_ids(REF["cases"]) + [f"current{c['id']}"
                                                   for c in REF["current_cases"]])
def test_intermediates_match_reference(veh, case):
    cur = (case.get("Vc", 0.0), case.get("betaVc", 0.0), case.get("w_c", 0.0))
    fb = npsauv.forces_breakdown(veh.params, case["x"], case["ui"], *cur)
    aux = case["aux"]
    for k in SCALAR_KEYS:
        _close(fb[k], aux[k], f"case {case['id']} {k}")
    _close(fb["u_actual_sat"], aux["u_actual_sat"], f"case {case['id']} u_actual_sat")
    for k in TAU_KEYS:
        _close(fb[k], aux[k], f"case {case['id']} {k}")
    _close(fb["U"], case["U"], f"case {case['id']} U")


@pytest.mark.parametrize("case", REF["current_cases"], ids=_ids(REF["current_cases"]))
def test_current_cases(veh, case):
    xd = npsauv.derivative_with_current(veh.params, case["x"], case["ui"], case["Vc"],
                                        case["betaVc"], case["w_c"])
    _close(xd, case["xdot"], f"current case {case['id']} xdot")
    # the values dict works as well as the parameter record
    xd2 = npsauv.derivative_with_current(veh.values, case["x"], case["ui"], case["Vc"],
                                         case["betaVc"], case["w_c"])
    np.testing.assert_array_equal(xd, xd2)


def test_zero_current_equals_kernel(veh):
    c = REF["cases"][0]
    xd = npsauv.derivative_with_current(veh.params, c["x"], c["ui"], 0.0, 0.3, 0.0)
    np.testing.assert_array_equal(xd, veh.derivative(c["x"], c["ui"]))


def test_worst_error_summary(veh):
    """Not a separate check: the worst error over all cases stays well inside the tolerance."""
    worst = 0.0
    for c in REF["cases"]:
        worst = max(worst, _close(veh.derivative(c["x"], c["ui"]), c["xdot"], str(c["id"])))
    assert worst < 0.5  # at least 2x margin on |diff| <= 1e-12|ref| + 1e-15 max|ref|


# ---- rejection of inputs where the model has no real value

def _ct_below_minus_one_state():
    # propeller ahead at full speed while the boat moves astern slowly: prop ≈ -4.7, Ct ≈ -2.5
    x = np.zeros(17)
    x[0] = -0.4
    x[16] = 1500.0
    return x, np.array([0.0, 0.0, 0.0, 0.0, 1500.0])


def test_ct_below_minus_one_is_rejected(veh):
    x, ui = _ct_below_minus_one_state()
    _, _, Ct, _ = npsauv.propulsion(P(veh), x[0], x[16])
    assert Ct < -1.0
    with pytest.raises(ValueError, match=r"Ct = .* < -1"):
        npsauv.check_input(veh.params, x, ui)
    with pytest.raises(ValueError, match=r"Ct = .* < -1"):
        npsauv.derivative_with_current(veh.params, x, ui, 0.0, 0.0, 0.0)


def test_ct_at_reference_edge_cases_is_accepted(veh):
    for c in REF["cases"]:
        if c["tag"] != "nominal":
            npsauv.check_input(veh.params, c["x"], c["ui"])


def test_vehicle_derivative_rejects_ct_below_minus_one(veh):
    x, ui = _ct_below_minus_one_state()
    with pytest.raises(ValueError, match=r"Ct = .* < -1"):
        veh.derivative(x, ui)


def test_other_undefined_inputs_are_rejected(veh):
    x, ui = np.zeros(17), np.zeros(5)
    npsauv.check_input(veh.params, x, ui)
    x[10] = math.pi / 2
    if math.cos(x[10]) == 0.0:  # cos(fl(π/2)) is 6e-17, so only an exact zero is singular
        with pytest.raises(ValueError, match="singular"):
            npsauv.check_input(veh.params, x, ui)
    x[10] = 0.0
    x[0] = -P(veh)["u_min"]
    with pytest.raises(ValueError, match="u_min"):
        npsauv.check_input(veh.params, x, ui)
    x[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        npsauv.check_input(veh.params, x, ui)


# ---- physical facts

def test_mass_matrix_symmetric_positive_definite_and_as_reference(veh):
    M = P(veh)["M"]
    np.testing.assert_array_equal(M, M.T)
    assert np.all(np.linalg.eigvalsh(M) > 0.0)
    np.testing.assert_allclose(M.ravel(), REF["mass_matrix_M_rowmajor"], rtol=1e-15, atol=0.0)
    np.testing.assert_allclose(P(veh)["x_stations"], REF["crossflow_stations_xL"], rtol=0.0,
                               atol=1e-15)


def test_at_rest_only_restoring_moments_act(veh):
    # zero velocity, neutral buoyancy: a tilted boat feels only the BG righting moments
    x = np.zeros(17)
    x[8] = 123.0  # depth has no effect
    x[9], x[10] = 0.2, -0.3
    xd = veh.derivative(x, np.zeros(5))
    W, zG = veh.values["mass_properties"]["W"], veh.values["mass_properties"]["r_G"][2]
    tau = np.array([0.0, 0.0, 0.0,
                    -zG * W * math.cos(x[10]) * math.sin(x[9]),
                    -zG * W * math.sin(x[10]), 0.0])
    np.testing.assert_allclose(xd[:6], np.linalg.solve(P(veh)["M"], tau), rtol=1e-12, atol=1e-18)
    assert np.all(xd[6:] == 0.0)
    # the moments right the boat: roll and pitch accelerations oppose the angles
    assert xd[3] < 0.0 and xd[4] > 0.0
    # level and at rest: nothing moves at all
    x[9] = x[10] = 0.0
    assert np.all(veh.derivative(x, np.zeros(5)) == 0.0)


def _design_run(u: float) -> tuple[np.ndarray, np.ndarray]:
    # straight and level with the propeller at the design advance ratio prop = 1: thrust
    # balances drag (X_prop = 0), ε = 0, surfaces neutral, W = B: a trim
    n_rpm = u / 0.012 * 60.0 / (2.0 * math.pi)
    x = np.zeros(17)
    x[0] = u
    x[8] = 30.0
    x[16] = n_rpm
    ui = np.zeros(5)
    ui[4] = n_rpm
    return x, ui


def test_level_run_at_design_rpm_stays_in_trim(veh):
    x0, ui = _design_run(1.5)
    assert np.max(np.abs(veh.derivative(x0, ui)[:6])) < 1e-9
    x1 = veh.step(x0, ui, 0.02, 50)
    assert x1[6] == pytest.approx(1.5, rel=1e-9)  # 1 s at 1.5 m/s
    expected = x0.copy()
    expected[6] = x1[6]
    np.testing.assert_allclose(x1, expected, atol=1e-8)


def test_rk4_step_matches_batch_and_is_finite(veh):
    c = REF["cases"][0]
    x, ui = np.array(c["x"]), np.array(c["ui"])
    x1 = veh.step(x, ui, 0.02, 50)
    assert np.all(np.isfinite(x1))
    X = veh.step_batch(np.tile(x, (3, 1)), np.tile(ui, (3, 1)), 0.02, 50)
    np.testing.assert_array_equal(X, np.tile(x1, (3, 1)))
    # actuators approach their commands with the 0.1 s lag
    assert np.all(np.abs(x1[12:16] - ui[:4]) < 1e-3 * np.abs(x[12:16] - ui[:4]) + 1e-12)


def test_rigid_body_velocity_terms_do_no_work_with_textbook_signs(veh):
    """ν·τ_RB(ν) = 0 for the rigid-body velocity terms; MSS's heave and pitch signs break it."""
    rng = np.random.default_rng(7)
    vals = copy.deepcopy(veh.values)
    for k in vals["hydrodynamics"]:
        vals["hydrodynamics"][k] = 0.0
    vals["mass_properties"]["r_G"] = [0.02, -0.01, 0.061]  # exercise every x_G, y_G, z_G term
    powers = {}
    for signs in npsauv.SIGN_CONVENTIONS:
        vals["conventions"]["signs"] = signs
        p = npsauv.build_params(vals)
        worst = 0.0
        for _ in range(20):
            nu = rng.normal(size=6) * np.array([2.0, 0.3, 0.3, 0.2, 0.2, 0.2])
            tau = np.array(npsauv.tau_hydrodynamic(npsauv.record(p), *nu))
            worst = max(worst, abs(nu @ tau) / (np.linalg.norm(nu) * np.linalg.norm(tau)))
        powers[signs] = worst
    assert powers["textbook"] < 1e-14
    assert powers["mss_npsauv_2025"] > 1e-3


def test_sign_conventions_change_only_the_documented_terms(veh):
    vals = copy.deepcopy(veh.values)
    vals["conventions"]["signs"] = "textbook"
    p_tb = npsauv.build_params(vals)
    c = REF["cases"][0]
    a = npsauv.forces_breakdown(veh.params, c["x"], c["ui"])
    b = npsauv.forces_breakdown(p_tb, c["x"], c["ui"])
    for k in ("tau_control", "tau_hydrostatic"):
        np.testing.assert_array_equal(a[k], b[k])
    same = np.array([True, True, False, True, False, True])
    np.testing.assert_array_equal(a["tau_hydrodynamic"][same], b["tau_hydrodynamic"][same])
    not_pitch = [0, 1, 2, 3, 5]
    np.testing.assert_array_equal(a["tau_crossflow"][not_pitch], b["tau_crossflow"][not_pitch])
    u, v, w, p, q, r = c["x"][:6]
    m = P(veh)["mass"]
    zG = P(veh)["zG"]
    heave_rb = m * (u * q - v * p + zG * (p * p + q * q))
    assert b["tau_hydrodynamic"][2] - a["tau_hydrodynamic"][2] == pytest.approx(2 * heave_rb,
                                                                                rel=1e-9)
    Ix, Iz = P(veh)["Ix"], P(veh)["Iz"]
    assert b["tau_hydrodynamic"][4] - a["tau_hydrodynamic"][4] == pytest.approx(
        2 * (Iz - Ix) * p * r, rel=1e-9)
