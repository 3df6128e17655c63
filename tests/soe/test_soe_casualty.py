"""Casualty scenarios in batch form (sim.casualty): rows are independent, histories agree,
and the three casualties do what their names say."""

from __future__ import annotations

import math

import numpy as np
import pytest

from subeps.sim import casualty as C

JAM = math.radians(25.0)


def test_a_row_does_not_depend_on_its_batch(vehicle):
    """Same start → bit-identical result alone, in a batch, and in another order."""
    s = C.jam_dive(vehicle, JAM, 5.0, duration_s=60.0)
    speeds = np.array([8.0, 18.0, 12.0, 18.0, 4.0])
    depths = np.array([150.0, 100.0, 60.0, 100.0, 250.0])
    stops = {"surface_m": 10.0, "z_stop_m": 300.0}
    batch = C.run(vehicle, s, speeds, depths, **stops)
    alone = C.run(vehicle, s, [18.0], [100.0], **stops)
    rev = C.run(vehicle, s, speeds[::-1], depths[::-1], **stops)
    for k in C.Outcome.FIELDS:
        a = getattr(batch, k)
        np.testing.assert_array_equal([a[1], a[3], getattr(alone, k)[0], getattr(rev, k)[1]],
                                      [a[1]] * 4, err_msg=k)    # NaN equal to NaN
        np.testing.assert_array_equal(a, getattr(rev, k)[::-1])


def test_history_follows_the_batch_run_exactly(vehicle):
    s = C.flooding(vehicle, "mid", 0.05, 15.0, pitch_hold=C.PitchHold(math.radians(25.0)),
                   duration_s=200.0)
    stops = {"surface_m": 10.0, "z_stop_m": 300.0, "pitch_stop_rad": math.radians(45.0)}
    out = C.run(vehicle, s, [6.0], [150.0], **stops)
    tr = C.history(vehicle, s, 6.0, 150.0, record_every=7, **stops)
    assert tr.meta["end"] == C.END_NAMES[out.end[0]]
    assert tr.t[-1] == pytest.approx(out.t_end_s[0])
    assert tr["z_m"][-1] == out.z_end_m[0]            # same integrator calls: same bits
    assert tr["z_m"].max() <= out.z_max_m[0]          # samples never exceed the tracked peak
    # the planesman holds the up-angle: orders change in time, within the plane limits
    cmd = tr["stern_plane_cmd_rad"]
    assert np.ptp(cmd[tr.t > s.recovery_s]) > 0.05
    assert np.all(np.abs(cmd) <= vehicle.values["stern_plane"]["max_rad"] + 1e-12)


def test_jam_dive_recovery_bounds_the_excursion(vehicle):
    """At 18 kn the jammed planes take the boat down; the recovery stops it, and without the
    blow it goes deeper."""
    stops = {"surface_m": 10.0}
    rec = C.run(vehicle, C.jam_dive(vehicle, JAM, 5.0), [18.0], [100.0], **stops)
    no_blow = C.run(vehicle, C.jam_dive(vehicle, JAM, 5.0, blow=()), [18.0], [100.0], **stops)
    late = C.run(vehicle, C.jam_dive(vehicle, JAM, 60.0, duration_s=80.0), [18.0], [100.0])
    assert 100.5 < rec.z_max_m[0] < no_blow.z_max_m[0] < late.z_max_m[0]
    assert late.z_max_m[0] > 300.0                   # 60 s unchecked: far past the test depth
    assert rec.theta_min_rad[0] < math.radians(-20.0)   # bow down
    assert rec.recovery_s < rec.t_z_max_s[0] < rec.t_end_s[0]
    assert C.END_NAMES[rec.end[0]] == "surface"      # the blow brings the boat up


