"""Each known failure class of the firmware has a regression scenario in hil/scenarios
(``regress_*.toml``): flown in process through the one closed-loop runner, judged by the
campaign's verdict (no SOE exit, no false alarm, no missed, late or misidentified detection, no
failed recovery, no loop error), plus what the class is about. ``subeps sil --scenario FILE``
flies the same files over MAVLink or CAN."""

from __future__ import annotations

import math

import numpy as np
import pytest

from subeps.firmware_py.signals import KNOT_MPS, Casualty, Failsafe, Mode
from subeps.hil.loop import run
from subeps.hil.scenario import SCENARIO_DIR, load_scenario
from subeps.tools.campaign.envelope import load_envelope
from subeps.tools.campaign.spec import load_campaign_spec
from subeps.tools.campaign.verdict import judge

SCENARIOS = sorted(p.stem for p in SCENARIO_DIR.glob("regress_*.toml"))


@pytest.fixture(scope="module")
def flown():
    env, vspec = load_envelope("suboff70"), load_campaign_spec()["verdict"]
    out = {}
    for name in SCENARIOS:
        rec = run(load_scenario(SCENARIO_DIR / f"{name}.toml"))
        out[name] = (rec, judge(rec, env, vspec))
    return out


def casualties(rec) -> list[str]:
    return [e["casualty"] for e in rec.events if "casualty" in e]


def test_every_class_has_its_scenario():
    assert set(SCENARIOS) == {"regress_speed_cliff", "regress_pullout_not_flooding",
                              "regress_jam_rise", "regress_sail_jam", "regress_rudder_jam",
                              "regress_flooding_aft", "regress_sensor_faults",
                              "regress_recovery_ends", "regress_slow_row",
                              "regress_turn_at_deep_limit", "regress_pitch_order_trim",
                              "regress_start_past_cliff", "regress_turn_speed_bleed",
                              "regress_pitch_order_accelerating", "regress_plane_feedback_dropout",
                              "regress_pitch_dropout_in_rise", "regress_link_loss_not_flooding",
                              "regress_dvl_bias_step", "regress_bias_flicker_flood",
                              "regress_jam_in_sensor_failsafe", "regress_roll_gyro_bias_turn",
                              "regress_depth_gauge_out_in_flood",
                              "regress_attitude_out_in_flood", "regress_pitch_bias_step_flood",
                              "regress_flood_behind_link_loss",
                              "regress_dvl_bias_then_link_loss", "regress_gyro_bias_flood",
                              "regress_depth_gauge_bias", "regress_gyro_bias_depth_keeping",
                              "regress_pitch_integrator_windup", "regress_log_out_in_flood",
                              "regress_rate_gyros_out_in_flood", "regress_jam_near_command",
                              "regress_flood_timer_link_loss", "regress_dvl_sway_bias_flood",
                              "regress_jam_runaway_ahead", "regress_bias_in_link_loss_flood",
                              "regress_jam_feedback_lost_in_runaway",
                              "regress_gyro_bias_ends_in_flood",
                              "regress_roll_gyro_bias_ends_in_flood",
                              "regress_dvl_bias_in_link_loss",
                              "regress_speed_corrections_cross",
                              "regress_speed_cliff_in_dive",
                              "regress_jam_named_inside_casualty_angle",
                              "regress_flood_with_jam_alarm_in_rise",
                              "regress_jam_behind_stuck_feedback",
                              "regress_sail_jam_behind_feedback_dropout",
                              "regress_jam_rise_behind_feedback_dropout",
                              "regress_restart_inside_plane_dropout",
                              "regress_flood_with_plane_feedback_out"}


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_campaign_verdict_is_clean(flown, name):
    rec, v = flown[name]
    assert not rec.plant_stats["error"], rec.plant_stats["error"]
    assert v["failures"] == [], v
    assert rec.counters["internal_errors"] == 0


def test_speed_is_held_below_the_cliff(flown):
    rec, v = flown["regress_speed_cliff"]
    kn = rec.truth["u_mps"] / KNOT_MPS
    assert kn.max() < 14.5 and kn[-200:].mean() > 12.0        # held below, not far below
    assert v["exit"]["worst_soe_margin_m"] > 0.0


def test_pull_outs_are_not_flooding(flown):
    rec, _ = flown["regress_pullout_not_flooding"]
    assert casualties(rec) == [] and (rec.log["mode"] == int(Mode.NORMAL)).all()
    assert np.degrees(rec.truth["theta_rad"]).min() < -12.0   # it did pitch steeply (the
    # order is limited to -14.5°; the pull-out's old ringing took it to -15.6°)


