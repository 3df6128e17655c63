"""Facts the SOE boundaries of suboff70 must show (physics through the builder): every criterion
and casualty on a start built to pass it and one built to fail it, the consistency of every
boundary point with its own runs, and the depth shift against direct runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from soe_specs import with_overrides

from subeps.sim import casualty as C
from subeps.tools.soe.boundary import Casualty, combine, compute_casualty
from subeps.tools.soe.spec import resolve


@pytest.fixture(scope="module")
def res(vehicle, default_spec):
    return resolve(default_spec, vehicle)


def _run(vehicle, res, name, speed, z, shift=True):
    cas = Casualty(vehicle, res, name)
    cas.shift = shift
    cas.evaluate([(speed, z)])
    return cas.runs[(speed, z)]


# --- every criterion, every casualty: a start that passes, one that fails --------------------

@pytest.mark.parametrize("name, speed, z_pass, z_fail, cause", [
    # the jam to rise is judged on the peak depth over the whole range: its crash stop leaves
    # the boat sinking (at 8 kn 13 m in 90 s, 33 m in 300 s), so from 290 m it passes 300 m
    ("jam_rise", 8.0, 250.0, 290.0, "depth"),
    ("jam_rise", 16.0, 30.0, 18.0, "broach"),          # near the surface at speed
    ("jam_rise", 12.0, 100.0, None, None),
    ("jam_rise", 16.0, None, 100.0, "pitch"),          # the bow comes up past 45°
    ("jam_dive", 20.0, 30.0, 100.0, "pitch"),          # the bow goes down past 45°
    ("jam_dive", 14.0, 280.0, 299.0, "depth"),
    ("sail_jam_dive", 10.0, 290.0, 299.5, "depth"),
    ("sail_jam_rise", 2.0, 40.0, 18.0, "broach"),
    ("rudder_jam", 20.0, 290.0, 299.5, "depth"),
    ("flooding_fwd", 6.0, 200.0, 230.0, None),         # lost: no surface, or the limit depth
    ("flooding_mid", 6.0, 280.0, 299.0, "depth"),
    ("flooding_aft", 6.0, 220.0, 250.0, None),
])
def test_each_casualty_and_criterion_passes_and_fails_where_built_to(vehicle, res, name, speed,
                                                                     z_pass, z_fail, cause):
    if z_pass is not None:
        run = _run(vehicle, res, name, speed, z_pass)
        assert run["safe"], (name, speed, z_pass, run["causes"])
    if z_fail is not None:
        run = _run(vehicle, res, name, speed, z_fail)
        assert not run["safe"], (name, speed, z_fail)
        if cause is not None:
            assert cause in run["causes"], run["causes"]


def test_heel_criterion(vehicle, default_spec):
    """With a 5° heel limit the hard-over rudder at 20 kn (7.5° peak) fails, at 8 kn (1°) not."""
    res = resolve(with_overrides(default_spec, criteria__peak_heel_deg=5.0), vehicle)
    assert _run(vehicle, res, "rudder_jam", 20.0, 150.0)["causes"] == ["heel"]
    assert _run(vehicle, res, "rudder_jam", 8.0, 150.0)["safe"]
    res = resolve(with_overrides(default_spec, criteria__peak_heel_deg=5.0,
                                 rudder_jam__check_heel=False), vehicle)
    assert _run(vehicle, res, "rudder_jam", 20.0, 150.0)["safe"]


def test_must_surface_criterion(vehicle, default_spec):
    """A flooding run that has not reached the surface when it ends is unsafe (the hole stays
    open); without the criterion the same run, well above the limit depth, is safe."""
    short = with_overrides(default_spec, flooding__duration_s=60.0)
    assert _run(vehicle, resolve(short, vehicle), "flooding_mid", 6.0, 150.0)["causes"] == [
        "no_surface"]
    relaxed = with_overrides(short, flooding__must_surface=False)
    assert _run(vehicle, resolve(relaxed, vehicle), "flooding_mid", 6.0, 150.0)["safe"]


# --- physics the boundaries rest on ---------------------------------------------------------

def test_jam_dive_excursion_grows_with_speed_at_high_speed(vehicle, res):
    """Below ~12 kn the planes' own lift keeps the boat from losing depth before the recovery;
    above it the excursion from 200 m grows steeply with speed (roughly U²)."""
    speeds = np.array([4.0, 8.0, 14.0, 16.0, 18.0, 20.0])
    out = C.run(vehicle, res.scenarios["jam_dive"], speeds, np.full(speeds.size, 200.0),
                surface_m=10.0)
    exc = out.z_max_m - 200.0
    assert np.all(exc[:2] < 0.5)
    assert np.all(np.diff(exc[2:]) > 0.0)
    assert exc[-1] > 10.0 and exc[-1] > 3.0 * exc[3]
    assert np.all(np.diff(out.theta_min_rad) < 0.0)     # its bow-down pitch grows with speed
    # backing on keeps the blown rise's roll damped: no large heel near the surface
    deep = C.run(vehicle, res.scenarios["jam_dive"], speeds, np.full(speeds.size, 270.0),
                 surface_m=10.0)
    assert np.all(deep.heel_peak_rad < math.radians(20.0))


def test_end_compartments_flood_worse_than_midships(vehicle, res):
    """A flooded end compartment adds its trim moment to the heaviness: from 200 m at 2-6 kn
    the midships flood is recovered with the least depth lost, and the boundaries of the ends
    lie well above the midships one."""
    speeds = [2.0, 4.0, 6.0]
    bands = {c: compute_casualty(res.spec, str(vehicle.path), vehicle.sha256, f"flooding_{c}",
                                 speeds=speeds)["bands"] for c in ("fwd", "mid", "aft")}
    for i in range(len(speeds)):
        mid = bands["mid"][i]["z_bottom_m"]
        assert bands["fwd"][i]["z_bottom_m"] < mid - 30.0
        assert bands["aft"][i]["z_bottom_m"] < mid - 30.0


def test_verdicts_are_monotone_in_start_depth(vehicle, res):
    """On a 10 m grid every start above a flooding boundary is safe and every one below it
    unsafe (the spec's 20 m coarse grid rests on this; measured for every casualty and speed)."""
    for name in ("flooding_fwd", "flooding_aft"):
        cas = Casualty(vehicle, res, name)
        grid = np.arange(150.0, 300.0, 10.0)
        for u in (2.0, 8.0):
            safe = cas.evaluate([(u, z) for z in grid])
            assert safe[0] and not safe[-1]
            first_unsafe = int(np.argmin(safe))
            assert not safe[first_unsafe:].any(), (name, u, safe)


# --- the depth shift ------------------------------------------------------------------------

@pytest.mark.parametrize("name, speed", [("jam_rise", 8.0), ("sail_jam_dive", 4.0),
                                         ("rudder_jam", 20.0)])
def test_depth_shift_gives_the_direct_runs(vehicle, res, name, speed):
    cas = Casualty(vehicle, res, name)
    assert cas.shift
    for z in (150.0, 260.0, 299.0):
        shifted = _run(vehicle, res, name, speed, z)
        direct = _run(vehicle, res, name, speed, z, shift=False)
        assert shifted.get("shifted") and not direct.get("shifted")
        assert shifted["safe"] == direct["safe"] and shifted["causes"] == direct["causes"]
        if direct["end"] == "duration":            # (a direct run may stop at the limit)
            for k in ("theta_max_rad", "theta_min_rad", "phi_max_rad", "phi_min_rad"):
                assert shifted[k] == pytest.approx(direct[k], abs=1e-9)
            for k in ("z_max_m", "z_min_m", "z_end_m"):
                assert shifted[k] == pytest.approx(direct[k], abs=1e-6)
    assert not Casualty(vehicle, res, "jam_dive").shift         # the blow depends on depth
    assert not Casualty(vehicle, res, "flooding_mid").shift


# --- every boundary point is consistent with its runs ---------------------------------------

@pytest.mark.parametrize("speed", [4.0, 16.0])
def test_boundary_points_are_consistent_to_one_metre(vehicle, default_spec, speed):
    """1 m inside every refined edge is safe, 1 m outside is not (bisection to 0.5 m), run
    directly (no depth shift)."""
    spec = default_spec
    res = resolve(spec, vehicle)
    checked = 0
    for name in ("jam_rise", "sail_jam_rise", "flooding_fwd", "jam_dive"):
        band = compute_casualty(spec, str(vehicle.path), vehicle.sha256, name,
                                speeds=[speed])["bands"][0]
        assert band["exists"]
        for edge, is_open, unsafe_key, inward in (
                ("z_bottom_m", "bottom_open", "bottom_unsafe_m", -1.0),
                ("z_top_m", "top_open", "top_unsafe_m", +1.0)):
            if band[is_open]:
                continue
            z = band[edge]
            assert abs(band[unsafe_key] - z) <= 0.5
            inside = _run(vehicle, res, name, speed, z + inward, shift=False)
            outside = _run(vehicle, res, name, speed, z - inward, shift=False)
            assert inside["safe"], f"{name} {edge} {z} m: 1 m inside is unsafe"
            assert not outside["safe"], f"{name} {edge} {z} m: 1 m outside is safe"
            checked += 1
    assert checked >= 3


def test_no_safe_depth_is_explicit(vehicle, default_spec):
    """A jam to dive with an 11 s delay at 20 kn passes 45° bow down from every start depth."""
    spec = with_overrides(default_spec, jam_dive__reaction_delay_s=9.0)
    band = compute_casualty(spec, str(vehicle.path), vehicle.sha256, "jam_dive",
                            speeds=[20.0])["bands"][0]
    assert band["exists"] is False and band["z_bottom_m"] is None
    assert "unsafe from every start depth" in band["reason"] and "pitch" in band["reason"]
    r = combine(resolve(spec, vehicle), 20.0, {"jam_dive": band})
    assert r["z_max_m"] is None and r["safe"] is False and "jam_dive" in r["reason"]
