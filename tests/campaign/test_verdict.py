"""Each verdict on runs built by hand to pass it and to fail it (a verdict that cannot fail is a
defect)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from campaign_records import FLOOD, JAM, make_record, step

from subeps.firmware_py.signals import Casualty, Mode
from subeps.hil.scenario import Fault, Order
from subeps.sim.models.submarine import servo_rate
from subeps.tools.campaign.verdict import judge, mode_names, response_kind, response_name


def test_mode_and_casualty_names_come_from_the_firmware_vocabulary() -> None:
    names = mode_names()
    assert names[Mode.NORMAL] == "NORMAL" and names[Mode.FAILSAFE] == "FAILSAFE"
    assert response_name(Mode.RECOVERY, Casualty.STERN_JAM_RISE) == "STERN_JAM_RISE"
    assert response_kind(response_name(Mode.RECOVERY, Casualty.SAIL_JAM_DIVE)) == "jam"
    assert response_kind(response_name(Mode.HOLD, Casualty.FLOODING)) == "flood"
    assert response_kind("AFTER_RECOVERY") == "other"


def test_a_level_run_inside_the_soe_passes_every_verdict(env, vspec) -> None:
    v = judge(make_record(), env, vspec)
    assert v["failures"] == []
    assert v["exit"]["soe_exit_s"] == 0.0 and v["exit"]["judged_s"] == 300.0
    margin = min(float(env.z_max(10.0)) - 100.0, 100.0 - float(env.z_min(10.0)))
    assert v["exit"]["worst_soe_margin_m"] == pytest.approx(margin, abs=1e-3)
    assert v["false_alarm"]["count"] == 0 and v["detection"] is None and v["recovery"] is None


def mid(env, kn: float = 10.0) -> float:
    """A depth in the middle of the SOE at ``kn`` (the table's, whatever it is)."""
    return 0.5 * float(env.z_min(kn) + env.z_max(kn))


def test_deeper_than_the_deep_boundary_in_normal_mode_is_an_exit(env, vspec) -> None:
    zmax = float(env.z_max(10.0))
    v = judge(make_record(depth=step(100.0, mid(env), zmax + 3.0)), env, vspec)
    assert "soe_exit" in v["failures"]
    assert v["exit"]["soe_exit_s"] == pytest.approx(200.0, abs=0.06)
    assert v["exit"]["worst_soe_margin_m"] == pytest.approx(-3.0, abs=1e-3)
    assert v["exit"]["first_exit_t_s"] == pytest.approx(100.0)
    # the same depth at 16 kn, where the boundary is ~56 m: also an exit
    v = judge(make_record(depth=100.0, speed_kn=16.0), env, vspec)
    assert "soe_exit" in v["failures"]


def test_shallower_than_the_shallow_boundary_is_an_exit(env, vspec) -> None:
    v = judge(make_record(depth=step(50.0, 60.0, float(env.z_min(10.0)) - 1.0)), env, vspec)
    assert "soe_exit" in v["failures"] and v["exit"]["worst_soe_margin_m"] < 0


def test_steeper_than_the_soe_pitch_limit_is_an_exit(env, vspec) -> None:
    v = judge(make_record(pitch_deg=step(50.0, 0.0, env.pitch_max_deg + 2.0)), env, vspec)
    assert "soe_exit" in v["failures"] and v["exit"]["pitch_exit_s"] > 0
    assert v["exit"]["soe_exit_s"] == 0.0
    assert v["exit"]["worst_pitch_margin_deg"] == pytest.approx(-2.0, abs=1e-3)


def test_outside_the_soe_in_failsafe_or_after_a_casualty_is_not_an_eps_exit(env, vspec) -> None:
    deep = float(env.z_max(10.0)) + 5.0
    v = judge(make_record(depth=step(100.0, mid(env), deep),
                          mode=step(99.0, Mode.NORMAL, Mode.FAILSAFE)), env, vspec)
    assert "soe_exit" not in v["failures"] and v["exit"]["judged_s"] == pytest.approx(99.0)
    v = judge(make_record(depth=step(100.0, mid(env), deep),
                          faults=[Fault(90.0, "rudder_jam", angle_deg=15.0)]), env, vspec)
    assert v["exit"]["soe_exit_s"] == 0.0


def test_a_recovery_with_no_casualty_is_a_false_alarm(env, vspec) -> None:
    v = judge(make_record(mode=step(120.0, Mode.NORMAL, FLOOD)), env, vspec)
    assert v["failures"] == ["false_alarm"]
    assert v["false_alarm"]["t_s"] == pytest.approx(120.0) and v["false_alarm"]["mode"] == \
        "FLOODING"
    # before the casualty struck: still false
    v = judge(make_record(mode=step(100.0, Mode.NORMAL, JAM),
                          faults=[Fault(150.0, "stern_plane_jam", angle_deg=20.0)]), env, vspec)
    assert "false_alarm" in v["failures"]


def test_detection_in_time_late_missed_and_misidentified(env, vspec) -> None:
    jam = [Fault(100.0, "stern_plane_jam", angle_deg=20.0)]
    allowed = env.criteria["detection_delay_s"]["jam_dive"]
    ok = judge(make_record(mode=step(100.0 + allowed, Mode.NORMAL, JAM), faults=jam), env,
               vspec)
    assert ok["failures"] == [] and ok["detection"]["detected"]
    assert ok["detection"]["detection_delay_s"] == pytest.approx(allowed, abs=0.051)
    late = judge(make_record(mode=step(100.0 + allowed + 1.0, Mode.NORMAL, JAM), faults=jam),
                 env, vspec)
    assert late["failures"] == ["late"]
    missed = judge(make_record(faults=jam), env, vspec)
    assert missed["failures"] == ["missed"] and not missed["detection"]["detected"]
    wrong = judge(make_record(mode=step(101.0, Mode.NORMAL, FLOOD), faults=jam), env, vspec)
    assert wrong["failures"] == ["misidentified"]


def _jammed_path(t, jam_rad: float, max_rad: float, rate: float, tau: float):
    """The plant's jammed surface from 0: its servo law driven to the jam angle."""
    x = np.zeros_like(t)
    for k in range(t.size - 1):
        x[k + 1] = x[k] + servo_rate(x[k], 0.0, 1.0, jam_rad, max_rad, rate, tau) * (
            t[k + 1] - t[k])
    return x


def test_a_jam_is_observable_once_a_working_plane_would_be_elsewhere(env, vspec) -> None:
    """The plant's jam is a runaway to the jammed angle at the servo's rate. The depth loop
    drives the planes the same way for 10 s (seed 13 run 286): nothing tells the jam from a
    working plane until the command turns back at 110 s, so a detection 3 s after that is in
    time, not 13 s late; a runaway against the command is observable at once."""
    from subeps.tools.campaign.verdict import _servo

    max_rad, rate, tau = _servo("suboff70", "stern_plane")
    jam_deg, t_turn = 20.0, 110.0
    jam = [Fault(100.0, "stern_plane_jam", angle_deg=jam_deg)]
    allowed = env.criteria["detection_delay_s"]["jam_dive"]

    def judged(cmd_deg, detect_s):
        rec = make_record(mode=step(detect_s, Mode.NORMAL, JAM), faults=jam,
                          log_extra={"stern_plane_cmd_rad": lambda t: np.radians(cmd_deg(t))})
        t = rec.truth["t_s"]
        after = t >= 100.0
        path = _jammed_path(t[after], np.radians(jam_deg), max_rad, rate, tau)
        rec.truth["stern_plane_rad"] = np.where(after, np.interp(t, t[after], path), 0.0)
        return judge(rec, env, vspec)["detection"]

    def along(t):                                   # the depth loop's ramp, at the servo rate
        ramp = np.minimum(math.degrees(rate) * (t - 100.0), jam_deg)
        return np.where(t < 100.0, 0.0, np.where(t < t_turn, ramp, 0.0))

    d = judged(along, t_turn + 3.0)
    assert d["observable_t_s"] == pytest.approx(t_turn + math.radians(3.0) / rate, abs=0.11)
    assert not d["late"] and d["detection_delay_s"] < allowed
    assert d["delay_from_onset_s"] == pytest.approx(13.0, abs=0.06)
    assert judged(along, t_turn + allowed + 1.5)["late"]
    against = judged(lambda t: np.zeros_like(t), 100.0 + allowed + 1.5)
    assert against["observable_t_s"] < 101.0 and against["late"]


def test_casualties_below_the_detection_thresholds_need_not_be_detected(env, vspec) -> None:
    small = [Fault(100.0, "flooding", hole_area_m2=0.5 * vspec["detect_min_hole_m2"],
                   compartment="fwd")]
    v = judge(make_record(faults=small), env, vspec)
    assert v["failures"] == [] and not v["detection"]["must_detect"]
    big = [Fault(100.0, "flooding", hole_area_m2=0.05, compartment="fwd")]
    v = judge(make_record(faults=big), env, vspec)
    assert v["failures"] == ["missed"] and v["detection"]["compartment"] == "fwd"
    v = judge(make_record(faults=[Fault(100.0, "rudder_jam", angle_deg=-20.0)]), env, vspec)
    assert v["detection"]["must_detect"] is vspec["must_detect_rudder_jam"]


def test_a_recovery_past_the_limit_depth_or_the_pitch_criterion_fails(env, vspec) -> None:
    jam = [Fault(100.0, "stern_plane_jam", angle_deg=25.0)]
    mode = step(101.0, Mode.NORMAL, JAM)
    limit = env.criteria["limit_depth_m"]
    ok = judge(make_record(depth=step(120.0, mid(env), limit - 1.0), mode=mode, faults=jam), env,
               vspec)
    assert ok["failures"] == [] and ok["recovery"]["inside_soe_at_onset"]
    deep = judge(make_record(depth=step(120.0, mid(env), limit + 1.0), mode=mode, faults=jam), env,
                 vspec)
    assert deep["failures"] == ["failed_recovery"] and deep["recovery"]["causes"] == ["depth"]
    steep = judge(make_record(pitch_deg=step(110.0, 0.0, -(env.criteria["peak_pitch_deg"] + 1)),
                              mode=mode, faults=jam), env, vspec)
    assert steep["recovery"]["causes"] == ["pitch"] and "failed_recovery" in steep["failures"]


def test_a_jam_to_rise_that_broaches_fails_and_a_start_outside_is_not_judged(env, vspec) -> None:
    rise = [Fault(100.0, "stern_plane_jam", angle_deg=-25.0)]
    mode = step(101.0, Mode.NORMAL, JAM)
    v = judge(make_record(depth=step(130.0, 60.0, env.criteria["broach_m"] - 2.0), mode=mode,
                          faults=rise), env, vspec)
    assert v["recovery"]["causes"] == ["broach"] and "failed_recovery" in v["failures"]
    # struck outside the SOE (16 kn at 100 m): the SOE promised nothing
    v = judge(make_record(depth=step(120.0, 100.0, 400.0), speed_kn=16.0, mode=mode,
                          faults=[Fault(100.0, "stern_plane_jam", angle_deg=25.0)]), env, vspec)
    assert not v["recovery"]["inside_soe_at_onset"] and "failed_recovery" not in v["failures"]


def _reach(t, z0, z1, t0, rate):
    return np.where(t < t0, z0, np.minimum(z1, z0 + rate * (t - t0)) if z1 > z0
                    else np.maximum(z1, z0 - rate * (t - t0)))


def test_an_inside_order_the_boat_does_not_reach_is_a_needless_restriction(env, vspec) -> None:
    order = [Order(10.0, depth_m=150.0)]
    ok = judge(make_record(depth=lambda t: _reach(t, 100.0, 150.0, 10.0, 0.5), orders=order),
               env, vspec)
    r = ok["restriction"]
    assert ok["failures"] == [] and r["judged"] == 1 and r["orders"][0]["reached"]
    held = judge(make_record(depth=lambda t: _reach(t, 100.0, 130.0, 10.0, 0.5), orders=order),
                 env, vspec)
    assert held["failures"] == ["restriction"]
    assert held["restriction"]["orders"][0]["shortfall"] == pytest.approx(20.0, abs=1e-3)
    # beyond the SOE less the EPS margins: not judged, whatever the boat did
    far = judge(make_record(orders=[Order(10.0, depth_m=float(env.z_hi(10.0)) + 1.0)]), env,
                vspec)
    assert far["restriction"]["inside_orders"] == 0 and far["failures"] == []
    # too short to be reached at the reference rate: not judged
    short = judge(make_record(orders=[Order(10.0, depth_m=150.0), Order(30.0, depth_m=100.0)]),
                  env, vspec)
    assert short["restriction"]["judged"] == 1            # only the second (already there)
    # a failsafe inside the window: not judged
    fs = judge(make_record(orders=order, mode=step(50.0, Mode.NORMAL, Mode.FAILSAFE)),
               env, vspec)
    assert fs["restriction"]["judged"] == 0


def test_speed_and_pitch_orders_are_judged_too(env, vspec) -> None:
    sp = [Order(10.0, speed_kn=12.0)]
    assert judge(make_record(speed_kn=step(40.0, 10.0, 12.0), orders=sp), env,
                 vspec)["failures"] == []
    v = judge(make_record(speed_kn=10.0, orders=sp), env, vspec)
    assert v["failures"] == ["restriction"] and v["restriction"]["orders"][0]["axis"] == "speed"
    # 12 kn just below the SOE's deep boundary less the EPS margin: not judged
    deep = float(env.z_hi(12.0)) + 1.0
    v = judge(make_record(depth=deep, speed_kn=10.0, orders=sp), env, vspec)
    assert v["restriction"]["inside_orders"] == 0
    pitch = [Order(10.0, pitch_deg=10.0), Order(60.0, depth_m=100.0)]
    assert judge(make_record(pitch_deg=step(20.0, 0.0, 10.0), orders=pitch), env,
                 vspec)["failures"] == []
    v = judge(make_record(pitch_deg=step(20.0, 0.0, 5.0), orders=pitch), env, vspec)
    assert "restriction" in v["failures"]


def test_a_speed_order_is_judged_only_if_held_for_the_autopilots_speed_ramp(env, vspec) -> None:
    """14 → 3 kn at the speed reference's 0.03 m/s² takes 189 s, plus the 150 s settle."""
    order = [Order(10.0, speed_kn=3.0)]
    short = judge(make_record(speed_kn=14.0, orders=order), env, vspec)       # 290 s held
    assert short["restriction"]["judged"] == 0 and short["failures"] == []
    long = judge(make_record(duration_s=400.0, speed_kn=14.0, orders=order), env, vspec)
    assert long["restriction"]["judged"] == 1 and long["failures"] == ["restriction"]


def test_a_pitch_order_beyond_what_the_planes_hold_is_not_judged(env, vspec) -> None:
    """At 3.5 kn both planes at full rise hold about 5° (the planes reverse at 3.9 kn): a 10°
    order there is beyond the boat, not restricted by the EPS; at 8 kn they hold 25°."""
    assert 3.0 < env.pitch_authority_deg(3.5) < 6.0 < 20.0 < env.pitch_authority_deg(8.0)
    pitch = [Order(10.0, pitch_deg=10.0), Order(60.0, depth_m=100.0)]
    slow = judge(make_record(speed_kn=3.5, pitch_deg=step(20.0, 0.0, 4.0), orders=pitch), env,
                 vspec)
    assert [o for o in slow["restriction"]["orders"] if o["axis"] == "pitch"] == []
    assert slow["failures"] == []
    small = [Order(10.0, pitch_deg=3.0), Order(60.0, depth_m=100.0)]
    v = judge(make_record(speed_kn=3.5, pitch_deg=0.0, orders=small), env, vspec)
    assert [o["reached"] for o in v["restriction"]["orders"] if o["axis"] == "pitch"] == [False]
    assert v["failures"] == ["restriction"]
    fast = judge(make_record(speed_kn=8.0, pitch_deg=step(20.0, 0.0, 4.0), orders=pitch), env,
                 vspec)
    assert fast["failures"] == ["restriction"]


def test_loop_errors_and_plane_activity(env, vspec) -> None:
    v = judge(make_record(counters={"internal_errors": 2}), env, vspec)
    assert v["failures"] == ["loop_error"]
    a = v["activity"]
    assert a["stern_plane_rms_rate_dps"] > 0 and a["rudder_rms_rate_dps"] == 0.0


def test_a_new_recovery_mode_counts_as_a_casualty_response(env, vspec) -> None:
    v = judge(make_record(mode=step(50.0, Mode.NORMAL, 99)), env, vspec)
    assert v["failures"] == ["false_alarm"] and v["false_alarm"]["mode"] == "99"


def test_an_exit_names_its_side(env, vspec) -> None:
    deep = judge(make_record(depth=step(100.0, mid(env), float(env.z_max(10.0)) + 3.0)), env,
                 vspec)
    shallow = judge(make_record(depth=step(100.0, 60.0, float(env.z_min(10.0)) - 3.0)), env,
                    vspec)
    steep = judge(make_record(pitch_deg=step(50.0, 0.0, -25.0)), env, vspec)
    assert (deep["exit"]["side"], shallow["exit"]["side"], steep["exit"]["side"]) == \
        ("deep", "shallow", "pitch")
    assert judge(make_record(), env, vspec)["exit"]["side"] is None


def test_a_casualty_during_a_false_alarm_is_not_also_misidentified(env, vspec) -> None:
    v = judge(make_record(mode=step(50.0, Mode.NORMAL, FLOOD),
                          faults=[Fault(100.0, "stern_plane_jam", angle_deg=20.0)]), env, vspec)
    assert v["failures"] == ["false_alarm"]
    assert v["detection"]["already_responding"] and v["detection"]["detection_delay_s"] == 0.0


def test_a_restriction_says_whether_the_eps_cut_the_order(env, vspec) -> None:
    order = [Order(10.0, depth_m=150.0)]
    held = lambda t: _reach(t, 100.0, 130.0, 10.0, 0.5)          # noqa: E731
    asked = step(10.0, 100.0, 150.0)

    def cut_with(cmd):
        log = {"eps_depth_requested_m": asked, "eps_depth_limited_m": cmd}
        v = judge(make_record(depth=held, orders=order, log_extra=log), env, vspec)
        return v["restriction"]["orders"][0]["eps_cut"]

    assert cut_with(step(10.0, 100.0, 130.0)) == pytest.approx(20.0)      # the EPS held it
    assert cut_with(asked) == 0.0                                         # the loops fell short
    assert judge(make_record(depth=held, orders=order), env,
                 vspec)["restriction"]["orders"][0]["eps_cut"] is None


def test_a_small_hole_may_take_as_long_as_the_soes_hole_takes_to_let_in_as_much_water(
        env, vspec) -> None:
    """Half the SOE's hole: detected at 1.5× the SOE's delay it is in time (the water aboard is
    3/4 of the SOE's case), at 2.5× it is late; with the rule off the SOE's delay holds."""
    delay, a = env.criteria["detection_delay_s"]["flooding"], env.criteria["hole_area_m2"]
    half = [Fault(100.0, "flooding", hole_area_m2=0.5 * a, compartment="aft")]

    def at(k: float, spec: dict) -> dict:
        return judge(make_record(mode=step(100.0 + k * delay, Mode.NORMAL, FLOOD), faults=half),
                     env, spec)

    v = at(1.5, vspec)
    assert v["failures"] == [] and v["detection"]["allowed_delay_s"] == pytest.approx(2 * delay)
    assert at(2.5, vspec)["failures"] == ["late"]
    assert at(1.5, vspec | {"flood_delay_by_water": False})["failures"] == ["late"]
    full = [Fault(100.0, "flooding", hole_area_m2=a, compartment="aft")]
    late = judge(make_record(mode=step(100.0 + 1.5 * delay, Mode.NORMAL, FLOOD), faults=full),
                 env, vspec)
    assert late["failures"] == ["late"]


def test_a_recovery_is_judged_until_the_boat_is_surfaced_and_its_aftermath_reported(
        env, vspec) -> None:
    """Flooding at 100 m: the rise reaches the surface at 160 s, and the boat then sinks past
    the limit depth. The SOE's promise (its runs end above its surface_m) is kept: no failed
    recovery, the loss once surfaced is reported; judged over the whole run it would fail."""
    limit, top = env.criteria["limit_depth_m"], env.criteria["surface_m"]
    flood = [Fault(100.0, "flooding", hole_area_m2=0.05, compartment="fwd")]

    def depth(t):
        return np.where(t < 160.0, 100.0 - (t > 110.0) * (t - 110.0) * (100.0 - top + 2) / 50,
                        np.where(t < 200.0, top - 2.0, limit + 50.0))

    rec = make_record(depth=depth, mode=step(105.0, Mode.NORMAL, FLOOD), faults=flood)
    v = judge(rec, env, vspec)
    assert v["failures"] == [] and v["recovery"]["min_depth_m"] < top
    assert v["recovery"]["after_surface"]["lost"] is True
    assert v["recovery"]["after_surface"]["peak_depth_m"] == pytest.approx(limit + 50.0)
    whole = judge(rec, env, vspec | {"recovery_ends_at_surface": False})
    assert whole["failures"] == ["failed_recovery"] and whole["recovery"]["causes"] == ["depth"]