def test_a_jam_to_rise_is_found_as_itself(flown):
    rec, v = flown["regress_jam_rise"]
    assert casualties(rec)[-1] == Casualty.STERN_JAM_RISE.name
    assert "FLOODING" not in casualties(rec)
    assert v["detection"]["detection_delay_s"] <= 4.0
    assert rec.truth["z_m"].min() > 10.0                       # no broach


@pytest.mark.parametrize("name,cas", [("regress_sail_jam", Casualty.SAIL_JAM_DIVE),
                                      ("regress_rudder_jam", Casualty.RUDDER_JAM)])
def test_other_surfaces_are_found_and_answered(flown, name, cas):
    rec, _ = flown[name]
    assert casualties(rec)[-1] == cas.name
    assert rec.counters["surfaces_in_use"][{"regress_sail_jam": "sail_plane",
                                            "regress_rudder_jam": "rudder"}[name]] is False
    assert (rec.log["mode"][-20:] != int(Mode.NORMAL)).all()   # answered, held until acked


def test_aft_flooding_is_recovered(flown):
    rec, v = flown["regress_flooding_aft"]
    assert casualties(rec) == [Casualty.FLOODING.name]
    tr = rec.truth
    assert tr["z_m"][tr["t_s"] > 40.0].min() < 10.0            # surfaced
    assert np.abs(np.degrees(tr["theta_rad"])).max() < 45.0
    assert v["recovery"]["failed"] is False


def test_sensor_faults_are_not_casualties(flown):
    rec, _ = flown["regress_sensor_faults"]
    assert casualties(rec) == [] and rec.counters["failsafe_entries"] <= 1
    hv = rec.log["heaviness_t"][rec.log["t_s"] > 20.0]
    assert hv.max() < 30.0 and abs(hv[-100:].mean()) < 6.0


def test_a_recovery_ends_and_control_returns_on_acknowledgement(flown):
    rec, _ = flown["regress_recovery_ends"]
    log, t = rec.log, rec.log["t_s"]
    assert int(Mode.HOLD) in set(log["mode"][t < 250.0])        # ended, held safe
    hold = (log["mode"] == int(Mode.HOLD)) & (t < 250.0)
    assert (log["rpm_cmd"][hold] == 0.0).all()                  # no running astern
    assert (log["mode"][t > 251.0] == int(Mode.NORMAL)).all()   # the operator has it back
    assert rec.counters["acknowledgements"] == 1
    assert rec.counters["surfaces_in_use"]["stern_plane"] is False
    assert math.isfinite(rec.counters["recovery_ended_at_s"])


def test_a_boat_off_its_row_is_sent_faster_not_below_the_reversal_speed(flown):
    """The stern planes reverse at 3.9 kn (eps_suboff70.toml speed_control_min_mps): the boat
    is kept above it, and so inside the SOE's shallow side."""
    rec, v = flown["regress_slow_row"]
    kn = rec.truth["u_mps"] / KNOT_MPS
    assert kn.min() > 4.0, kn.min()
    assert v["exit"]["worst_soe_margin_m"] > 0.0


def test_the_depth_reference_follows_a_rising_deep_limit_at_once(flown):
    """In the turn the deep limit rises with the speed lost; the reference is never deeper than
    the limit in force, and the boat stays inside the SOE."""
    rec, v = flown["regress_turn_at_deep_limit"]
    log = rec.log
    normal = log["mode"] == int(Mode.NORMAL)
    beyond = log["depth_ref_m"] - np.maximum(log["eps_depth_hi_m"], log["eps_depth_lo_m"])
    assert beyond[normal].max() < 0.01          # (the limiter may trail a falling limit a tick)
    assert np.abs(log["rudder_cmd_rad"]).max() > 0.2     # it did turn hard (the turn guard
    psi = np.unwrap(rec.truth["psi_rad"])                # keeps it off full rudder here)
    assert abs(psi[-1] - psi[0]) > np.radians(90.0)
    assert v["exit"]["worst_soe_margin_m"] > 0.0


