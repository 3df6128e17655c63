"""The robust SOE: seeded draws, perturbed models, the order statistic, and a robust boundary
that lies inside the nominal one and moves out to it as the uncertainty shrinks to zero."""

from __future__ import annotations

import numpy as np
import pytest
from soe_specs import coarse, with_overrides

from subeps.sim import casualty as C
from subeps.tools.soe.robust import (
    draws,
    order_statistic,
    perturbation_keys,
    perturbed_spec,
    perturbed_vehicle,
    robust_sweep,
    scaled,
)
from subeps.tools.soe.spec import JAMS, SECTIONS
from subeps.tools.soe.sweep import InProcessExecutor, _NoBar, _run_chunks, sweep


def test_draws_are_seeded_and_follow_their_distributions(default_spec):
    a, b = draws(default_spec, 300), draws(default_spec, 300)
    assert a == b                                            # the seed fixes every draw
    other = with_overrides(default_spec, robust__seed=default_spec["robust"]["seed"] + 1)
    assert draws(other, 300) != a
    assert draws(default_spec, 10) == a[:10]                 # more samples extend, not reshuffle
    sd = default_spec["robust"]["truncate_sd"]
    for target, key, p in perturbation_keys(default_spec):
        f = np.array([d[f"{target}:{key}"] for d in a])
        if p["distribution"] == "normal":
            assert np.all(np.abs(f - 1.0) <= sd * p["rel_sd"] + 1e-12)
            assert abs(f.mean() - 1.0) < 0.25 * p["rel_sd"]
            assert abs(f.std() - p["rel_sd"]) < 0.2 * p["rel_sd"]
        else:
            assert np.all((f >= 1.0 + p["rel_low"]) & (f <= 1.0 + p["rel_high"]))
    zero = draws(scaled(default_spec, 0.0), 5)
    assert all(v == 1.0 for d in zero for v in d.values())


def test_a_sample_is_the_vehicle_file_and_spec_times_its_factors(vehicle, default_spec):
    f = draws(default_spec, 1)[0]
    pv = perturbed_vehicle(vehicle, f)
    assert pv.values["hydro"]["Z_w"] == vehicle.values["hydro"]["Z_w"] * f["vehicle:hydro.Z_w"]
    assert pv.values["sail_plane"]["Z_db"] == (vehicle.values["sail_plane"]["Z_db"]
                                               * f["vehicle:sail_plane.Z_db"])
    for t, t0 in zip(pv.values["mbt"], vehicle.values["mbt"], strict=True):
        assert t["bank_pressure_pa"] == t0["bank_pressure_pa"] * f["vehicle:mbt.bank_pressure_pa"]
    assert pv.sha256 == vehicle.sha256                        # the file it comes from
    assert C.vehicle_key(pv) != C.vehicle_key(vehicle)        # ... but its own trims
    assert not np.array_equal(C.level_start(pv, 10.0, 100.0)[1],
                              C.level_start(vehicle, 10.0, 100.0)[1])
    ps = perturbed_spec(default_spec, f)
    for sec in SECTIONS:
        assert ps[sec]["detection_delay_s"] == pytest.approx(
            default_spec[sec]["detection_delay_s"] * f["spec:casualties.detection_delay_s"])
        assert ps[sec]["reaction_delay_s"] == default_spec[sec]["reaction_delay_s"]
    assert ps["flooding"]["hole_area_m2"] == pytest.approx(
        0.05 * f["spec:flooding.hole_area_m2"])
    assert default_spec["flooding"]["hole_area_m2"] == 0.05   # the spec itself is untouched


def test_order_statistic_is_a_lower_tolerance_bound():
    k, conf, met = order_statistic(200, 0.95, 0.9)
    assert (k, met) == (6, True) and 0.9 <= conf < 0.95
    assert order_statistic(200, 0.95, 0.9)[1] > order_statistic(200, 0.95, 0.9)[1] - 1e-12
    k, conf, met = order_statistic(59, 0.95, 0.95)           # Wilks: 59 samples for 95/95
    assert (k, met) == (1, True) and conf == pytest.approx(1 - 0.95 ** 59)
    k, conf, met = order_statistic(10, 0.95, 0.9)
    assert (k, met) == (1, False) and conf == pytest.approx(1 - 0.95 ** 10)


