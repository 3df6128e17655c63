"""Casualties: each one detected and told apart from the others, answered with its own
recovery, which ends; no alarm after hard manoeuvres. Flown through the one runner with noisy
sensors; the firmware sees no true velocity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from harness import after, fly

from subeps.firmware_py import detectors
from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.heave import TERM
from subeps.firmware_py.signals import KNOT_MPS, Casualty, Mode


def detection(rec, t_fault: float) -> tuple[str, float]:
    """(the casualty the firmware settles on, delay of its first alarm after the fault)."""
    ev = [e for e in rec.events if "casualty" in e and e["casualty"] != "NONE"]
    if not ev:
        return "NONE", math.inf
    return ev[-1]["casualty"], ev[0]["t_s"] - t_fault


@pytest.mark.parametrize("kind,angle,expect", [
    ("stern_plane_jam", 25.0, "STERN_JAM_DIVE"), ("stern_plane_jam", -25.0, "STERN_JAM_RISE"),
    ("sail_plane_jam", 25.0, "SAIL_JAM_DIVE"), ("sail_plane_jam", -25.0, "SAIL_JAM_RISE"),
    ("rudder_jam", 25.0, "RUDDER_JAM")])
def test_each_jam_is_detected_as_itself_within_the_recovery_delay_the_soe_assumes(
        kind, angle, expect):
    """Detected within the SOE's 2 s detection delay and named by its direction once the plane
    has stopped (the SOE assumes the recovery 5 s after the jam). A jam to rise is a jam, not
    flooding (its climb is no heaviness)."""
    rec = fly(speed_kn=12, depth_m=120, duration_s=60.0, seed=3,
              faults=[{"t_s": 20.0, "kind": kind, "angle_deg": angle}])
    name, delay = detection(rec, 20.0)
    assert name == expect and delay <= 2.0                # within the detection delay itself
    assert not any(e.get("casualty") == "FLOODING" for e in rec.events)


def test_a_jam_to_dive_recovery_ends_with_the_shaft_stopped_and_waits_for_the_operator():
    rec = fly(speed_kn=12, depth_m=100, duration_s=240.0, seed=4,
              faults=[{"t_s": 20.0, "kind": "stern_plane_jam", "angle_deg": 25.0}])
    log, truth = rec.log, rec.truth
    modes = [e["mode"] for e in rec.events if "mode" in e]
    assert modes == ["RECOVERY", "HOLD"]
    hold = log["mode"] == Mode.HOLD
    assert hold[-1] and np.all(log["rpm_cmd"][hold] == 0.0)        # the shaft is stopped
    assert abs(truth["u_mps"][-1]) < 1.0 * KNOT_MPS                 # no endless sternway
    assert truth["z_m"].max() < 130.0                               # the SOE's promise here
    crash = log["mode"] == Mode.RECOVERY
    assert log["rpm_cmd"][crash].min() < -150.0                     # a real crash stop


def test_acknowledgement_hands_back_with_the_jammed_plane_left_out():
    fw = Firmware("suboff70", 20, eps=False)
    ok, text = fw.acknowledge(1.0)
    assert not ok and "nothing to acknowledge" in text               # only a held boat
    rec = fly(speed_kn=10, depth_m=100, duration_s=300.0, seed=5,
              faults=[{"t_s": 10.0, "kind": "stern_plane_jam", "angle_deg": 20.0}],
              orders=[{"t_s": 200.0, "acknowledge": True}])
    acks = [e for e in rec.events if "acknowledge" in e]
    assert acks and acks[0]["accepted"]
    log = rec.log
    back = after(rec, 200.0 + 0.1)
    assert np.all(log["mode"][back] == Mode.NORMAL)
    assert np.all(log["stern_plane_cmd_rad"][back] == 0.0)          # the stern planes stay out
    assert rec.counters["surfaces_in_use"]["stern_plane"] is False
    assert rec.counters["acknowledgements"] == 1


@pytest.mark.parametrize("compartment", ["fwd", "mid", "aft"])
def test_flooding_of_any_compartment_is_detected_within_the_soe_delay(compartment):
    """The SOE's 0.05 m² hole at 200 m: flooding, not a jam, within 5 s + 10 s."""
    rec = fly(speed_kn=6, depth_m=200, duration_s=60.0, seed=6,
              faults=[{"t_s": 20.0, "kind": "flooding", "compartment": compartment,
                       "hole_area_m2": 0.05}])
    name, delay = detection(rec, 20.0)
    assert name == "FLOODING" and delay <= 15.0


