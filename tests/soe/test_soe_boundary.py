"""Facts the SOE boundaries of suboff70 must show (physics through the builder), and the
consistency of every boundary point with its own runs.

The flooding recovery is an emergency rise whose pitch the crew steers with the blow and vent
valves (spec flooding.blow_control, sim.casualty.BlowControl): blown open-loop, the Munk moment
of the fast rise at 2-10 kn pitched the bow down to about -40° and the verdict flipped with the
start depth, delay and hole size (measured before the blow control: 6 kn boundary 205.6 m with
a 10 s reaction delay against 284 m with 20 s, and 205.6 m for 0.05 m² against 237.6 m for
0.08 m²). With it the flooding facts hold on the depth criterion alone (peak depth ≤ limit) and
on the full criteria (peak pitch, must surface), and the jam-to-dive facts on the full criteria.
"""

from __future__ import annotations

import numpy as np
import pytest
from soe_specs import coarse, with_overrides

from subeps.sim import casualty as C
from subeps.tools.soe.boundary import Casualty, compute_speed
from subeps.tools.soe.spec import resolve


def _bands(vehicle, spec, speeds, name):
    out = [compute_speed(spec, str(vehicle.path), vehicle.sha256, float(u))["casualties"][name]
           for u in speeds]
    assert all(b["exists"] for b in out), [b["reason"] for b in out]
    return out


def _deep(vehicle, spec, speeds, name):
    return [b["z_bottom_m"] for b in _bands(vehicle, spec, speeds, name)]


# --- jam to dive -----------------------------------------------------------------------------

def test_jam_dive_excursion_grows_with_speed_at_high_speed(vehicle, default_spec):
    """Below ~12 kn the planes' own lift keeps the boat from losing depth before the recovery;
    above it the excursion from 200 m grows steeply with speed (roughly U²)."""
    res = resolve(default_spec, vehicle)
    speeds = np.array([4.0, 8.0, 14.0, 16.0, 18.0, 20.0])
    out = C.run(vehicle, res.scenarios["jam_dive"], speeds, np.full(speeds.size, 200.0),
                surface_m=10.0)
    exc = out.z_max_m - 200.0
    assert np.all(exc[:2] < 0.5)
    assert np.all(np.diff(exc[2:]) > 0.0)
    assert exc[-1] > 10.0 and exc[-1] > 3.0 * exc[3]
    # and its bow-down pitch grows with speed everywhere
    assert np.all(np.diff(out.theta_min_rad) < 0.0)


def test_jam_dive_boundary_gets_shallower_with_speed(vehicle, default_spec):
    speeds = (12.0, 15.0, 17.0, 20.0)
    depth_only = coarse(default_spec, only="jam_dive", jam_dive__check_pitch=False)
    z_depth = _deep(vehicle, depth_only, speeds, "jam_dive")
    assert z_depth[0] >= z_depth[1] > z_depth[2] > z_depth[3]
    assert z_depth[-1] < 285.0
    z_full = _deep(vehicle, coarse(default_spec, only="jam_dive"), speeds, "jam_dive")
    assert z_full[0] >= z_full[1] > z_full[2] > z_full[3]
    assert all(f <= d for f, d in zip(z_full, z_depth, strict=True))   # pitch only cuts more


def test_longer_reaction_delay_never_gives_a_deeper_jam_dive_boundary(vehicle, default_spec):
    speeds = (14.0, 17.0, 19.0)
    rows = []
    for delay in (1.0, 3.0, 6.0):
        spec = coarse(default_spec, only="jam_dive", jam_dive__reaction_delay_s=delay)
        rows.append([b["z_bottom_m"] if b["exists"] else -np.inf for b in
                     (compute_speed(spec, str(vehicle.path), vehicle.sha256, u)
                      ["casualties"]["jam_dive"] for u in speeds)])
    rows = np.array(rows)
    assert np.all(np.diff(rows, axis=0) <= 0.0), rows
    assert rows[-1, -1] < rows[0, -1]                      # and it matters at high speed


# --- flooding --------------------------------------------------------------------------------

def _flooding_depth_only(spec, **overrides):
    """Flooding alone, judged on the peak depth only (no pitch, no must-surface criterion)."""
    return coarse(spec, only="flooding", flooding__check_pitch=False,
                  flooding__must_surface=False, **overrides)


def test_flooding_excursion_is_largest_at_low_speed(vehicle, default_spec):
    res = resolve(default_spec, vehicle)
    speeds = np.array([2.0, 4.0, 6.0, 10.0, 14.0, 20.0])
    out = C.run(vehicle, res.scenarios["flooding"], speeds, np.full(speeds.size, 100.0),
                surface_m=10.0)
    exc = out.z_max_m - 100.0
    assert np.all(np.diff(exc) < 0.0), exc
    assert exc[0] > 2.0 * exc[-1]


