"""Physical facts of the suboff70 plant: each test breaks if the model is wrong."""

from __future__ import annotations

import math

import numpy as np
import pytest

from subeps.firmware_py.signals import KNOT_MPS
from subeps.sim.models.submarine import resistance_coefficient, tank_status
from subeps.sim.physics.propeller import four_quadrant_thrust_torque
from subeps.sim.simulate import Event, simulate
from subeps.sim.trim import trim_level
from subeps.sim.vehicle import load_vehicle
from subeps.tools.derive_suboff70 import L_PP_MODEL_M, NU_TANK, RESISTANCE_DATA, RHO_TANK, derive

DT = 0.05


@pytest.fixture(scope="module")
def v():
    return load_vehicle("suboff70")


def prime(v, name):
    return v.values["hydro"][name]


# --- geometry ------------------------------------------------------------------------------

def test_vehicle_file_geometry_is_what_the_offsets_give(v):
    d = derive()
    g = v.values["geometry"]
    assert g["displacement_m3"] == pytest.approx(d["displacement_m3"], rel=1e-6)
    assert g["x_B_m"] == pytest.approx(d["x_B_m"], abs=1e-4)
    assert g["L_ref_m"] == pytest.approx(d["L_ref_m"], rel=1e-6)
    assert g["strip_x_m"] == d["strip_x_m"]
    assert g["strip_radius_m"] == d["strip_radius_m"]
    assert v.values["resistance"]["form_factor"] == pytest.approx(d["form_factor"], abs=1e-5)
    # ≈2,900 m³ and ≈2,980 t submerged (REFERENCES.md §1)
    assert 2850 < g["displacement_m3"] < 2950
    # the strip table integrates to the displacement within 0.5 % (midpoint rule, 40 strips)
    strips_vol = sum(math.pi * r * r * g["strip_dx_m"] for r in g["strip_radius_m"])
    assert strips_vol == pytest.approx(g["displacement_m3"], rel=5e-3)


def test_vertical_plane_stability_index_matches_the_design_study(v):
    """Hull alone is dynamically unstable in the vertical plane: index ≈ −1.1 (DESIGN.md)."""
    c = v.params[0]
    m_prime = c.vol * c.rho / (0.5 * c.rho * c.L ** 3)
    index = 1 - prime(v, "M_w") * (prime(v, "Z_q") + m_prime) / (prime(v, "Z_w") * prime(v, "M_q"))
    assert index == pytest.approx(-1.1, abs=0.05)


# --- trim and resistance -------------------------------------------------------------------

@pytest.mark.parametrize("kn", [5, 10, 15, 20])
def test_level_trim_exists(v, kn):
    t = trim_level(v, kn, 100.0)
    assert t.residual < 1e-9
    d = v.derivative(t.x, t.u)
    assert np.max(np.abs(d[:6])) < 1e-8          # all body accelerations zero, not just the solved
    assert abs(d[v.state_index["z_m"]]) < 1e-9    # level: no depth change
    assert abs(t.stern_plane_rad) < math.radians(1.0)


def test_speed_rises_with_rpm(v):
    rpms = [trim_level(v, kn, 100.0).rpm for kn in (2, 5, 10, 15, 20)]
    assert all(b > a for a, b in zip(rpms, rpms[1:], strict=False))
    # and dynamically: more rpm from the same trim gives more speed after 300 s
    t = trim_level(v, 10, 100.0)
    finals = []
    for rpm in (40.0, 80.0, 120.0):
        u = t.u.copy()
        u[v.input_index["rpm_cmd"]] = rpm
        x = v.step(t.x, u, DT, int(300 / DT))
        finals.append(x[0])
    assert finals[0] < t.x[0] < finals[1] < finals[2]


