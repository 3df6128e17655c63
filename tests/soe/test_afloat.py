"""The stay-afloat hold of a flooding (spec ``flooding.afloat_hold_s``): a surfaced boat goes on
with the emergency rise at work and must not sink back; off in the default spec."""

from __future__ import annotations

import copy

import pytest

from subeps.sim.schema import SchemaError
from subeps.tools.soe.boundary import Casualty
from subeps.tools.soe.spec import check_consistency, resolve


def _spec(default_spec, hold_s=None, depth_m=20.0):
    s = copy.deepcopy(default_spec)
    if hold_s is not None:
        s["flooding"].update(afloat_hold_s=hold_s, afloat_depth_m=depth_m)
    check_consistency(s, "test spec")
    return s


def _run(vehicle, spec, name, speed, z):
    cas = Casualty(vehicle, resolve(spec, vehicle), name)
    cas.evaluate([(speed, z)])
    return cas.runs[(speed, z)]


def test_an_aft_flood_that_surfaces_and_sinks_back_is_unsafe(vehicle, default_spec):
    # 8 kn, 200 m, the spec's hole aft: the rise surfaces it at 82 s (safe without the hold);
    # still flooding through the open hole it is back below 20 m within 120 s
    plain = _run(vehicle, _spec(default_spec), "flooding_aft", 8.0, 200.0)
    assert plain["end"] == "surface" and plain["safe"]
    held = _run(vehicle, _spec(default_spec, 120.0), "flooding_aft", 8.0, 200.0)
    assert held["end"] == "sank" and held["causes"] == ["sank"]
    assert held["t_surface_s"] == pytest.approx(plain["t_end_s"])
    assert held["t_surface_s"] < held["t_end_s"] <= held["t_surface_s"] + 120.0
    assert held["z_min_m"] < 10.0 < 20.0 < held["z_end_m"]


def test_a_boat_that_stays_up_through_the_hold_is_safe(vehicle, default_spec):
    r = _run(vehicle, _spec(default_spec, 60.0), "flooding_mid", 8.0, 60.0)
    assert r["end"] == "afloat" and r["safe"]
    assert r["t_end_s"] == pytest.approx(r["t_surface_s"] + 60.0)
    assert r["z_end_m"] < 20.0


def test_a_boat_that_never_surfaces_still_fails_on_the_surface_criterion(vehicle, default_spec):
    # from the limit depth at 2 kn the forward flood does not surface within the duration
    r = _run(vehicle, _spec(default_spec, 60.0), "flooding_fwd", 2.0, 299.0)
    assert not r["safe"] and r["t_surface_s"] != r["t_surface_s"]     # NaN: never surfaced


def test_the_hold_is_validated(default_spec):
    s = copy.deepcopy(default_spec)
    s["flooding"].update(afloat_hold_s=60.0, afloat_depth_m=None)
    with pytest.raises(SchemaError, match="afloat_depth_m"):
        check_consistency(s, "x")
    s["flooding"].update(afloat_depth_m=5.0)
    with pytest.raises(SchemaError, match="deeper than"):
        check_consistency(s, "x")
    s["flooding"].update(afloat_depth_m=20.0, must_surface=False)
    with pytest.raises(SchemaError, match="must_surface"):
        check_consistency(s, "x")


def test_the_default_spec_ends_a_flooding_at_the_surface(vehicle, default_spec):
    res = resolve(default_spec, vehicle)
    assert all(sc.afloat is None for n, sc in res.scenarios.items() if n.startswith("flooding"))
