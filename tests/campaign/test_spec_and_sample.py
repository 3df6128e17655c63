"""The campaign spec is validated like the other files; the sampler is determined by (seed, index)
and draws the shares the spec asks for; scenario files are checked against the vehicle."""

from __future__ import annotations

import copy
import math
from collections import Counter
from dataclasses import replace

import pytest
from campaign_records import write_spec

from subeps.hil.scenario import (
    ScenarioError,
    bundled_scenarios,
    check_against_vehicle,
    load_scenario,
    parse_scenario,
    write_scenario,
)
from subeps.sim.schema import SchemaError
from subeps.tools.campaign.sample import sample_run
from subeps.tools.campaign.spec import check_against, load_campaign_spec, spec_digest


def test_default_spec_loads_and_fits_the_vehicle(spec, env) -> None:
    check_against(spec, env)
    assert spec["run"]["eps"] and spec["orders"]["beyond_share"] == 0.3


@pytest.mark.parametrize("changes, needle", [
    ({"orders__beyond_share": "lots"}, "orders.beyond_share"),
    ({"orders__beyond_share": 1.5}, "orders.beyond_share"),
    ({"orders__inside_share": 0.8}, "orders.beyond_share + orders.inside_share"),
    ({"start__speed_kn": [12.0, 4.0]}, "start.speed_kn"),
    ({"casualty__tail_s": 400.0}, "casualty.onset_s_min + casualty.tail_s"),
    ({"verdict__depth_reach": 1.0}, "verdict.'depth_reach'"),
])
def test_bad_spec_values_name_the_file_and_key(tmp_path, changes, needle) -> None:
    p = write_spec(tmp_path / "bad.toml", **changes)
    with pytest.raises(SchemaError) as e:
        load_campaign_spec(p)
    assert "bad.toml" in str(e.value) and needle in str(e.value)


@pytest.mark.parametrize("changes, needle", [
    ({"start__speed_kn": [3.0, 40.0]}, "limits.speed_max_kn"),
    ({"casualty__jam_deg_min": 40.0}, "jam angle"),
    ({"casualty__hole_area_min_m2": 0.5}, "hole"),
])
def test_spec_checked_against_the_vehicle_and_its_soe(tmp_path, env, changes, needle) -> None:
    s = load_campaign_spec(write_spec(tmp_path / "veh.toml", **changes))
    with pytest.raises(SchemaError, match=needle) as e:
        check_against(s, env)
    assert "veh.toml" in str(e.value)


def test_a_run_is_determined_by_seed_and_index(spec, env) -> None:
    a, la = sample_run(spec, env, 7, 42)
    b, lb = sample_run(spec, env, 7, 42)
    assert a == b and la == lb
    assert sample_run(spec, env, 7, 43)[0] != a and sample_run(spec, env, 8, 42)[0] != a
    assert spec_digest(spec) == spec_digest(load_campaign_spec())


def test_samples_draw_the_spec_shares_and_fit_the_vehicle(spec, env, tmp_path) -> None:
    classes, casualties, n = Counter(), 0, 400
    kinds = Counter()
    stern = []
    for i in range(n):
        sc, labels = sample_run(spec, env, 1, i)
        check_against_vehicle(sc)
        u, z = sc.speed_kn, sc.depth_m
        assert env.z_min(u) <= z <= env.z_max(u), (i, u, z)        # the start is in the SOE
        classes.update(lab.split(":")[1] for lab in labels if not lab.startswith("heading"))
        cas = [f for f in sc.faults if f.kind.endswith("_jam") or f.kind == "flooding"]
        assert len(cas) <= 1
        casualties += len(cas)
        kinds.update(f.kind for f in sc.faults)
        if cas and cas[0].kind == "flooding":
            assert cas[0].hole_area_m2 <= env.criteria["hole_area_m2"]
        if cas and cas[0].kind == "stern_plane_jam":
            stern.append(cas[0].angle_deg)
    total = sum(classes.values())
    assert abs(classes["beyond"] / total - spec["orders"]["beyond_share"]) < 0.05
    assert abs(classes["inside"] / total - spec["orders"]["inside_share"]) < 0.05
    assert abs(casualties / n - spec["casualty"]["share"]) < 0.07
    assert {"sensor_bias", "sensor_dropout", "sensor_stuck", "link_loss", "flooding",
            "stern_plane_jam", "sail_plane_jam", "rudder_jam"} <= set(kinds)
    # stern-plane jams both ways (a rise jam is negative), up to the SOE spec's angles
    lo = spec["casualty"]["jam_deg_min"]
    assert min(stern) >= env.criteria["rise_jam_deg"] and max(stern) <= env.criteria["jam_deg"]
    assert sum(a <= -lo for a in stern) > 0.3 * len(stern)
    assert sum(a >= lo for a in stern) > 0.3 * len(stern)
    # every sample survives its own scenario file
    sc, _ = sample_run(spec, env, 1, 5)
    again = write_scenario(sc, tmp_path / "s.toml")
    assert replace(again, path=sc.path, name=sc.name) == sc


