"""The SOE's integration step is converged: halving it moves no boundary and changes the
bounding runs' peaks by millimetres (the spec's ``run.dt_s`` comment gives the full study)."""

from __future__ import annotations

import copy

import pytest

from subeps.tools.soe.boundary import compute_casualty


@pytest.mark.parametrize("name, speed", [
    ("flooding_fwd", 6.0),     # the deep edge of the slow speeds (emergency rise, blow)
    ("jam_rise", 16.0),        # the pitch-limited edge past the speed cliff (crash stop)
    ("jam_dive", 14.0),        # crash stop and blow from depth
])
def test_halving_the_step_changes_no_boundary(vehicle, default_spec, name, speed):
    half = copy.deepcopy(default_spec)
    half["run"]["dt_s"] = default_spec["run"]["dt_s"] / 2.0
    bands = [compute_casualty(s, str(vehicle.path), vehicle.sha256, name, [speed])["bands"][0]
             for s in (default_spec, half)]
    a, b = bands
    assert a["exists"] and b["exists"]
    assert (a["z_top_m"], a["z_bottom_m"]) == (b["z_top_m"], b["z_bottom_m"])
    for edge in ("top_run", "bottom_run"):
        ra, rb = a[edge], b[edge]
        assert ra["z0_m"] == rb["z0_m"]
        assert abs(ra["peak_depth_m"] - rb["peak_depth_m"]) < 0.01
        assert abs(ra["pitch_max_deg"] - rb["pitch_max_deg"]) < 0.05
        assert abs(ra["pitch_min_deg"] - rb["pitch_min_deg"]) < 0.05