@pytest.mark.parametrize("kn", [5, 10, 15, 20])
def test_level_trim_is_reached(v, kn):
    """Below the critical speed the boat settles on trim by itself; above it (the SUBOFF
    derivatives make the hull unstable in the vertical plane) it needs the planes: a PD pitch
    and depth loop on the stern planes holds the trim."""
    t = trim_level(v, kn, 100.0)
    x0 = t.x.copy()
    x0[v.state_index["theta_rad"]] = math.radians(1.0)
    ids, iz, ith, iq = (v.input_index["stern_plane_cmd_rad"], v.state_index["z_m"],
                        v.state_index["theta_rad"], v.state_index["q_radps"])

    def autopilot(_t, x, u):
        z_dot = -x[0] * math.sin(x[ith]) + x[2] * math.cos(x[ith])
        theta_c = np.clip(0.02 * (x[iz] - 100.0) + 0.2 * z_dot, -0.1, 0.1)   # deeper → nose up
        u[ids] = np.clip(1.5 * (x[ith] - theta_c) + 10.0 * x[iq], -0.4, 0.4)

    open_loop = simulate(v, x0, t.u, DT, 400.0, record_every=20)
    closed = simulate(v, x0, t.u, DT, 400.0, controller=autopilot, record_every=20)
    tail = slice(-50, None)                       # the last 50 s
    assert np.max(np.abs(closed["z_m"][tail] - 100.0)) < 0.5
    assert np.max(np.abs(closed["theta_rad"][tail])) < math.radians(0.2)
    assert abs(closed["u_mps"][-1] - kn * KNOT_MPS) < 0.02 * kn * KNOT_MPS
    theta_ol = np.max(np.abs(open_loop["theta_rad"][tail]))
    if kn <= 10:
        assert theta_ol < math.radians(0.2)       # stable: the perturbation dies away
    else:
        assert theta_ol > math.radians(1.0)       # unstable: the oscillation has grown


def test_resistance_coefficient_matches_suboff_towing_tank_data(v):
    """The resistance law, evaluated at model scale, against Liu & Huang (1998).

    Tolerance 6 %: one ITTC-57 form factor fitted to all six speeds leaves residuals of
    −5.5 % (the lowest speed, nearest laminar effects) to +1.7 %.
    """
    c = v.params[0]
    s_model = c.S / (v.values["geometry"]["L_oa_m"] / 4.356) ** 2
    model = c._replace(L=L_PP_MODEL_M, nu=NU_TANK, delta_CA=0.0)
    for v_kn, r_n in RESISTANCE_DATA:
        u = v_kn * KNOT_MPS
        ct_data = r_n / (0.5 * RHO_TANK * s_model * u * u)
        assert resistance_coefficient(u, model) == pytest.approx(ct_data, rel=0.06)
    # Full scale: lower C_T at the larger Reynolds number, and the trim thrust balances it.
    assert resistance_coefficient(10.0, c) < resistance_coefficient(10.0, model)
    t = trim_level(v, 15.0, 100.0)
    u = t.x[0]
    T, _Q, _b = four_quadrant_thrust_torque((1 - c.w_wake) * u, t.rpm / 60, c.D_prop, c.rho,
                                            *v.params[4])
    drag = 0.5 * c.rho * c.S * resistance_coefficient(u, c) * u * u
    assert (1 - c.t_ded) * T == pytest.approx(drag, rel=1e-6)


# --- pitch oscillation at rest --------------------------------------------------------------