def test_a_turn_at_the_deep_limit_is_flown_with_less_rudder(flown):
    """Near the deep limit the rudder's travel shrinks (eps.guard_rudder): the turn is still
    made, slower, and the speed it bleeds no longer outruns the depth loop."""
    rec, v = flown["regress_turn_speed_bleed"]
    log, tr = rec.log, rec.truth
    normal = log["mode"] == int(Mode.NORMAL)
    room = np.maximum(log["eps_depth_hi_m"], log["eps_depth_lo_m"]) - log["depth_est_m"]
    near = normal & (room < 2.0)
    # (the logged limit is the limiter's command, within a few m of the guard's limit)
    assert near.any() and np.abs(log["rudder_cmd_rad"][near]).max() < np.radians(16.0)
    psi = np.unwrap(tr["psi_rad"])
    assert abs(psi[-1] - psi[0]) > np.radians(90.0)                  # it turned
    assert v["exit"]["worst_soe_margin_m"] > 2.0


def test_a_pitch_order_does_not_become_depth_trim(flown):
    """Under the −10.9° pitch order the depth loop's integrator keeps its trim; when the depth
    order takes over the boat is not carried into the deep limit."""
    rec, v = flown["regress_pitch_order_trim"]
    log = rec.log
    t = log["t_s"]
    assert np.degrees(log["pitch_cmd_rad"][(t > 60.0) & (t < 85.0)]).max() < -5.0  # held
    assert v["exit"]["worst_soe_margin_m"] > 0.0


def test_a_boat_past_the_cliff_is_slowed_not_climbed(flown):
    """14.5 kn at 82 m: the speed channel brings it under the 14 kn row within the boundary
    lead, so the depth limit holds the boat where it is (no climb, no pull-out alarm)."""
    rec, v = flown["regress_start_past_cliff"]
    tr = rec.truth
    first = tr["t_s"] < 60.0
    assert np.ptp(tr["z_m"][first]) < 5.0
    assert (tr["u_mps"][tr["t_s"] > 40.0] / KNOT_MPS).max() < 14.0
    assert casualties(rec) == [] and v["failures"] == []


def test_a_held_pitch_order_is_flown_as_the_boat_speeds_up(flown):
    """From 6.5 to 10 kn under a climb order at the EPS's pitch limit the pitch stays within
    2° of the command flown (the integrator's plane scaled with the plane gain); it ran 5.6°
    over it before."""
    rec, v = flown["regress_pitch_order_accelerating"]
    t, log = rec.log["t_s"], rec.log
    held = (t > 215.0) & (t < 257.0)
    pitch = np.degrees(np.interp(t[held], rec.truth["t_s"], rec.truth["theta_rad"]))
    flown_cmd = np.degrees(log["eps_pitch_limited_rad"][held])
    kn = np.interp(t[held], rec.truth["t_s"], rec.truth["u_mps"]) / KNOT_MPS
    assert kn[0] < 8.0 and kn[-1] > 9.8                         # it did speed up
    assert np.abs(pitch - flown_cmd).max() < 2.0, np.abs(pitch - flown_cmd).max()
    assert v["exit"]["pitch_exit_s"] == 0.0


def test_a_plane_feedback_dropout_is_not_flooding(flown):
    """The stern-plane feedback out for 8.4 s at 17 kn while the planes move: no alarm, and the
    heaviness estimate stays under the detector's threshold through the dropout (it read 9 t
    with the held feedback)."""
    rec, _ = flown["regress_plane_feedback_dropout"]
    assert casualties(rec) == [] and (rec.log["mode"] == int(Mode.NORMAL)).all()
    out = (rec.log["t_s"] > 214.9) & (rec.log["t_s"] < 226.0)
    moved = np.ptp(np.degrees(rec.truth["stern_plane_rad"][out]))
    assert moved > 4.0                                          # the plane did move meanwhile
    assert np.abs(rec.log["heaviness_t"][out]).max() < 4.0


def test_a_rise_without_its_pitch_sensor_steers_on_the_gyro(flown):
    """The pitch sensor out for 9.4 s early in an aft-flood rise: the recovery carries the pitch
    on the pitch rate and shifts the blow in time; the bow stays under 30° (it reached 54°
    on the held pitch)."""
    rec, v = flown["regress_pitch_dropout_in_rise"]
    assert v["detection"]["response"] == "FLOODING"
    out = (rec.log["t_s"] > 143.2) & (rec.log["t_s"] < 152.7)
    assert (rec.log["mode"][out] == int(Mode.RECOVERY)).all()
    assert np.degrees(rec.truth["theta_rad"][rec.truth["t_s"] > 125.0]).max() < 30.0
    assert v["recovery"]["peak_pitch_deg"] < 30.0


