"""Scenario files: strict validation (unknown keys name file and key), bundled ones load."""

from __future__ import annotations

import math

import pytest

from subeps.hil.scenario import SCENARIO_DIR, ScenarioError, load_scenario, parse_scenario


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_bundled_scenarios_load(path) -> None:
    sc = load_scenario(path)
    assert sc.steps > 0 and sc.link in ("mavlink", "can", "inproc")
    assert sc.description


def test_bundled_name_and_fields() -> None:
    sc = load_scenario("jam_at_speed")
    assert sc.faults[0].kind == "stern_plane_jam" and sc.faults[0].angle_deg == 20.0
    assert sc.lockstep and sc.rate_hz == 20.0 and not sc.eps
    o = load_scenario("depth_change_eps").orders[0]
    assert o.depth_m == 250.0 and o.speed_kn == 18.0 and math.isnan(o.heading_deg)


@pytest.mark.parametrize("raw, key", [
    ({"vehicel": "suboff70"}, "'vehicel'"),
    ({"initial": {"depth": 10.0}}, "initial.'depth'"),
    ({"orders": [{"t_s": 1.0, "depth_m": 10.0, "rudder": 1.0}]}, "orders[0].'rudder'"),
    ({"faults": [{"t_s": 1.0, "kind": "link_loss", "duration_s": 1.0, "x": 1}]},
     "faults[0].'x'"),
])
def test_unknown_keys_rejected(raw, key) -> None:
    with pytest.raises(ScenarioError) as e:
        parse_scenario(raw, "my.toml")
    assert "my.toml" in str(e.value) and key in str(e.value)


@pytest.mark.parametrize("raw", [
    {"link": "serial"},
    {"duration_s": "long"},
    {"eps": 1},
    {"faults": [{"t_s": 1.0, "kind": "meteor"}]},
    {"faults": [{"t_s": 1.0, "kind": "flooding", "hole_area_m2": 0.1}]},
    {"faults": [{"t_s": 1.0, "kind": "flooding", "hole_area_m2": 0.1, "compartment": "sail"}]},
    {"faults": [{"t_s": 1.0, "kind": "sensor_dropout", "channel": "sonar", "duration_s": 1}]},
    {"orders": [{"t_s": 1.0}]},
])
def test_invalid_values_rejected(raw) -> None:
    with pytest.raises(ScenarioError, match="my.toml"):
        parse_scenario(raw, "my.toml")


def test_unknown_key_in_file(tmp_path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('vehicle = "suboff70"\nspeed = 3\n')
    with pytest.raises(ScenarioError, match=r"bad\.toml.*'speed'"):
        load_scenario(p)


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.toml")), ids=lambda p: p.stem)
def test_to_toml_round_trips(path, tmp_path) -> None:
    from dataclasses import replace

    from subeps.hil.scenario import write_scenario

    sc = load_scenario(path)
    again = write_scenario(sc, tmp_path / path.name)
    assert replace(again, path=sc.path) == sc


def test_signing_key_path_is_relative_to_the_scenario(tmp_path) -> None:
    from subeps.hil.scenario import write_scenario

    p = tmp_path / "signed.toml"
    p.write_text('gcs_signing_key = "keys/gcs.key"\n')
    sc = load_scenario(p)
    assert sc.signing_key_path == tmp_path / "keys" / "gcs.key"
    (tmp_path / "other").mkdir()
    moved = write_scenario(sc, tmp_path / "other" / "signed.toml")
    assert moved.signing_key_path == (tmp_path / "keys" / "gcs.key").resolve()
    assert load_scenario(SCENARIO_DIR / "jam_at_speed.toml").signing_key_path is None