def test_pitch_oscillation_period_at_rest(v):
    """Period from the metacentric restoring moment W·BG and the pitch inertia with added
    inertia (surge and heave coupling eliminated from the linear mass matrix)."""
    c = v.params[0]
    x0 = v.model.initial_state(v, 100.0)
    x0[v.state_index["theta_rad"]] = math.radians(2.0)
    u0 = v.zero_input()
    tr = simulate(v, x0, u0, DT, 400.0)
    th = tr["theta_rad"]
    cross = np.where((th[:-1] > 0) & (th[1:] <= 0))[0]
    t_cross = tr.t[cross] + DT * th[cross] / (th[cross] - th[cross + 1])
    period = float(np.mean(np.diff(t_cross)))

    q3, q4, q5 = (0.5 * c.rho * c.L ** k for k in (3, 4, 5))
    m = c.rho * c.vol
    z_G = c.z_B + v.values["mass"]["BG_m"]
    x_G = c.x_B
    Iy = m * (v.values["mass"]["k_y_m"] ** 2 + x_G ** 2 + z_G ** 2)
    # [u, w, q] block of the mass matrix
    A = np.array([[m - q3 * c.X_udot, 0.0, m * z_G],
                  [0.0, m - q3 * c.Z_wdot, -m * x_G - q4 * c.Z_qdot],
                  [m * z_G, -m * x_G - q4 * c.M_wdot, Iy - q5 * c.M_qdot]])
    i_eff = A[2, 2] - A[2, :2] @ np.linalg.solve(A[:2, :2], A[:2, 2])
    predicted = 2 * math.pi * math.sqrt(i_eff / (m * c.g * v.values["mass"]["BG_m"]))
    assert period == pytest.approx(predicted, rel=0.01)
    assert 60 < period < 150      # a 70 m boat with BG = 0.5 m


# --- crash stop and the four-quadrant propeller ---------------------------------------------

def test_four_quadrant_data_reproduce_published_bollard_coefficients(v):
    AT, BT, AQ, BQ = v.params[4]
    k = (math.pi / 8) * (0.7 * math.pi) ** 2
    D = 4.0
    for n, kt0, kq0 in ((1.0, 0.445, 0.0666), (-1.0, -0.347, -0.0628)):
        T, Q, _ = four_quadrant_thrust_torque(0.0, n, D, 1000.0, AT, BT, AQ, BQ)
        kt = T / (1000.0 * n * n * D ** 4)
        kq = Q / (1000.0 * n * n * D ** 5)
        assert kt == pytest.approx(kt0, abs=0.004) and kq == pytest.approx(kq0, abs=0.001)
        assert k > 0
    # the series is periodic: no jump across the β = ±π branch (astern at zero advance speed)
    Ta, Qa, ba = four_quadrant_thrust_torque(-1e-9, -1.0, D, 1000.0, AT, BT, AQ, BQ)
    Tb, Qb, bb = four_quadrant_thrust_torque(1e-9, -1.0, D, 1000.0, AT, BT, AQ, BQ)
    assert abs(abs(ba) - math.pi) < 1e-6 and abs(abs(bb) - math.pi) < 1e-6
    assert Ta == pytest.approx(Tb, rel=1e-6) and Qa == pytest.approx(Qb, rel=1e-6)


def test_crash_stop_from_15_kn_passes_through_all_four_quadrants(v, capsys):
    t = trim_level(v, 15.0, 100.0)
    rpm_max = v.values["shaft"]["rpm_max"]
    tr = simulate(v, t.x, t.u, DT, 400.0,
                  [Event(10.0, {"rpm_cmd": -rpm_max}), Event(200.0, {"rpm_cmd": rpm_max})])
    c = v.params[0]
    u, n = tr["u_mps"], tr["shaft_rpm"] / 60.0
    TQB = np.array([four_quadrant_thrust_torque((1 - c.w_wake) * ui, ni, c.D_prop, c.rho,
                                                *v.params[4]) for ui, ni in zip(u, n, strict=True)])
    T, Q, beta = TQB.T
    # speed falls through zero into sternway, then back to headway
    i_stop = int(np.argmax(u < 0))
    assert i_stop > 0 and u.min() < -2.0 and u[-1] > 0
    quadrants = {(bool(ni >= 0), bool(ui >= 0)) for ui, ni in zip(u, n, strict=True)}
    assert quadrants == {(True, True), (False, True), (False, False), (True, False)}
    # continuous: no step of more than 2 % of the thrust range between 0.05 s samples
    assert np.max(np.abs(np.diff(T))) < 0.02 * np.ptp(T)
    assert np.max(np.abs(np.diff(Q))) < 0.02 * np.ptp(Q)
    stopping_time = tr.t[i_stop] - 10.0
    head_reach = tr["x_m"][i_stop] - tr["x_m"][int(10.0 / DT)]
    with capsys.disabled():
        print(f"\n  crash stop from 15 kn: stopping time {stopping_time:.1f} s, "
              f"head reach {head_reach:.0f} m ({head_reach / 70:.1f} boat lengths)")
    assert 20.0 < stopping_time < 180.0
    assert 70.0 < head_reach < 700.0
    # the boat stays controllable in depth without planes for the stop itself (±5 m)
    assert np.ptp(tr["z_m"][: i_stop]) < 5.0