def test_stops_end_rows_and_say_why(vehicle):
    s = C.jam_dive(vehicle, JAM, 30.0, duration_s=80.0)
    out = C.run(vehicle, s, [20.0, 20.0], [250.0, 250.0], z_stop_m=280.0)
    assert list(out.end) == [C.END_DEPTH] * 2 and np.all(out.t_end_s < 80.0)
    out = C.run(vehicle, s, [20.0], [150.0], pitch_stop_rad=math.radians(30.0))
    assert out.end[0] == C.END_PITCH and out.pitch_peak_rad[0] > math.radians(30.0)


def test_flooding_without_a_blow_sinks_and_the_emergency_rise_saves(vehicle):
    sink = C.flooding(vehicle, "mid", 0.05, 10.0, blow=(), planes="hold", ahead_rpm=0.0,
                      duration_s=200.0)
    rise = C.flooding(vehicle, "mid", 0.05, 10.0, duration_s=200.0)
    a = C.run(vehicle, sink, [5.0], [150.0], surface_m=10.0)
    b = C.run(vehicle, rise, [5.0], [150.0], surface_m=10.0)
    assert a.z_max_m[0] > 250.0 and a.z_end_m[0] == a.z_max_m[0]   # still going down
    assert C.END_NAMES[b.end[0]] == "surface" and b.z_max_m[0] < 160.0


def test_jam_to_rise_records_the_shallowest_depth(vehicle):
    s = C.jam_rise(vehicle, JAM, 5.0, stop_shaft_below_mps=0.5, duration_s=60.0)
    out = C.run(vehicle, s, [16.0, 16.0], [15.0, 60.0], surface_m=10.0)
    assert C.END_NAMES[out.end[0]] == "surface" and out.z_min_m[0] < 10.0   # broach
    assert out.z_min_m[1] > 10.0 and out.z_min_m[1] < 60.0 - 5.0          # rose, held under
    assert out.theta_max_rad[1] > math.radians(10.0)                     # bow up


def test_scenario_checks_its_inputs(vehicle):
    with pytest.raises(ValueError, match="compartment"):
        C.flooding(vehicle, "galley", 0.05, 10.0)
    with pytest.raises(ValueError, match="MBT"):
        C.jam_dive(vehicle, JAM, 5.0, blow=("bow",))
    with pytest.raises(ValueError, match="after the end"):
        C.jam_dive(vehicle, JAM, 200.0, duration_s=100.0)


def test_blow_control_valves_follow_the_predicted_pitch():
    bc = C.BlowControl(bow_shut_rad=math.radians(25.0), stern_open_rad=math.radians(15.0),
                       stern_vent_rad=math.radians(15.0), bow_vent_rad=math.radians(35.0),
                       lead_s=10.0, bow=("fwd",), stern=("aft",))
    theta = np.radians([0.0, 20.0, 30.0, 40.0, 20.0, 20.0])
    q = np.radians([0.0, 0.0, 0.0, 0.0, 1.0, -1.0])     # predicted: 0, 20, 30, 40, 30, 10°
    v = bc.valves(theta, q)
    np.testing.assert_array_equal(v["blow_fwd"], [1, 1, 0, 0, 0, 1])
    np.testing.assert_array_equal(v["vent_fwd"], [0, 0, 0, 1, 0, 0])
    np.testing.assert_array_equal(v["blow_aft"], [0, 1, 1, 1, 1, 0])
    np.testing.assert_array_equal(v["vent_aft"], [1, 0, 0, 0, 0, 1])
    with pytest.raises(ValueError, match="stern vent"):
        C.BlowControl(0.4, 0.2, 0.3, 0.6, 10.0, ("fwd",), ("aft",))
    with pytest.raises(ValueError, match="both"):
        C.BlowControl(0.4, 0.2, 0.2, 0.6, 10.0, ("fwd",), ("fwd",))