def test_beyond_orders_lie_beyond_the_soe_at_the_speed_ordered(spec, env) -> None:
    deep = shallow = steep = 0
    for i in range(300):
        sc, labels = sample_run(spec, env, 3, i)
        for o, lab in zip(sc.orders, labels, strict=True):
            if o.speed_kn == o.speed_kn:
                break                          # the nominal speed moves from here on
            if lab == "depth:beyond":
                below = o.depth_m > env.z_max(sc.speed_kn)
                above = o.depth_m < env.z_min(sc.speed_kn)
                assert below or above, (i, o)
                deep += int(below)
                shallow += int(above)
            if lab == "pitch:beyond":
                assert abs(o.pitch_deg) > env.pitch_max_deg
                steep += 1
    assert deep > 10 and shallow > 3 and steep > 10


# ---- scenario files against the vehicle (hil/scenario.py) -----------------------------------
@pytest.mark.parametrize("raw, key", [
    ({"initial": {"speed_kn": 40.0}}, "initial.speed_kn"),
    ({"initial": {"depth_m": -5.0}}, "initial.depth_m"),
    ({"initial": {"depth_m": 600.0}}, "initial.depth_m"),
    ({"orders": [{"t_s": 1.0, "depth_m": 1000.0}]}, "orders[0].depth_m"),
    ({"orders": [{"t_s": 1.0, "speed_kn": -3.0}]}, "orders[0].speed_kn"),
    ({"orders": [{"t_s": 1.0, "pitch_deg": 120.0}]}, "orders[0].pitch_deg"),
    ({"faults": [{"t_s": 1.0, "kind": "stern_plane_jam", "angle_deg": 60.0}]},
     "faults[0].angle_deg"),
    ({"faults": [{"t_s": 1.0, "kind": "flooding", "hole_area_m2": -1.0, "compartment": "mid"}]},
     "faults[0].hole_area_m2"),
    ({"faults": [{"t_s": 1.0, "kind": "flooding", "hole_area_m2": 0.1, "compartment": "sail"}]},
     "faults[0].compartment"),
    ({"faults": [{"t_s": -1.0, "kind": "link_loss", "duration_s": 1.0}]}, "faults[0].t_s"),
])
def test_scenarios_outside_the_vehicle_are_errors_naming_file_and_key(raw, key) -> None:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(raw, "my.toml")
    assert "my.toml" in str(e.value) and key in str(e.value)


def test_the_40_kn_minus_5_m_scenario_is_refused(tmp_path) -> None:
    p = tmp_path / "fast.toml"
    p.write_text('vehicle = "suboff70"\n[initial]\ndepth_m = -5.0\nspeed_kn = 40.0\n')
    with pytest.raises(ScenarioError, match=r"fast\.toml: initial\.speed_kn = 40 .*20"):
        load_scenario(p)


def test_an_unknown_scenario_name_lists_the_bundled_ones() -> None:
    with pytest.raises(ScenarioError) as e:
        load_scenario("depth_chnage_eps")
    assert "depth_chnage_eps" in str(e.value)
    assert all(name in str(e.value) for name in bundled_scenarios())


def test_sensor_bias_and_stuck_faults_reach_the_plant(tmp_path) -> None:
    from subeps.hil.plant_process import Plant

    raw = {"vehicle": "suboff70", "duration_s": 2.0, "seed": 1,
           "initial": {"depth_m": 100.0, "speed_kn": 8.0},
           "faults": [{"t_s": 0.0, "kind": "sensor_bias", "channel": "depth_m", "value": 4.0,
                       "duration_s": 1.0},
                      {"t_s": 0.0, "kind": "sensor_stuck", "channel": "speed_mps",
                       "duration_s": 5.0}]}
    sc = parse_scenario(raw, "bias.toml")
    assert sc.faults[0].value == 4.0
    again = write_scenario(sc, tmp_path / "bias.toml")
    assert again.faults == sc.faults
    biased = Plant(sc).sensor_frame(0).depth_m
    clean = Plant(replace(sc, faults=())).sensor_frame(0).depth_m
    assert biased - clean == pytest.approx(4.0, abs=1e-9)
    plant = Plant(sc)
    first = plant.sensor_frame(0).speed_mps
    assert plant.sensor_frame(1).speed_mps == first         # stuck: the same value again
    with pytest.raises(ScenarioError, match="value"):
        parse_scenario({"faults": [{"t_s": 0.0, "kind": "sensor_bias", "channel": "depth_m",
                                    "duration_s": 1.0}]}, "nobias.toml")


def test_a_jam_is_not_observable_within_the_plane_feedback_bias() -> None:
    """A jam closer to its command than the largest feedback bias drawn looks like a biased
    working plane: the spec refuses an observability threshold below that bias."""
    from subeps.tools.campaign.spec import _check_consistency

    spec = load_campaign_spec()
    assert spec["verdict"]["jam_observable_deg"] >= math.degrees(
        spec["sensor_faults"]["bias_rad"][1])
    bad = copy.deepcopy(spec)
    bad["verdict"]["jam_observable_deg"] = 2.0
    with pytest.raises(SchemaError, match="jam_observable_deg"):
        _check_consistency(bad, "test spec")