@pytest.mark.parametrize("kn", [8.0, 12.0, 16.0])
@pytest.mark.parametrize("pitch", [-30.0, 30.0])
def test_steep_manoeuvres_and_their_pull_outs_raise_no_alarm(kn, pitch):
    """A ±30° pitch order held, then a depth order: the pull-out once read as tens of tonnes
    of heaviness and started an emergency blow from 200+ m."""
    start = 120.0 if pitch < 0 else 260.0
    rec = fly(speed_kn=kn, depth_m=start, duration_s=200.0, seed=7,
              orders=[{"t_s": 5.0, "pitch_deg": pitch},
                      {"t_s": 35.0, "depth_m": start + (40.0 if pitch < 0 else -40.0)}])
    assert not [e for e in rec.events if "casualty" in e]
    assert np.abs(rec.log["heaviness_t"][after(rec, 20.0)]).max() < 8.0


@pytest.mark.parametrize("fault", [
    {"kind": "link_loss"},
    {"kind": "sensor_dropout", "channel": "rudder_rad"},
    {"kind": "sensor_dropout", "channel": "stern_plane_rad"}])
def test_a_surface_not_seen_for_a_moment_is_not_a_jam(fault):
    """For 0.45 s (under the 0.5 s stale timeout) the firmware has only the held feedback of a
    surface its commands move (a turn and a depth change ordered as it starts): a held
    value is no measurement, so no jam (a 0.56 s link loss was a rudder jam in campaign seed 6
    run 7769)."""
    times = (20.0, 30.0, 40.0)
    rec = fly(speed_kn=8.0, depth_m=50, duration_s=60.0, seed=6,
              orders=[{"t_s": t, "heading_deg": h, "depth_m": d}
                      for t, h, d in zip(times, (60.0, -60.0, 60.0), (56.0, 50.0, 56.0),
                                         strict=True)],
              faults=[{"t_s": t, "duration_s": 0.45, **fault} for t in times])
    assert np.abs(rec.log["rudder_cmd_rad"][after(rec, 20.0)]).max() > 0.4   # full rudder
    assert [e for e in rec.events if e.get("casualty", "NONE") != "NONE"] == []


def test_a_casualty_recovery_overrides_the_stale_sensor_safe_state():
    """Sensors lost during a recovery: the procedure keeps the actuators (last good values)."""
    rec = fly(speed_kn=12, depth_m=100, duration_s=60.0, seed=8,
              faults=[{"t_s": 10.0, "kind": "stern_plane_jam", "angle_deg": 25.0},
                      {"t_s": 20.0, "kind": "link_loss", "duration_s": 3.0}])
    lost = (rec.truth["t_s"] > 21.0) & (rec.truth["t_s"] < 23.0)
    assert np.all(rec.log["mode"][lost] == Mode.RECOVERY)
    assert np.all(rec.log["rpm_cmd"][lost] < 0.0)                   # still backing
    assert rec.log["casualty"][-1] == Casualty.STERN_JAM_DIVE
    assert np.all(rec.log[lost]["sail_plane_cmd_rad"] < 0.0)        # sail planes still rise


