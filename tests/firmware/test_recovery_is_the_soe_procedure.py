"""The firmware's recoveries are the procedures the SOE was built with (tools/soe/default_spec.toml
through load_spec, and the vehicle file): the SOE's promise — a casualty inside it is recovered —
rests on the firmware doing what the SOE simulated. Each number of the firmware's procedures
(casualty_suboff70.toml [recovery.*]) is checked against the spec's; a change to either that is
not made to both fails here. (Where the firmware goes its own way — a sail-plane or rudder jam:
the autopilot flies on at reduced speed without the surface, where the SOE's crew keeps the shaft
and holds depth with the stern planes — the campaign's failed-recovery count is the check.)"""

from __future__ import annotations

import math

import pytest

from subeps.firmware_py.firmware import load_params
from subeps.firmware_py.signals import KNOT_MPS
from subeps.sim.vehicle import load_vehicle
from subeps.tools.soe.spec import load_spec


@pytest.fixture(scope="module")
def setup():
    return load_spec(), load_params("suboff70", eps_enabled=False)[0]["recovery"], \
        load_vehicle("suboff70").values


def test_crew_period_and_the_delays_the_firmware_must_meet(setup):
    spec, rec, _ = setup
    assert rec["crew_period_s"] == spec["run"]["crew_period_s"]
    # the firmware reacts on the tick of detection and holds its orders a crew period: the
    # spec's reaction delay is that period, its detection delay what the detectors must meet
    for cas in ("jam_dive", "jam_rise", "sail_jam_dive", "sail_jam_rise", "rudder_jam",
                "flooding"):
        assert spec[cas]["reaction_delay_s"] == rec["crew_period_s"], cas


def test_jam_to_dive(setup):
    spec, rec, v = setup
    s, r = spec["jam_dive"], rec["jam_dive"]
    assert s["shaft"] == "crash_stop" and r["rpm"] == -v["shaft"]["rpm_max"]
    assert s["sail_planes"] == "full_rise" and not r["sail_depth_hold"]
    assert r["sail_rad"] == pytest.approx(-v["sail_plane"]["max_rad"], abs=1e-4)
    assert s["blow"] == "all" and r["blow_fwd"] == r["blow_aft"] == 1.0
    assert r["stop_shaft_above_m"] == s["stop_shaft_above_m"] and r["stop_shaft_below_mps"] == 0


def test_jam_to_rise(setup):
    spec, rec, v = setup
    s, r = spec["jam_rise"], rec["jam_rise"]
    assert s["shaft"] == "crash_stop" and r["rpm"] == -v["shaft"]["rpm_max"]
    assert s["sail_planes"] == "depth_hold" and r["sail_depth_hold"]
    assert s["blow"] == "none" and r["blow_fwd"] == r["blow_aft"] == 0.0
    assert r["stop_shaft_below_mps"] == pytest.approx(s["stop_shaft_below_kn"] * KNOT_MPS,
                                                      abs=1e-4)
    assert r["stop_shaft_above_m"] == 0.0


def test_the_planesman(setup):
    spec, rec, v = setup
    pm, h = spec["planesman"], rec["depth_hold"]
    assert h["k_depth"] == pytest.approx(math.radians(pm["k_depth_deg_per_m"]), abs=1e-5)
    assert h["k_rate"] == pytest.approx(math.radians(pm["k_rate_deg_per_mps"]), abs=1e-4)
    assert h["pitch_max_rad"] == pytest.approx(math.radians(pm["pitch_max_deg"]), abs=1e-5)
    assert (h["k_theta"], h["k_q"]) == (pm["k_theta"], pm["k_q"])
    assert h["plane_max_rad"] == pytest.approx(v["sail_plane"]["max_rad"], abs=1e-4)


def test_emergency_rise(setup):
    spec, rec, v = setup
    s, r = spec["flooding"], rec["flooding"]
    pm = spec["planesman"]
    assert r["rpm"] == s["ahead_rpm_fraction"] * v["shaft"]["rpm_max"]
    assert r["pitch_hold_rad"] == pytest.approx(math.radians(s["pitch_hold_deg"]), abs=1e-4)
    assert (r["k_theta"], r["k_q"]) == (pm["k_theta"], pm["k_q"])
    assert r["stern_max_rad"] == pytest.approx(v["stern_plane"]["max_rad"], abs=1e-4)
    assert r["sail_max_rad"] == pytest.approx(v["sail_plane"]["max_rad"], abs=1e-4)
    for fw_key, spec_key in (("bow_blow_below_rad", "blow_bow_below_deg"),
                             ("stern_blow_above_rad", "blow_stern_above_deg"),
                             ("stern_vent_below_rad", "vent_stern_below_deg"),
                             ("bow_vent_above_rad", "vent_bow_above_deg")):
        assert r[fw_key] == pytest.approx(math.radians(s[spec_key]), abs=1e-4), fw_key
    assert r["lead_s"] == s["blow_lead_s"]
    assert s["blow"] == "all" and s["blow_control"] and s["planes"] == "full_rise"
    assert r["surface_m"] == spec["criteria"]["surface_m"]
