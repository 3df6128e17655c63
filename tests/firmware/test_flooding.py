"""Flooding detection: the heaviness observer sees the water come in, normal manoeuvres do not
look like flooding, and the detection is early enough for the SOE's assumption (15 s)."""

from __future__ import annotations

import json
import math

import harness
import numpy as np
import pytest

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.heave import DATA_DIR, HeavinessObserver, load_heave_model
from subeps.firmware_py.io import MODE_FLOOD_RECOVERY, MODE_NORMAL
from subeps.sim.sensors import SensorFault, SensorModel
from subeps.sim.trim import trim_level
from subeps.sim.vehicle import load_vehicle
from subeps.tools.soe.spec import load_spec

HOLE_T = 20.0


@pytest.fixture(scope="module")
def v():
    return load_vehicle("suboff70")


def _fly(v, kn, z0, duration, events=(), seed=3, faults=()):
    """Firmware flies the plant from a level trim with noisy sensors (``harness.run``).
    Returns fw, rows of (t, depth m, water in the mid compartment t, heaviness t, heaviness
    rate t/s, mode), and harness.run's full rows."""
    tr = trim_level(v, kn, z0)
    fw = Firmware("suboff70", 20)
    iw = v.state_index["flood_water_m3_mid"]
    rho_t = v.values["environment"]["rho_kgpm3"] / 1e3
    _, hist = harness.run(v, fw, tr.x, tr.u, duration, events,
                          sensors=SensorModel(v, seed=seed, faults=list(faults)),
                          extra=lambda fw, x: (x[iw] * rho_t, fw.heaviness.heaviness_t,
                                               fw.heaviness.heaviness_rate_tps))
    n = hist.shape[1]
    return fw, hist[:, [0, 1 + v.state_index["z_m"], n - 3, n - 2, n - 1, 25]], hist


def _hole(area):
    i = load_vehicle("suboff70").input_index["hole_area_m2_mid"]

    def ev(fw, u):
        u[i] = area
    return ev