def test_flooding_boundary_is_shallowest_at_low_speed(vehicle, default_spec):
    """The excursion during the delay is largest at low speed (the planes carry little), so the
    flooding boundary rises towards low speed (REFERENCES.md §6), on the depth criterion and on
    the full criteria (measured: 277.6, 293.6, 296.8 m at 2, 6, 10 kn)."""
    z = _deep(vehicle, _flooding_depth_only(default_spec), (2.0, 6.0, 10.0), "flooding")
    assert z[0] < z[1] < z[2]
    z_full = _deep(vehicle, coarse(default_spec, only="flooding"), (2.0, 4.0, 6.0, 10.0),
                   "flooding")
    assert np.all(np.diff(z_full) >= 0.0) and z_full[0] < z_full[-1] - 10.0, z_full


def test_flooding_verdict_is_monotone_in_start_depth(vehicle, default_spec):
    """On the 10 m grid every start above the flooding boundary is safe and every one below it
    unsafe (before the blow control: at 2-6 kn failures at 190-220 m with safe starts down to
    290 m), and the emergency rise keeps the pitch in the emergency range."""
    spec = coarse(default_spec, only="flooding", search__coarse_step_m=10.0,
                  flooding__duration_s=300.0)
    for band in _bands(vehicle, spec, (2.0, 4.0, 6.0), "flooding"):
        assert band["nonmonotone_safe_m"] == [], band["nonmonotone_safe_m"]
        assert band["z_bottom_m"] > 250.0
        assert -10.0 < band["bottom_run"]["pitch_min_deg"]
        assert band["bottom_run"]["pitch_max_deg"] < 36.0


def test_longer_reaction_delay_never_gives_a_deeper_flooding_boundary(vehicle, default_spec):
    speeds = (2.0, 6.0, 10.0)
    rows = [_deep(vehicle, _flooding_depth_only(default_spec, flooding__reaction_delay_s=d),
                  speeds, "flooding")
            for d in (5.0, 10.0, 20.0)]
    rows = np.array(rows)
    assert np.all(np.diff(rows, axis=0) <= 0.0), rows


def test_larger_hole_never_gives_a_deeper_flooding_boundary(vehicle, default_spec):
    speeds = (2.0, 6.0, 10.0)
    rows = [_deep(vehicle, _flooding_depth_only(default_spec, flooding__hole_area_m2=a),
                  speeds, "flooding")
            for a in (0.02, 0.05, 0.08)]
    rows = np.array(rows)
    assert np.all(np.diff(rows, axis=0) <= 0.0), rows
    assert rows[-1, 0] < rows[0, 0] - 50.0


def test_larger_hole_never_deepens_the_full_criteria_flooding_boundary(vehicle, default_spec):
    speeds = (6.0, 10.0)
    rows = [_deep(vehicle, coarse(default_spec, only="flooding", flooding__hole_area_m2=a),
                  speeds, "flooding") for a in (0.05, 0.08)]
    assert np.all(np.diff(np.array(rows), axis=0) <= 0.0), rows


# --- every boundary point is consistent with its runs ---------------------------------------

@pytest.mark.parametrize("speed", [4.0, 14.0, 18.0])
def test_boundary_points_are_consistent_to_one_metre(vehicle, default_spec, speed):
    """1 m inside every refined edge is safe, 1 m outside is not (bisection to 0.5 m)."""
    spec = with_overrides(default_spec, search__coarse_step_m=40.0,
                          jam_rise__coarse_step_m=15.0)
    assert spec["search"]["tolerance_m"] <= 0.5
    res = resolve(spec, vehicle)
    result = compute_speed(spec, str(vehicle.path), vehicle.sha256, speed)
    checked = 0
    for name, band in result["casualties"].items():
        assert band["exists"]
        cas = Casualty(vehicle, res, name, speed)
        for edge, is_open, inward in (("z_bottom_m", "bottom_open", -1.0),
                                      ("z_top_m", "top_open", +1.0)):
            if band[is_open]:
                continue
            z = band[edge]
            unsafe_side = band[edge.replace("z_", "").replace("_m", "_unsafe_m")]
            assert abs(unsafe_side - z) <= 0.5
            inside, outside = cas.evaluate([z + inward, z - inward])
            assert inside, f"{name} {edge} {z} m: 1 m inside is unsafe"
            assert not outside, f"{name} {edge} {z} m: 1 m outside is safe"
            checked += 1
    assert checked >= 1
    # the combined boundaries are the casualties' edges
    if result["safe"]:
        assert result["z_min_m"] <= result["z_max_m"] <= res.limit_depth_m


def test_no_safe_depth_is_explicit(vehicle, default_spec):
    """A jam to dive with a 10 s delay at 20 kn passes 45° bow down from every start depth."""
    spec = coarse(default_spec, only="jam_dive", jam_dive__reaction_delay_s=8.0)
    r = compute_speed(spec, str(vehicle.path), vehicle.sha256, 20.0)
    band = r["casualties"]["jam_dive"]
    assert band["exists"] is False and band["z_bottom_m"] is None
    assert "unsafe from every start depth" in band["reason"] and "pitch" in band["reason"]
    assert r["z_max_m"] is None and r["safe"] is False and "jam_dive" in r["reason"]