@pytest.mark.parametrize("frozen", [True, False])
def test_a_plane_frozen_near_its_command_is_a_jam_and_a_working_one_is_not(frozen):
    """The commanded angle swings ±6.5° about 15° for 3 s (a depth loop working): the servo
    model, lagging and rate-limited, departs from a plane frozen at 15° by about the 3°
    threshold, not for ``persist_s``, yet the plane is stuck — the frozen rule finds it once
    the servo model has moved 4° while the feedback stayed within 1°. The same commands on a
    servo that follows its model (0.1° noise) are no jam."""
    p = Firmware("suboff70").p["stern_jam"]
    s = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(s, math.radians(15.0))
    rng = np.random.default_rng(4)
    model = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(model, math.radians(15.0))
    found_at = math.inf
    for k in range(400):
        t = k * 0.05
        cmd = math.radians(15.0 + (6.5 if 2.0 <= t < 5.0 else 0.0) * math.sin(0.8 * t))
        detectors.jam_update(model, p, 0.05, cmd, 0.0, False)     # a working servo's angle
        fb = (math.radians(15.0) if frozen else model["model_rad"]) + rng.normal(0, 0.0017)
        if detectors.jam_update(s, p, 0.05, cmd, fb, True) and found_at == math.inf:
            found_at = t
    if frozen:
        assert found_at < 5.0 and s["timer_s"] < p["persist_s"]  # not by the persistence rule
    else:
        assert found_at == math.inf


@pytest.mark.parametrize("held_back", [False, True])
def test_a_plane_feedback_bias_is_an_offset_and_a_jam_near_the_command_is_found(held_back):
    """A working servo on a swinging command, its feedback biased by +2.8° at 5 s (the campaign's
    biases reach 2.9°; with ``held_back`` the validator holds the step back for a tick) and the
    bias gone at 25 s: both steps are carried into the offset, and nothing is a jam, although
    the threshold (2.2°) lies under the bias. Then the plane jams at 15° with the command held
    2.5° from it: found within 2 s (a 3° threshold never found it)."""
    p = Firmware("suboff70").p["stern_jam"]
    s = detectors.JAM_STATE.new()[0]
    servo = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(s, 0.0)
    detectors.jam_reset(servo, 0.0)
    rng = np.random.default_rng(7)
    bias = math.radians(2.8)
    for k in range(800):
        t = k * 0.05
        cmd = math.radians(10.0 * math.sin(0.3 * t))
        detectors.jam_update(servo, p, 0.05, cmd, 0.0, False)
        fb = servo["model_rad"] + (bias if 5.0 <= t < 25.0 else 0.0) + rng.normal(0, 0.002)
        ok = not (held_back and (k == 100 or k == 500))
        assert not detectors.jam_update(s, p, 0.05, cmd, fb, ok)
        if k == 300:
            assert s["offset_rad"] == pytest.approx(bias, abs=0.008)   # two ticks' noise
    assert s["steps"] == 2 and abs(s["offset_rad"]) < 0.008
    jam, cmd = math.radians(15.0), math.radians(12.5)
    found_at = math.inf
    for k in range(200):
        if detectors.jam_update(s, p, 0.05, cmd, jam + rng.normal(0, 0.002), True):
            found_at = min(found_at, k * 0.05)
    assert found_at < 2.0


@pytest.mark.parametrize("case", ["runaway_ahead", "working", "short_of_model"])
def test_a_plane_deflected_beyond_its_servo_model_is_a_jam_sooner_than_one_short_of_it(case):
    """``runaway_ahead``: the command ramps the plane bow-down at 2.4°/s, as a depth loop does;
    at 1 s the plane runs away at the servo's 7°/s and jams at 11.4°, which the command reaches
    2 s later — the feedback leads its model by more than the 2.2° threshold for only about 1 s,
    under ``persist_s`` (campaign seed 36 run 4356), yet no working servo deflects beyond its
    model: found within the SOE's 4 s. ``working``: the same commands on a servo that follows
    its model (0.1° noise). ``short_of_model``: a slow servo (5.5°/s against 7°/s) on a step from
    10° to 25° falls short of its model by more than the threshold for longer than
    ``lead_persist_s`` but not ``persist_s``: deflected less than commanded, it is not a jam."""
    p = Firmware("suboff70").p["stern_jam"]
    assert p["lead_persist_s"] < p["persist_s"]
    rng = np.random.default_rng(11)
    s = detectors.JAM_STATE.new()[0]
    servo = detectors.JAM_STATE.new()[0]
    start = math.radians(10.0 if case == "short_of_model" else 4.0)
    detectors.jam_reset(s, start)
    detectors.jam_reset(servo, start)
    jam, plane, longest = math.radians(11.4), start, 0.0
    found_at = math.inf
    for k in range(300):
        t = k * 0.05
        if case == "short_of_model":
            cmd = math.radians(25.0)
            plane = min(plane + math.radians(5.5) * 0.05, cmd)
        else:
            cmd = min(start + math.radians(2.4) * t, jam)
        detectors.jam_update(servo, p, 0.05, cmd, 0.0, False)
        if case == "runaway_ahead":
            plane = min(plane + math.radians(7.0) * 0.05, jam) if t >= 1.0 else servo["model_rad"]
        elif case == "working":
            plane = servo["model_rad"]
        if detectors.jam_update(s, p, 0.05, cmd, plane + rng.normal(0, 0.002), True):
            found_at = min(found_at, t)
        longest = max(longest, s["timer_s"])
    if case == "runaway_ahead":
        assert found_at < 1.0 + 4.0 and longest < p["persist_s"]
    else:
        assert found_at == math.inf
    if case == "short_of_model":
        assert p["lead_persist_s"] < longest < p["persist_s"]