def test_a_short_link_loss_without_a_flood_raises_no_alarm(flown):
    """A 0.6 s link loss at 11.7 kn while the planes move: the heaviness observer restarts and
    settles, no alarm (an observer resumed with its estimate read up to 10 t and blew the
    tanks: seed 18 run 2101)."""
    rec, _ = flown["regress_link_loss_not_flooding"]
    assert (rec.log["mode"] == int(Mode.FAILSAFE)).any()         # the link loss did happen
    assert casualties(rec) == []
    assert not (rec.log["mode"] == int(Mode.RECOVERY)).any()


def test_a_dvl_bias_step_is_neither_weight_nor_depth_rate(flown):
    """A DVL heave bias of +0.31 m/s at once at 3.75 kn (and gone 56 s later): no alarm, the
    heaviness estimate under 4 t and the depth rate within 5 cm/s of the truth through both
    steps (the observer read 11 t and blew the tanks: seed 22 run 286)."""
    rec, _ = flown["regress_dvl_bias_step"]
    assert casualties(rec) == [] and (rec.log["mode"] == int(Mode.NORMAL)).all()
    t = rec.truth
    zd_true = (-t["u_mps"] * np.sin(t["theta_rad"])
               + t["v_mps"] * np.cos(t["theta_rad"]) * np.sin(t["phi_rad"])
               + t["w_mps"] * np.cos(t["theta_rad"]) * np.cos(t["phi_rad"]))
    biased = (rec.log["t_s"] > 89.0) & (rec.log["t_s"] < 170.0)
    assert np.abs(rec.log["heaviness_t"][biased]).max() < 4.0
    assert np.abs(rec.log["depth_rate_est_mps"] - zd_true)[biased].max() < 0.05


def test_a_feedback_bias_at_the_jam_threshold_does_not_hold_off_a_flood(flown):
    """A sail-plane feedback bias of -2.85° (at the old 3° jam threshold, over today's 2.2°)
    while a 0.043 m² flood comes in: the bias step is carried into the feedback's offset, so
    the sail planes never disagree with their model, and the flood is found as flooding within
    its allowed delay, while the bias is still on (flickering across the threshold it had held
    the rule off: found 65 s late, when the bias ended, seed 24 run 183)."""
    rec, v = flown["regress_bias_flicker_flood"]
    d = v["detection"]
    assert d["response"] == "FLOODING" and not d["late"]
    assert d["delay_from_onset_s"] < d["allowed_delay_s"]
    before = (rec.log["t_s"] > 159.4) & (rec.log["t_s"] < 158.63 + d["delay_from_onset_s"])
    disagree = (rec.log["failsafe"][before] & int(Failsafe.ACTUATOR_DISAGREE)) != 0
    assert before.sum() > 100 and not disagree.any()


def test_a_jam_in_the_stale_sensor_safe_state_is_answered_there(flown):
    """The stern planes jam to dive while the roll gyro is out (the stale-sensor safe state):
    the jam is found within 2 s of its onset and its crash stop runs while the gyro is still
    out (it was found 5.8 s late, once the gyro was back: seed 23 run 1991)."""
    rec, v = flown["regress_jam_in_sensor_failsafe"]
    d = v["detection"]
    assert d["response"] in ("STERN_JAM", "STERN_JAM_DIVE") and d["delay_from_onset_s"] < 2.0
    stale = (rec.log["failsafe"] & int(Failsafe.SENSOR_STALE)) != 0
    rescue = rec.log["mode"] == int(Mode.RECOVERY)
    assert (stale & rescue).any() and rec.log["t_s"][stale & rescue][0] < 151.2
    assert (rec.log["rpm_cmd"][stale & rescue] < 0.0).any()        # full astern in the gap


def test_a_roll_gyro_bias_in_a_turn_is_not_weight(flown):
    """A roll-gyro bias of -0.0082 rad/s for 20 s in a turn at 12.7 kn: no alarm (the flood
    rule waits while the roll gyro and the INS roll disagree; the heaviness read 8 t, and the
    firmware before blew the tanks: seed 24 run 5411), and once the bias is out of the
    estimate the heaviness is back under 4 t."""
    rec, _ = flown["regress_roll_gyro_bias_turn"]
    assert casualties(rec) == [] and (rec.log["mode"] == int(Mode.NORMAL)).all()
    t = rec.log["t_s"]
    assert np.abs(np.degrees(rec.truth["r_radps"][t > 42.7])).max() > 2.0     # turning
    assert np.abs(rec.log["heaviness_t"][t > 42.7]).max() < 10.0
    assert np.abs(rec.log["heaviness_t"][t > 75.0]).max() < 4.0