def test_a_gap_in_the_plane_feedback_is_not_flooding(v):
    """Feedback lost for 20 s at 5 kn while the heave velocity changes by 0.1 m/s: the observer
    starts afresh after the gap instead of reading the change as a step of heaviness (it read
    22.8 t and tripped the detector before)."""
    obs = HeavinessObserver(load_heave_model("suboff70"), 0.5)
    for _ in range(400):
        obs.update(0.05, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(400):
        assert not obs.update(0.05, 5.0, 0.1, 0.0, 0.0, 0.0, math.nan, 0.0)
    peak = 0.0
    for _ in range(400):
        obs.update(0.05, 5.0, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)
        if obs.age_s > 10.0:                      # the firmware's settling time
            peak = max(peak, obs.heaviness_t)
    assert obs.rejected == 400 and peak < 8.0, peak


def test_heave_model_file_matches_the_vehicle(v):
    m = json.loads((DATA_DIR / "heave_model_suboff70.json").read_text())
    assert m["vehicle_sha256"] == v.sha256, "re-run python -m subeps.tools.heave_model"
    assert m["rms_residual_t"] < 1.0


@pytest.mark.parametrize("kn,z0", [(4.0, 60.0), (8.0, 150.0), (16.0, 250.0)])
def test_flooding_is_detected_early_and_the_estimate_is_the_water(v, kn, z0):
    """A 0.05 m² hole (the SOE's) is detected well within the SOE's 15 s, with the estimated
    heaviness close to the water actually in the compartment at that moment."""
    spec = load_spec()
    fw, h, _ = _fly(v, kn, z0, HOLE_T + 20.0, [(HOLE_T, _hole(spec["flooding"]["hole_area_m2"]))])
    assert fw.mode == MODE_FLOOD_RECOVERY
    t_det = fw.flood_detected_at - HOLE_T
    budget = spec["flooding"]["detection_delay_s"] + spec["flooding"]["reaction_delay_s"]
    assert 0.0 < t_det < min(10.0, budget), t_det
    # at detection the estimated heaviness is the compartment's water, within a few tonnes
    k = int(round(fw.flood_detected_at / fw.dt))
    assert h[k, 2] > fw.casualty.flood_heaviness_t
    assert abs(h[k, 3] - h[k, 2]) < 4.0, (h[k, 3], h[k, 2])


def test_heaviness_tracks_the_inflow(v):
    """At 8 kn from 150 m, 20 s after the hole the estimate is within 10 % of the water mass and
    its rate within 10 % of the inflow (the ramp model follows without lag)."""
    tr = trim_level(v, 8.0, 150.0)
    x, u = tr.x.copy(), tr.u.copy()
    obs = HeavinessObserver(load_heave_model("suboff70"), 0.5)
    si, iu = v.state_index, v.input_index
    rho = v.values["environment"]["rho_kgpm3"]
    s, fb = np.zeros(10), np.zeros(3)
    sensors = SensorModel(v, seed=5)
    prev = 0.0
    for k in range(int(40.0 / 0.05)):
        if k * 0.05 >= HOLE_T:
            u[iu["hole_area_m2_mid"]] = 0.05
        harness.noisy_vectors(sensors.measure(k * 0.05, x), x, v, s, fb)
        obs.update(0.05, s[8], s[1], s[2], s[4], s[3], fb[0], fb[1])
        prev = x[si["flood_water_m3_mid"]]
        v.step_inplace(x, u, 0.05, 1)
    water_t = x[si["flood_water_m3_mid"]] * rho / 1e3
    inflow_tps = (x[si["flood_water_m3_mid"]] - prev) / 0.05 * rho / 1e3
    assert water_t > 20.0
    assert obs.heaviness_t == pytest.approx(water_t, rel=0.1)
    assert obs.heaviness_rate_tps == pytest.approx(inflow_tps, rel=0.1)


@pytest.mark.parametrize("kn,seed", [(4.0, 1), (12.0, 2), (18.0, 3)])
def test_hard_manoeuvres_with_noise_are_not_flooding(v, kn, seed):
    """Dive 120 m, slow and rise 160 m, then turn at full speed: no detection, and the
    estimated heaviness stays well below the threshold."""
    events = [(5.0, lambda fw, u: fw.set_orders(depth_m=220.0)),
              (120.0, lambda fw, u: fw.set_orders(depth_m=60.0, speed_kn=0.6 * kn)),
              (250.0, lambda fw, u: fw.set_orders(heading_deg=120.0, speed_kn=kn))]
    fw, h, _ = _fly(v, kn, 100.0, 380.0, events, seed=seed)
    peak = h[:, 3].max()
    assert fw.mode == MODE_NORMAL and math.isnan(fw.flood_detected_at)
    assert peak < 0.75 * fw.casualty.flood_heaviness_t, peak


def test_a_feedback_bias_is_an_offset_not_flooding(v):
    """A +3° (dive) bias on the sail-plane feedback at 16 kn makes the model expect more down
    force than the planes give, read as a steady offset (lighter by a few tonnes) that does not
    grow: not flooding. (A pitch-sensor bias would not show: the depth rate is built from
    the frame's velocities with the same attitude, so it cancels in w.)"""
    bias = SensorFault("sail_plane_rad", "bias", 30.0, value=math.radians(3.0))
    fw, h, _ = _fly(v, 16.0, 100.0, 200.0, faults=[bias])
    assert fw.mode == MODE_NORMAL
    assert abs(fw.heaviness.heaviness_rate_tps) < 0.1
    before, after = h[(h[:, 0] > 20) & (h[:, 0] < 30), 3], h[h[:, 0] > 150, 3]
    assert after.mean() - before.mean() < -1.0, (before.mean(), after.mean())


def test_firmware_emergency_rise_is_the_procedure_the_soe_assumes(v):
    """The firmware's recovery data (casualty_suboff70.toml) is the SOE spec's emergency rise."""
    from subeps.firmware_py.firmware import load_casualty_config
    from subeps.sim.casualty import PitchHold
    from subeps.tools.soe.spec import resolve

    spec = load_spec()
    fl, cc = spec["flooding"], load_casualty_config("suboff70")
    sc = resolve(spec, v).scenarios["flooding_mid"]   # one emergency rise for every compartment
    b, hold = sc.blow_control, sc.pitch_hold
    assert b is not None and hold is not None
    assert (b.bow, b.stern) == (("fwd",), ("aft",))       # COMMAND_FIELDS blow/vent_fwd, _aft
    assert set(hold.planes) == {"stern_plane", "sail_plane"}
    pairs = [(cc.rise_pitch_hold_rad, hold.pitch_rad), (cc.rise_hold_k_theta, hold.k_theta),
             (cc.rise_hold_k_q, hold.k_q), (cc.rise_bow_blow_below_rad, b.bow_shut_rad),
             (cc.rise_stern_blow_above_rad, b.stern_open_rad),
             (cc.rise_stern_vent_below_rad, b.stern_vent_rad),
             (cc.rise_bow_vent_above_rad, b.bow_vent_rad), (cc.rise_valve_lead_s, b.lead_s),
             (cc.crew_period_s, sc.block_s), (cc.rpm_max, sc.recovery["rpm_cmd"]),
             (cc.rise_stern_max_rad, v.values["stern_plane"]["max_rad"]),
             (cc.rise_sail_max_rad, v.values["sail_plane"]["max_rad"])]
    for fw_value, soe_value in pairs:
        assert fw_value == pytest.approx(soe_value, abs=1e-4)
    assert fl["hole_area_m2"] == 0.05 and PitchHold.__dataclass_fields__["k_q"].default == 10.0


def test_flooding_recovery_from_the_old_counter_example(v):
    """6 kn from 200 m, where blowing everything pitched the bow down to -40° and the boat sank:
    the firmware detects, runs the SOE's emergency rise and surfaces within the pitch band."""
    fw, h, hist = _fly(v, 6.0, 200.0, 300.0, [(HOLE_T, _hole(0.05))])
    assert fw.mode == MODE_FLOOD_RECOVERY
    z = h[:, 1]
    assert z.max() < 300.0 and z.min() < 15.0
    pitch = np.degrees(hist[:, 1 + v.state_index["theta_rad"]])
    assert pitch.max() < 36.0 and pitch.min() > -10.0, (pitch.max(), pitch.min())
    rec = hist[hist[:, 25] == MODE_FLOOD_RECOVERY]
    blow_fwd, blow_aft, vent_aft = rec[:, 21], rec[:, 22], rec[:, 24]
    assert blow_fwd[0] == 1.0 and blow_aft[0] == 0.0 and vent_aft[0] == 1.0   # bow up first
    assert blow_aft.max() == 1.0                        # the stern blows once the bow is up


def test_flooding_recovery_brings_the_boat_up(v):
    """Detected at 6 kn, 150 m: the emergency rise the SOE assumes takes the boat to the
    surface with the hole still open."""
    fw, h, _ = _fly(v, 6.0, 150.0, 240.0, [(HOLE_T, _hole(0.05))])
    assert fw.mode == MODE_FLOOD_RECOVERY
    z = h[:, 1]
    assert z.max() < 150.0 + 40.0
    assert z.min() < 15.0