def test_a_lasting_disagreement_inside_the_casualty_angle_stops_suspending_the_flood_rule():
    """A rudder whose feedback reads 2.5° off its servo model (a bias the model's restart after
    a link loss took in, campaign seed 38 run 8581) with the command at 1°: the surface
    disagrees for the flood rule once the leaky timer holds ``disagree_min_s`` and, no jam being
    found inside 10°, no longer once it holds ``disagree_max_s``: a flood behind it is judged."""
    fw = Firmware("suboff70")
    p, pf = fw.p["rudder_jam"], fw.p["flood"]
    s = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(s, math.radians(1.0))
    rng = np.random.default_rng(5)
    seen = {}
    for k in range(200):
        fb = math.radians(1.0 + 2.5) + rng.normal(0, 0.002)
        assert not detectors.jam_update(s, p, 0.05, math.radians(1.0), fb, True)
        seen[round(k * 0.05, 2)] = detectors.jam_disagrees(s, pf["disagree_min_s"],
                                                           pf["disagree_max_s"])
    assert pf["disagree_min_s"] < 1.0 < pf["disagree_max_s"] < 9.0
    assert seen[1.0] and not seen[9.0]


@pytest.mark.parametrize("runaway", [True, False])
def test_a_runaway_under_way_when_its_feedback_is_lost_is_still_found(runaway):
    """The stern planes run away at 7°/s from −3° against a command held at −3° (campaign seed
    36 run 4557), and their feedback drops out 0.3 s after the disagreement passed the fast
    threshold (6°): the blind ticks do not undo the runaway, so it is found 0.5 s after it
    passed 6°, not once the feedback is back 3.7 s later. Without a runaway (a working plane
    whose feedback drops out) nothing is found in the gap."""
    p = Firmware("suboff70").p["stern_jam"]
    s = detectors.JAM_STATE.new()[0]
    cmd = math.radians(-3.0)
    detectors.jam_reset(s, cmd)
    rng = np.random.default_rng(3)
    plane, found_at, crossed, lost = cmd, math.inf, math.inf, math.inf
    for k in range(200):
        t = k * 0.05
        if runaway and t >= 1.0:
            plane = min(plane + math.radians(7.0) * 0.05, math.radians(20.3))
        if crossed == math.inf and abs(plane - s["model_rad"]) > p["fast_threshold_rad"]:
            crossed = t
        ok = t < (crossed + 0.3 if runaway else 2.0) or t >= (lost + 3.7)
        if not ok and lost == math.inf:
            lost = t
        fb = plane + rng.normal(0, 0.002) if ok else math.nan
        if detectors.jam_update(s, p, 0.05, cmd, fb, ok) and found_at == math.inf:
            found_at = t
    if runaway:
        assert lost < found_at <= crossed + p["fast_persist_s"] + 0.051
    else:
        assert found_at == math.inf and lost == 2.0