@pytest.mark.parametrize("name,gap", [("regress_depth_gauge_out_in_flood", (54.6, 61.4)),
                                      ("regress_attitude_out_in_flood", (78.1, 81.7)),
                                      ("regress_log_out_in_flood", (185.4, 189.5))])
def test_a_flood_behind_a_sensor_gap_is_found_in_time(flown, name, gap):
    """A hole, and just after it the depth gauge (or the INS attitude, or the log) out for
    seconds: the stale-sensor safe state flies the boat, and the navigation and the heaviness
    observer go on through it (depth on the INS/DVL, attitude on the gyros, speed on the log's
    last value), so the flood is found within its allowed delay (a cold restart after the gap
    found it 4.7, 2 and 6 s late: seed 23 run 773, seed 24 run 7500, seed 28 run 6405)."""
    rec, v = flown[name]
    d = v["detection"]
    assert d["response"] == "FLOODING" and d["delay_from_onset_s"] < d["allowed_delay_s"]
    t = rec.log["t_s"]
    in_gap = (t > gap[0]) & (t < gap[1])
    assert ((rec.log["failsafe"][in_gap] & int(Failsafe.SENSOR_STALE)) != 0).all()
    assert np.ptp(rec.log["heaviness_t"][in_gap]) > 1.0          # the observer ran in the gap


def test_an_ins_pitch_step_is_an_offset_not_gyro_bias(flown):
    """An INS pitch bias of -2.46° sets in at once 13 s before a 0.044 m² hole: the step is
    carried over as an offset (the gyro does not show it), the gyro-bias filter stays
    consistent, and the flood is found within its allowed delay (it waited for the filter and
    was 4.8 s late: seed 24 run 5175)."""
    rec, v = flown["regress_pitch_bias_step_flood"]
    d = v["detection"]
    assert d["response"] == "FLOODING" and d["delay_from_onset_s"] < d["allowed_delay_s"]
    before = (rec.log["t_s"] > 65.0) & (rec.log["t_s"] < 78.6)
    assert not (rec.log["mode"][before] != int(Mode.NORMAL)).any()
    assert np.abs(rec.log["heaviness_t"][before]).max() < 4.0


@pytest.mark.parametrize("name, onset_s, bound_s",
                         [("regress_flood_behind_link_loss", 179.94, 10.0),
                          ("regress_flood_timer_link_loss", 128.21, 5.0)])
def test_a_flood_behind_a_short_link_loss_is_found_in_time(flown, name, onset_s, bound_s):
    """A hole, and seconds later a link loss of 1.35-1.5 s: the heaviness observer resumes warm
    after the gap, so the flood is found within its allowed delay and before a cold restart's
    10 s settle could have ended (it was 1.4 s late: seed 24 run 9549); and where the flood
    rule had begun to count when the gap came, the held frames at its start make the observer
    coast, which holds the rule's timer but does not suspend it, so the flood is found before a
    5 s suspension after the gap could have ended (it was 1.5 s late: seed 29 run 6571)."""
    rec, v = flown[name]
    d = v["detection"]
    assert d["response"] == "FLOODING" and d["delay_from_onset_s"] < d["allowed_delay_s"]
    gap_end = rec.log["t_s"][rec.log["mode"] == int(Mode.FAILSAFE)].max()
    assert onset_s + d["delay_from_onset_s"] < gap_end + bound_s


def test_a_dvl_bias_before_a_link_loss_is_kept_as_a_bias(flown):
    """A 0.3 m/s DVL bias, its first sample held back by the validator, then a 1.1 s link loss:
    no alarm, and the heaviness estimate stays under the detector's 6 t after the gap
    (restarted cold, the observer took the biased w for the hull's and read 10 t: seed 25 run
    2313)."""
    rec, _ = flown["regress_dvl_bias_then_link_loss"]
    assert (rec.log["mode"] == int(Mode.FAILSAFE)).any() and casualties(rec) == []
    after_gap = rec.log["t_s"] > 194.6
    assert np.abs(rec.log["heaviness_t"][after_gap & (rec.log["t_s"] < 213.6)]).max() < 6.0