def test_blow_control_holds_the_up_angle_of_the_emergency_rise(vehicle):
    """6 kn from 200 m: blown open-loop, the Munk moment of the rise pitches the bow down past
    -35°; with the blow valves steering the pitch the boat rises bow up and surfaces, and
    history follows the batch run bit for bit."""
    hold = C.PitchHold(math.radians(25.0))
    bow, stern = C.bow_and_stern_groups(vehicle, ("fwd", "aft"))
    assert (bow, stern) == (("fwd",), ("aft",))
    bc = C.BlowControl(math.radians(25.0), math.radians(15.0), math.radians(15.0),
                       math.radians(35.0), 15.0, bow, stern)
    stops = {"surface_m": 10.0, "z_stop_m": 300.0, "pitch_stop_rad": math.radians(85.0)}
    open_loop = C.flooding(vehicle, "mid", 0.05, 15.0, pitch_hold=hold, duration_s=300.0)
    steered = C.flooding(vehicle, "mid", 0.05, 15.0, pitch_hold=hold, blow_control=bc,
                         duration_s=300.0)
    a = C.run(vehicle, open_loop, [6.0], [200.0], **stops)
    b = C.run(vehicle, steered, [6.0], [200.0], **stops)
    assert a.theta_min_rad[0] < math.radians(-35.0)
    assert C.END_NAMES[b.end[0]] == "surface"
    assert math.radians(-10.0) < b.theta_min_rad[0] and b.theta_max_rad[0] < math.radians(30.0)
    assert b.t_end_s[0] < a.t_end_s[0]
    batch = C.run(vehicle, steered, [2.0, 6.0, 12.0], [250.0, 200.0, 100.0], **stops)
    for k in C.Outcome.FIELDS:                                # rows never interact
        np.testing.assert_array_equal(getattr(batch, k)[1], getattr(b, k)[0], err_msg=k)
    tr = C.history(vehicle, steered, 6.0, 200.0, record_every=7, **stops)
    assert tr["z_m"][-1] == b.z_end_m[0] and tr.t[-1] == pytest.approx(b.t_end_s[0])
    after = tr.t > steered.recovery_s
    for valve in ("blow_fwd", "blow_aft", "vent_aft"):
        assert np.ptp(tr[valve][after]) == 1.0, valve        # the crew works every valve
    assert steered.as_dict()["blow_control"]["stern"] == ["aft"]
    with pytest.raises(ValueError, match="does not blow"):
        C.flooding(vehicle, "mid", 0.05, 15.0, blow=("fwd",), blow_control=bc)


# --- the new crew law, surfaces and criteria ------------------------------------------------

def test_depth_hold_law_is_the_documented_one():
    """θ_t = clip(k_depth·(z − z_rec) + k_rate·ż, ±max); δ = k_θ·(θ − θ_t) + k_q·q."""
    h = C.DepthHold(("stern_plane",), k_depth=math.radians(1.0), k_rate=math.radians(20.0),
                    pitch_max_rad=math.radians(5.0))
    theta = np.radians([0.0, 0.0, 0.0, 2.0])
    q = np.array([0.0, 0.0, 0.0, 0.01])
    z_err = np.array([0.0, 2.0, 50.0, -1.0])
    zdot = np.array([0.0, 0.05, 0.0, -0.1])
    target = np.radians([0.0, 2.0 + 1.0, 5.0, -1.0 - 2.0])     # bow up while deep or sinking
    np.testing.assert_allclose(h.demand(theta, q, z_err, zdot),
                               2.0 * (theta - target) + 10.0 * q, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="planes"):
        C.DepthHold(("rudder",), 0.1, 0.1, 0.1)
    assert h.as_dict()["k_depth_rad_per_m"] == pytest.approx(math.radians(1.0))