def test_a_feedback_offset_just_under_the_threshold_beyond_the_model_is_no_jam():
    """A working plane held at 15° whose feedback reads 2.18° further out (a bias the step rule
    did not take, just under the 2.2° threshold) with the datasheet noise flickers across the
    threshold beyond its model. The lead rule needs its 0.75 s without a break, so 120 s of it
    is no jam on ten noise seeds; a leaky 0.75 s timer found one in 9 of them, after 11-102 s
    (review of 613a421)."""
    p = Firmware("suboff70").p["stern_jam"]
    for seed in range(10):
        rng = np.random.default_rng(seed)
        s = detectors.JAM_STATE.new()[0]
        detectors.jam_reset(s, math.radians(15.0))
        for _ in range(2400):
            fb = math.radians(15.0 + 2.18) + rng.normal(0, 0.002)
            assert not detectors.jam_update(s, p, 0.05, math.radians(15.0), fb, True), seed


def test_a_fast_disagreement_inside_the_casualty_angle_stops_suspending_the_flood_rule():
    """A plane stuck at 4° against a 15° command: 11° off, fast, but between the model and zero
    and inside 10°, so never a jam casualty; it suspends the flood rule only for
    ``disagree_max_s`` (it did for good: review of 613a421)."""
    fw = Firmware("suboff70")
    p, pf = fw.p["stern_jam"], fw.p["flood"]
    s = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(s, math.radians(4.0))
    seen = []
    for _ in range(400):
        assert not detectors.jam_update(s, p, 0.05, math.radians(15.0), math.radians(4.0), True)
        seen.append(detectors.jam_disagrees(s, pf["disagree_min_s"], pf["disagree_max_s"]))
    assert seen[40] and not seen[-1]


def test_a_found_jam_is_named_by_where_it_stopped_even_inside_the_casualty_angle():
    """A stern plane read with a +2° feedback bias runs away at 7°/s to 10.3° rise; the bias
    ends in the runaway and the step rule takes it with the runaway's travel, so the plane reads
    inside ``min_angle_rad`` (10°) less its offset. It is found (the fast rule) and, stopped,
    named by its sign: a jam to rise (left unnamed, its recovery kept the sail planes at zero
    and the boat broached: seed 45 run 2928). A plane that stops within ``name_angle_rad`` (5°,
    above the feedback biases) is not named: a working plane sent to zero after a false
    detection read 2.6° from its bias and was named a jam to dive (review of dc462d2)."""
    p = Firmware("suboff70").p["stern_jam"]
    for jam_deg, bias_deg, named in ((-10.3, 2.0, -1), (-4.0, 0.0, 0)):
        s = detectors.JAM_STATE.new()[0]
        detectors.jam_reset(s, 0.0)
        rng = np.random.default_rng(5)
        plane = 0.0
        for k in range(200):
            t = k * 0.05
            if t >= 2.0:
                plane = max(plane - math.radians(7.0) * 0.05, math.radians(jam_deg))
            bias = math.radians(bias_deg) if 0.5 <= t < 2.1 else 0.0
            detectors.jam_update(s, p, 0.05, 0.0, plane + bias + rng.normal(0, 0.002), True)
            if bias_deg == 0.0:
                s["detected"] = True            # as if found: only the naming is judged
        read = plane - float(s["offset_rad"])
        assert bool(s["detected"]) and abs(read) < p["min_angle_rad"]
        assert int(s["direction"]) == named and bool(s["settled"]) == (named != 0)


@pytest.mark.parametrize("case", ["lighter", "heavier_as_a_hole", "heavier_too_fast", "noise",
                                  "not_judged"])