# --- main ballast tank blow ------------------------------------------------------------------

def test_mbt_blow_from_100_m(v):
    t = trim_level(v, 5.0, 100.0)
    ev = [Event(5.0, {"blow_fwd": 1.0, "blow_aft": 1.0}),
          Event(15.0, {"blow_fwd": 0.0, "blow_aft": 0.0}),
          Event(60.0, {"blow_fwd": 1.0, "blow_aft": 1.0})]
    tr = simulate(v, t.x, t.u, DT, 400.0, ev)
    status = [tank_status(v.params, x, u)[0] for x, u in zip(tr.x, tr.u, strict=True)]
    flow = np.array([s["blow_mass_flow_kgps"] for s in status])
    choked = np.array([s["choked"] for s in status])
    water = np.array([s["water_volume_m3"] for s in status])
    dry = np.array([s["dry"] for s in status])
    z = tr["z_m"]
    assert z.min() < 10.0                             # the boat rises to the surface
    open_ = flow > 0
    first = np.argmax(open_)
    assert choked[first]                              # full bank → choked flow
    assert np.any(open_ & ~choked)                    # the emptied bank ends subsonic
    assert np.argmax(open_ & ~choked) > first
    # valve shut from 15 s: no air enters, yet on the way up water keeps leaving as the air
    # expands, until the tank is dry (before the boat reaches the surface)
    surfaced = tr.t[np.argmax(z < 5.0)]
    shut = (tr.t > 15.5) & (tr.t < surfaced)
    assert np.all(flow[shut] == 0.0)
    w_shut = water[shut]
    assert w_shut[0] > 10.0 and w_shut[-1] < w_shut[0] - 10.0
    assert np.all(np.diff(w_shut) <= 1e-9)
    assert np.any(dry[shut])                          # the tank runs dry
    assert water.min() == pytest.approx(0.0, abs=1e-9)


# --- flooding -------------------------------------------------------------------------------

def test_flooding_at_200_m(v):
    t = trim_level(v, 5.0, 200.0)
    u = t.u.copy()
    area = 0.02
    u[v.input_index["hole_area_m2_mid"]] = area
    c = v.params[0]
    cmp = v.values["compartment"][1]
    d = v.derivative(t.x, u)
    dp = c.rho * c.g * (200.0 + cmp["z_m"])          # sea minus 1 atm inside
    formula = cmp["Cd"] * area * math.sqrt(2 * dp / c.rho)
    # the orifice law is smoothed over 0.1 bar: a 0.25 % effect at 20 bar
    assert d[v.state_index["flood_water_m3_mid"]] == pytest.approx(formula, rel=3e-3)
    tr = simulate(v, t.x, u, DT, 300.0, record_every=20)
    assert tr["z_m"][-1] > 300.0                      # without recovery the boat sinks
    assert np.all(np.diff(tr["flood_water_m3_mid"]) > 0)


# --- stern-plane jam ------------------------------------------------------------------------