def test_jams_of_every_surface_and_their_checks(vehicle):
    hold = C.DepthHold(("stern_plane",), math.radians(1.0), math.radians(20.0),
                       math.radians(5.0))
    s = C.jam(vehicle, "sail_plane", 0.4363, 5.0, shaft="hold", depth_hold=hold, name="sj")
    assert s.fault == {"sail_plane_jammed": 1.0, "sail_plane_jam_rad": 0.4363}
    assert s.recovery == {} and "sail planes jam at 25.0° dive" in s.description
    r = C.jam(vehicle, "rudder", 0.5236, 5.0, shaft="stop", depth_hold=hold)
    assert r.recovery == {"rpm_cmd": 0.0} and "rudder jams 30.0° hard over" in r.description
    with pytest.raises(ValueError, match="jammed"):
        C.jam(vehicle, "stern_plane", 0.4, 5.0, depth_hold=hold)          # steers the jam
    with pytest.raises(ValueError, match="orders the jammed"):
        C.jam(vehicle, "sail_plane", 0.4, 5.0, sail_planes="full_rise")
    with pytest.raises(ValueError, match="surface"):
        C.jam(vehicle, "bow_thruster", 0.4, 5.0)


def test_heel_is_tracked_and_the_rudder_recovery_limits_it(vehicle):
    """A hard-over rudder at 20 kn heels the boat and, unchecked, takes it 30+ m down in the
    turn; stopping the shaft with the stern planes holding the depth keeps both small, and
    the batch's heel extrema match the recorded history."""
    hold = C.DepthHold(("stern_plane",), math.radians(1.0), math.radians(20.0),
                       math.radians(5.0))
    free = C.jam(vehicle, "rudder", 0.5236, 5.0, shaft="hold", duration_s=120.0)
    rec = C.jam(vehicle, "rudder", 0.5236, 5.0, shaft="stop", depth_hold=hold,
                duration_s=120.0)
    a = C.run(vehicle, free, [20.0], [150.0])
    b = C.run(vehicle, rec, [20.0], [150.0])
    assert a.heel_peak_rad[0] > math.radians(8.0) and a.z_max_m[0] > 150.0 + 25.0
    assert b.heel_peak_rad[0] < a.heel_peak_rad[0] and b.z_max_m[0] < 150.0 + 6.0
    tr = C.history(vehicle, rec, 20.0, 150.0, record_every=1)
    assert np.abs(tr["phi_rad"]).max() == pytest.approx(b.heel_peak_rad[0], abs=1e-12)
    out = C.run(vehicle, free, [20.0], [150.0], heel_stop_rad=math.radians(5.0))
    assert C.END_NAMES[out.end[0]] == "heel" and out.t_end_s[0] < 120.0


def test_histories_of_a_batch_are_the_single_histories(vehicle):
    s = C.jam_dive(vehicle, JAM, 5.0, duration_s=60.0, stop_shaft_above_m=20.0)
    stops = {"surface_m": 10.0, "z_stop_m": 300.0}
    trs = C.histories(vehicle, s, [18.0, 6.0], [100.0, 40.0], record_every=13, **stops)
    for tr, (u, z) in zip(trs, [(18.0, 100.0), (6.0, 40.0)], strict=True):
        one = C.history(vehicle, s, u, z, record_every=13, **stops)
        np.testing.assert_array_equal(tr.x, one.x)
        np.testing.assert_array_equal(tr.u, one.u)
        assert tr.meta["end"] == one.meta["end"]


def test_a_crash_stop_ends_above_its_depth(vehicle):
    """Backing on until the boat is above 20 m, then the shaft is stopped for good."""
    s = C.jam_dive(vehicle, JAM, 5.0, stop_shaft_above_m=20.0, duration_s=120.0)
    tr = C.history(vehicle, s, 10.0, 60.0, record_every=20, surface_m=5.0)
    rpm = tr["rpm_cmd"]
    after = tr.t > s.recovery_s
    above = tr["z_m"] < 20.0
    assert np.all(rpm[after & ~above & (tr.t < tr.t[above][0])] < 0.0)   # backing while deep
    assert np.all(rpm[tr.t > tr.t[above][0]] == 0.0)                      # stopped after