def test_a_plane_whose_feedback_is_out_is_found_jammed_from_the_boat_s_response(case):
    """The stern-plane feedback is out (a dropout) at 9 kn with the plane commanded at −1.5°; the
    plane runs away to 17.7° dive (seed 52 run 7730), which the heaviness observer, carrying the
    blind plane at its servo model, reads as c·u²·19.2° ≈ 9.4 t lighter, with its lag. Lighter is
    no flood: a jam to dive, found in seconds. The same change heavier is what a flood does:
    no jam, unless it grows faster than any hole floods. A wander of 2 t is nothing, and so is
    any change while the observer is not judged (a second plane blind, no settled estimate)."""
    P = Firmware("suboff70").p
    p, bp = P["stern_jam"], P["blind_jam"]
    per = P["heave"]["c"][TERM.uu_stern] * 4.63 ** 2 * P["heave"]["tonnes_per_mps2"]
    s = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(s, math.radians(-1.5))
    rng = np.random.default_rng(11)
    final = {"lighter": 1.0, "heavier_as_a_hole": -1.0, "heavier_too_fast": -1.0,
             "noise": 0.0, "not_judged": 1.0}[case] * per * math.radians(19.2)
    w, found_at = 0.3, math.inf
    for k in range(200):
        t = k * 0.05
        detectors.jam_update(s, p, 0.05, math.radians(-1.5), 0.0, False)
        target = 0.3 + (final if t >= 3.0 else 0.0) + (2.0 * math.sin(0.7 * t) if case == "noise"
                                                        else 0.0)
        w += (target - w) * 0.05 / 1.5 + rng.normal(0.0, 0.05)
        if detectors.jam_blind_update(s, p, bp, 0.05, w, per, case == "heavier_too_fast" and
                                      t >= 3.0, case != "not_judged") and found_at == math.inf:
            found_at = t
    if case in ("lighter", "heavier_too_fast"):
        assert found_at - 3.0 < 3.5 and bool(s["blind_found"]) and bool(s["settled"])
        assert int(s["direction"]) == (1 if case == "lighter" else -1)
    else:
        assert found_at == math.inf and not s["detected"]


def test_the_response_rule_takes_its_reference_afresh_each_time_the_feedback_goes_blind():
    """The heaviness estimate moves by 4 t (under the 5 t threshold) while the feedback is out;
    the feedback comes back, goes out again, and the estimate moves by 4 t more. Measured from
    each blind episode's own start neither is a jam; an old reference would read 8 t."""
    P = Firmware("suboff70").p
    p, bp = P["stern_jam"], P["blind_jam"]
    per = P["heave"]["c"][TERM.uu_stern] * 4.63 ** 2 * P["heave"]["tonnes_per_mps2"]
    s = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(s, 0.0)
    w = 0.0
    for k in range(400):
        t = k * 0.05
        blind = not (8.0 <= t < 9.0)
        w = -4.0 * min(t / 4.0, 1.0) if t < 9.0 else -4.0 - 4.0 * min((t - 9.0) / 4.0, 1.0)
        detectors.jam_update(s, p, 0.05, 0.0, 0.0, not blind)
        assert not detectors.jam_blind_update(s, p, bp, 0.05, w, per, False, True)
    assert s["blind_ref_t"] == -4.0                 # taken when the feedback went out again
    for _ in range(20):                             # 1.5 t more: beyond 5 t from that start
        detectors.jam_update(s, p, 0.05, 0.0, 0.0, False)
        detectors.jam_blind_update(s, p, bp, 0.05, -9.5, per, False, True)
    assert bool(s["detected"]) and int(s["direction"]) == 1


@pytest.mark.parametrize("case", ["sail_lighter", "beyond_the_stops", "brief"])
def test_the_response_rule_names_the_sail_planes_by_their_sign_and_wants_a_plane_it_could_be(
        case):
    """Sail planes push the boat down when they dive, so a sail-plane runaway that lightens the
    boat is a jam to rise (seed 51 run 8672). A change that implies a plane far past its stops
    (8 t at 3 kn: 70°) is none a plane makes, and a change that lasts 4 ticks (under the 0.25 s
    persistence) is none either."""
    P = Firmware("suboff70").p
    plane = "stern_jam" if case == "beyond_the_stops" else "sail_jam"
    p, bp = P[plane], P["blind_jam"]
    term = TERM.uu_stern if plane == "stern_jam" else TERM.uu_sail
    u = 1.54 if case == "beyond_the_stops" else 5.6
    per = P["heave"]["c"][term] * u * u * P["heave"]["tonnes_per_mps2"]
    s = detectors.JAM_STATE.new()[0]
    detectors.jam_reset(s, 0.0)
    for k in range(100):
        w = 0.0 if k < 20 else (-8.0 if case != "brief" or k < 24 else 0.0)
        detectors.jam_update(s, p, 0.05, 0.0, 0.0, False)
        detectors.jam_blind_update(s, p, bp, 0.05, w, per, False, True)
    if case == "sail_lighter":
        assert bool(s["detected"]) and int(s["direction"]) == -1
    else:
        assert not s["detected"]