def test_a_gyro_bias_before_a_flood_does_not_hold_it_off(flown):
    """A pitch-gyro bias of -0.0079 rad/s 18 s before a 0.043 m² hole: the gyro-bias filter
    takes it out in seconds, so the flood rule is not held for long and the flood is found
    within its allowed delay (the slow filter held it 30 s: 16.6 s late, seed 26 run 5904)."""
    _, v = flown["regress_gyro_bias_flood"]
    d = v["detection"]
    assert d["response"] == "FLOODING" and d["delay_from_onset_s"] < d["allowed_delay_s"]


@pytest.mark.parametrize("name", ["regress_gyro_bias_ends_in_flood",
                                  "regress_roll_gyro_bias_ends_in_flood"])
def test_a_gyro_bias_ending_in_a_flood_does_not_hold_it_off(flown, name):
    """A pitch-gyro (+0.006 rad/s) or roll-gyro (-0.0086 rad/s) bias, taken out, ends 4.5 s or
    3.7 s after a hole opens: the gyro and the INS attitude disagree while the filter follows,
    and the heaviness observer takes the INS-derived rates meanwhile, so the flood rule does not
    wait for the filter and the flood is found in its allowed delay (it waited: 2.1 s late,
    seed 42 run 5868; 8.4 s late, seed 43 run 3970)."""
    rec, v = flown[name]
    d = v["detection"]
    assert d["response"] == "FLOODING" and d["delay_from_onset_s"] < d["allowed_delay_s"]
    assert casualties(rec) == [Casualty.FLOODING.name]


def test_a_dvl_bias_set_in_during_a_link_loss_is_a_bias_not_weight(flown):
    """A +0.42 m/s INS/DVL heave bias begins 0.1 s before a 2.2 s link loss ends: the
    navigation learns it from the depth gauge after the restart (its depth rate within 0.1 m/s
    of the truth from 3 s after the gap) and the heaviness observer, settling afresh, follows
    the navigation's bias: no casualty, and under 4 t of heaviness after the gap (it read 10 t
    and blew the tanks: seed 38 run 1524)."""
    rec, v = flown["regress_dvl_bias_in_link_loss"]
    assert casualties(rec) == [] and v["false_alarm"]["count"] == 0
    t, tr = rec.log["t_s"], rec.truth
    assert np.abs(rec.log["heaviness_t"][t > 17.2]).max() < 4.0
    depth_rate = np.gradient(tr["z_m"], tr["t_s"])
    assert np.abs(rec.log["depth_rate_est_mps"] - depth_rate)[t > 20.2].max() < 0.1


def test_where_the_speed_band_is_one_row_the_speed_stays_on_its_safe_side(flown):
    """At 212.8 m only the table's 14 kn row is safe less the margins; its lower limit's
    correction crossed the upper one, and the order went to 14.1 kn, past the cliff above the
    row (the 14.5 kn row's deep boundary is 209 m): 0.2 m outside for 1.75 s (seed 43 run
    9603). The upper limit holds: the boat stays under 14 kn and inside."""
    rec, v = flown["regress_speed_corrections_cross"]
    assert v["failures"] == [] and v["exit"]["worst_soe_margin_m"] > 0.0
    assert rec.truth["u_mps"].max() < 14.0 * KNOT_MPS
    assert rec.log["eps_speed_limited_mps"].max() <= rec.log["eps_speed_hi_mps"].max() + 1e-9


def test_a_boat_diving_past_the_speed_cliff_is_slowed_before_it_gets_there(flown):
    """Out of a turn that slowed it to 13.4 kn under a 16.5 kn order, the boat dives from 35 m
    for 96 m and accelerates: the 15 kn row's deep boundary is 46.4 m (its limit 40.4 m). It
    reached 15.0 kn at 48.5 m, 2.2 m outside (seed 46 run 7575). The speed is off before the
    boat is there: under 14 kn at every depth past 40 m, inside, and it does go on down."""
    rec, v = flown["regress_speed_cliff_in_dive"]
    assert v["failures"] == [] and v["exit"]["worst_soe_margin_m"] > 0.0
    z, kn = rec.truth["z_m"], rec.truth["u_mps"] / KNOT_MPS
    assert kn[z > 40.0].max() < 14.0
    assert z.max() > 60.0