@pytest.fixture(scope="module")
def small(vehicle, default_spec):
    """Two speeds (flooding-limited 4 kn, jam-to-rise-limited 16 kn), the casualties that
    limit there, a coarse grid; the nominal once."""
    spec = coarse(default_spec, only=("flooding", "jam_rise", "sail_jam_rise"),
                  speeds=(4.0, 16.0, 12.0), flooding__compartments="fwd, aft",
                  search__tolerance_m=1.0, search__coarse_step_m=20.0)
    nominal = sweep(spec, vehicle, progress=False, record_every=0)["results"]
    return spec, nominal


def _robust(spec, vehicle, nominal, samples, scale):
    s = scaled(spec, scale)
    return robust_sweep(s, vehicle, nominal, samples,
                        lambda calls: _run_chunks(InProcessExecutor(), calls, _NoBar(), None))


def test_robust_boundary_lies_inside_the_nominal_and_moves_out_as_uncertainty_shrinks(
        vehicle, small):
    spec, nominal = small
    tol = spec["search"]["tolerance_m"]
    rob = {scale: _robust(spec, vehicle, nominal, 5, scale) for scale in (1.0, 0.5, 0.0)}
    for i, r in enumerate(nominal):
        deep = [rob[s]["z_max_m"][i] for s in (1.0, 0.5, 0.0)]
        shallow = [rob[s]["z_min_m"][i] for s in (1.0, 0.5, 0.0)]
        assert all(z is not None for z in deep + shallow)
        assert deep[2] == r["z_max_m"] and shallow[2] == r["z_min_m"]     # equal at zero
        assert deep[0] <= deep[1] + tol and deep[1] <= deep[2]            # out as it shrinks
        assert shallow[0] >= shallow[1] - tol and shallow[1] >= shallow[2]
        assert rob[1.0]["z_max_m"][i] < r["z_max_m"] - 2.0      # and the spread costs depth
    assert rob[0.0]["limiting_casualty"] == [r["limiting_casualty"] for r in nominal]
    assert rob[0.0]["share_unsafe_at_nominal_z_max"] == [0.0, 0.0]
    k = rob[1.0]["order_statistic"]
    assert (k, rob[1.0]["confidence_met"]) == (1, False)      # 5 samples: a weak bound
    assert max(rob[1.0]["share_unsafe_at_nominal_z_max"]) > 0.0


def test_the_robust_edge_is_the_order_statistic_of_the_samples(vehicle, small):
    """Checked directly, without the search's shortcuts (no depth shift, no implied verdicts):
    at the robust deep boundary fewer than k samples are unsafe, one tolerance deeper at least
    k are (where it lies above the nominal)."""
    from subeps.tools.soe.boundary import Casualty
    from subeps.tools.soe.robust import search_plan
    from subeps.tools.soe.spec import resolve

    spec, nominal = small
    n = 5
    rob = _robust(spec, vehicle, nominal, n, 1.0)
    k, tol = rob["order_statistic"], spec["search"]["tolerance_m"]
    plan = search_plan(spec, vehicle, nominal)
    fs = draws(spec, n)
    for i, r in enumerate(nominal):
        u, z = r["speed_kn"], rob["z_max_m"][i]
        depths = [z] + ([z + tol] if z + tol <= r["z_max_m"] else [])
        unsafe = {d: 0 for d in depths}
        for f in fs:
            pv = perturbed_vehicle(vehicle, f)
            res = resolve(perturbed_spec(spec, f), pv)
            for d in depths:
                ok = True
                for name in plan["sides"][i]["deep"]:
                    c = Casualty(pv, res, name)
                    c.shift = False
                    ok = ok and bool(c.evaluate([(u, d)])[0])
                unsafe[d] += not ok
        assert unsafe[z] < k, (u, z, unsafe)
        if len(depths) > 1:
            assert unsafe[z + tol] >= k, (u, z, unsafe)
        assert rob["limiting_casualty"][i] in plan["sides"][i]["deep"]
    assert {n for n in resolve(spec, vehicle).scenarios if n in JAMS} == {"jam_rise",
                                                                          "sail_jam_rise"}