def test_stern_plane_jam_at_full_dive_at_15_kn(v):
    t = trim_level(v, 15.0, 100.0)
    jam = {"stern_plane_jammed": 1.0, "stern_plane_jam_rad": v.values["stern_plane"]["max_rad"]}
    tr = simulate(v, t.x, t.u, DT, 120.0, [Event(5.0, jam)], record_every=10)
    assert tr["stern_plane_rad"][-1] == pytest.approx(jam["stern_plane_jam_rad"])
    assert tr["z_m"].max() > 200.0                    # the dive develops
    rec = {"rpm_cmd": -v.values["shaft"]["rpm_max"],
           "sail_plane_cmd_rad": -v.values["sail_plane"]["max_rad"],
           "blow_fwd": 1.0, "blow_aft": 1.0}
    tr = simulate(v, t.x, t.u, DT, 200.0, [Event(5.0, jam), Event(15.0, rec)], record_every=10)
    peak = tr["z_m"].max()
    assert peak < 150.0                               # recovered well above the limit depth
    assert tr["z_m"][-1] < peak - 50.0                # and on the way up
    # the commanded stern plane was ignored: the jam holds
    assert tr["stern_plane_rad"][-1] == pytest.approx(jam["stern_plane_jam_rad"])


# --- batch and determinism ------------------------------------------------------------------

def test_batch_equals_single_runs_with_per_row_commands_and_faults(v):
    t = trim_level(v, 12.0, 150.0)
    N = 24
    rng = np.random.default_rng(7)
    X = np.tile(t.x, (N, 1))
    U = np.tile(t.u, (N, 1))
    iu = v.input_index
    U[:, iu["stern_plane_cmd_rad"]] = rng.uniform(-0.3, 0.3, N)
    U[:, iu["rpm_cmd"]] = rng.uniform(-180, 180, N)
    U[::3, iu["stern_plane_jammed"]] = 1.0
    U[::3, iu["stern_plane_jam_rad"]] = 0.4
    U[1::4, iu["blow_aft"]] = 1.0
    U[2::5, iu["hole_area_m2_fwd"]] = 0.05
    Xb = v.step_batch(X, U, DT, 400)
    for j in range(N):
        xs = v.step(X[j], U[j], DT, 400)
        np.testing.assert_allclose(Xb[j], xs, rtol=1e-12, atol=1e-12)
    assert len({tuple(np.round(r, 6)) for r in Xb}) > N // 2    # the rows really differ


@pytest.mark.reliability(area="Determinism",
                         row="plant and sensor suite, same inputs and seed",
                         expected="bit-identical states and readings; step k's noise "
                                  "depends on (seed, k) only")
def test_same_inputs_give_bit_identical_runs(v):
    from subeps.sim.sensors import SensorSuite

    t = trim_level(v, 10.0, 100.0)
    ev = [Event(3.0, {"stern_plane_jammed": 1.0, "stern_plane_jam_rad": 0.3})]
    a = simulate(v, t.x, t.u, DT, 60.0, ev)
    b = simulate(v, t.x, t.u, DT, 60.0, ev)
    assert a.x.tobytes() == b.x.tobytes()

    def readings(seed: int, steps) -> np.ndarray:
        s = SensorSuite(v, seed=seed)            # measure() overwrites its buffers: copy
        return np.array([s.measure(k, a.x[k]).values.copy() for k in steps])

    steps = range(len(a.x))
    r1, r2 = readings(3, steps), readings(3, steps)
    assert r1.tobytes() == r2.tobytes()
    assert r1.shape == (len(a.x), len(SensorSuite(v).out))
    assert np.all(np.isfinite(r1)) and len({r.tobytes() for r in r1}) == len(r1)  # really noisy
    # the noise of step k is a function of (seed, k): one step alone reads the same
    for k in (0, 417, len(a.x) - 1):
        assert readings(3, [k]).tobytes() == r1[k:k + 1].tobytes(), k
    r3 = readings(4, [0])
    assert r3.tobytes() != r1[:1].tobytes()