def test_a_found_jam_read_inside_the_casualty_angle_is_named_and_recovered(flown):
    """A 10.3° jam to rise read 9.6° less the feedback's offset (a bias that ended in the
    runaway) was found but never named: its recovery kept the sail planes at zero and the boat
    broached by 4 mm (seed 45 run 2928). Named, the sail planes hold the depth: no broach."""
    rec, v = flown["regress_jam_named_inside_casualty_angle"]
    assert casualties(rec)[-1] == Casualty.STERN_JAM_RISE.name
    assert v["recovery"]["failed"] is False
    assert rec.truth["z_m"][rec.truth["t_s"] > 87.89].min() > 11.0


def test_a_real_flood_stays_a_flood_when_a_jam_alarm_follows_in_its_rise(flown):
    """A flood found at 100 m; a stern-plane feedback offset the servo model took in at a link
    loss makes the jam detector fire 1 s into the emergency rise. Handing the boat to the jam's
    recovery then (0569db5, reverted) sank it to 394 m: the response is the flood's, to the
    surface."""
    rec, v = flown["regress_flood_with_jam_alarm_in_rise"]
    assert casualties(rec)[0] == Casualty.FLOODING.name
    assert v["detection"]["response"] == Casualty.FLOODING.name
    assert v["recovery"]["failed"] is False
    assert rec.truth["z_m"][rec.truth["t_s"] > 60.0].min() < 10.0


def test_a_depth_gauge_step_is_an_offset_and_the_boat_stays_in(flown):
    """A depth-gauge bias of -4.9 m at 17 kn with the order held at the EPS deep limit: the
    step and its end are carried into the gauge's offset, the firmware's depth stays within
    0.3 m of the truth, and the boat inside the SOE (the raw gauge took it 0.8 m past the deep
    boundary: seed 27 run 8524)."""
    rec, v = flown["regress_depth_gauge_bias"]
    assert v["failures"] == [] and v["exit"]["worst_soe_margin_m"] > 0.0
    t = rec.log["t_s"]
    assert np.abs(rec.log["depth_est_m"] - rec.truth["z_m"])[t > 5.0].max() < 0.3
    assert casualties(rec) == []


def test_the_loops_fly_the_pitch_gyro_less_its_bias(flown):
    """A pitch-gyro bias of +0.0089 rad/s at 18 kn, depth-keeping at 33 m near the SOE's deep
    boundary: the loops take the bias out (and lean on the INS pitch while the gyro disagrees),
    so the boat stays within 5 m of its order and inside the SOE until the hole opens (flown raw,
    the bias took it 8.5 m down, 0.7 m past the boundary: seed 27 run 1913)."""
    rec, v = flown["regress_gyro_bias_depth_keeping"]
    assert v["failures"] == [] and v["exit"]["worst_soe_margin_m"] > 0.0
    before_hole = rec.truth["t_s"] < 93.0
    assert rec.truth["z_m"][before_hole].max() - 33.1 < 5.0


def test_a_pitch_order_after_a_steep_dive_does_not_overshoot(flown):
    """A pitch order (limited by the EPS to 14.4°) right after a dive that had pitched 6-9° past
    its command: the pitch integrator did not wind up in the dive, so the 28° swing overshoots
    the order by under 5° (the EPS's pitch margin is 6°) and stays inside the SOE's pitch limit
    (it had wound 7° of rise plane and overshot by 6°, 0.47° past the 20° limit: seed 28 run
    4354)."""
    rec, v = flown["regress_pitch_integrator_windup"]
    assert v["failures"] == [] and v["exit"]["worst_pitch_margin_deg"] > 0.0
    after = rec.log["t_s"] > 256.0
    order = np.degrees(rec.log["eps_pitch_limited_rad"][after])
    assert np.degrees(rec.truth["theta_rad"][after]).max() - order.max() < 5.0


def test_a_flood_behind_a_rate_gyro_dropout_is_found_in_the_gap(flown):
    """A hole, and 12 s later the rate gyros out for 7 s (the safe state): the navigation takes
    the rates from the INS attitude and heading, the heaviness observer runs through the gap,
    and the flood is found in it (stopped, the observer restarted cold after the gap and was
    4.7 s late: seed 28 run 7951; resumed warm, it still waited for the gap's end, and after a
    9 s gap in which w moved past the resume bound it restarted cold: 11 s late, seed 31 run
    2217)."""
    rec, v = flown["regress_rate_gyros_out_in_flood"]
    d = v["detection"]
    assert d["response"] == "FLOODING" and d["delay_from_onset_s"] < d["allowed_delay_s"]
    t = rec.log["t_s"]
    in_gap = (t > 99.2) & (t < 105.5)
    assert ((rec.log["failsafe"][in_gap] & int(Failsafe.SENSOR_STALE)) != 0).all()
    assert 99.2 < rec.counters["detected_at_s"] < 105.5


def test_a_jam_held_near_the_command_is_found_in_time(flown):
    """The stern planes jam at 11.1° while the depth loop asks for 8-9°: with the feedback's
    steps carried as an offset the threshold sits at 2.2°, under the campaign's feedback biases,
    and the jam is found within the SOE's detection delay (at 3° the leaky timer took 8.5 s:
    seed 28 run 4594)."""
    _, v = flown["regress_jam_near_command"]
    d = v["detection"]
    assert d["response"] == "STERN_JAM_DIVE" and not d["late"]
    assert d["detection_delay_s"] < d["allowed_delay_s"]


def test_a_dvl_sway_bias_is_an_offset_not_lift(flown):
    """A 0.27 m/s bias sets in on the INS/DVL's sway velocity 13.5 s after a 0.032 m² hole: the
    step is carried into the sway offset (one step, at the bias's onset), the heaviness estimate
    goes on growing with the inflow, and the flood is found within its allowed delay (the
    heave model's v² term read the bias as 3.5 t of lift and the flood was 2.7 s late: seed 29
    run 1827)."""
    rec, v = flown["regress_dvl_sway_bias_flood"]
    d = v["detection"]
    assert d["response"] == "FLOODING" and d["delay_from_onset_s"] < d["allowed_delay_s"]
    assert rec.counters["sensor_steps"]["v"] == 1
    t, hv = rec.log["t_s"], rec.log["heaviness_t"]
    assert hv[(t > 44.0) & (t < 46.0)].mean() > hv[(t > 42.5) & (t < 43.5)].mean()


@pytest.mark.parametrize("name, fault_s, casualty", [
    ("regress_jam_behind_stuck_feedback", 70.87, Casualty.STERN_JAM_DIVE),
    ("regress_sail_jam_behind_feedback_dropout", 76.91, Casualty.SAIL_JAM_RISE),
    ("regress_jam_rise_behind_feedback_dropout", 79.95, Casualty.STERN_JAM_RISE)])
def test_a_jam_behind_its_own_lost_feedback_is_found_from_the_boat_s_response(
        flown, name, fault_s, casualty):
    """A plane jams while its own feedback is stuck or out for seconds more: found only once
    the feedback was back, 4.55-6.0 s after it was observable against 4 s allowed (seeds 52 run
    7730, 51 run 8672, 34 run 70). The heaviness observer reads the blind plane's runaway as
    unexplained heave force; lighter (no hole lightens) or heavier faster than any hole floods,
    it is the jam, found and named while the feedback is still out."""
    rec, v = flown[name]
    assert v["failures"] == [], v["failures"]
    assert v["detection"]["response"] == casualty.name
    found_s = rec.log["t_s"][(rec.log["t_s"] > fault_s) & (rec.log["casualty"] != 0)][0]
    fault = next(f for f in load_scenario(SCENARIO_DIR / f"{name}.toml").faults
                 if f.kind.startswith("sensor"))
    assert found_s < fault.t_s + fault.duration_s       # found while the feedback is out


def test_a_restart_inside_a_plane_feedback_dropout_raises_no_flooding_alarm(flown):
    """Link losses inside stern-plane feedback dropouts, in steep pitch orders and pull-outs:
    restarted at its held feedback, the blind plane's servo model jumped to where the plane had
    been seconds before and the heaviness observer read the difference as 8.9 t, a false
    flooding alarm (review of 606edb7). Restarted at its model: no casualty at all."""
    rec, v = flown["regress_restart_inside_plane_dropout"]
    assert v["failures"] == [] and v["false_alarm"]["count"] == 0
    assert np.all(rec.log["casualty"] == 0)
    assert np.abs(rec.log["heaviness_t"]).max() < 8.0     # 8.9 t at the false alarm


def test_a_flood_while_a_plane_feedback_is_out_is_answered_as_a_flood(flown):
    """A 0.05 m² hole aft at 30 m, the stern-plane feedback out across its onset: heavier at a
    hole's rate is no jam for the blind-plane rule; found and answered as flooding."""
    rec, v = flown["regress_flood_with_plane_feedback_out"]
    assert v["failures"] == []
    assert casualties(rec) == [Casualty.FLOODING.name]
