"""The SOE spec loader: the default spec is complete and bad files fail with clear messages."""

from __future__ import annotations

import math
import re
import tomllib

import pytest

from subeps.sim.schema import SchemaError
from subeps.tools.soe.spec import DEFAULT_SPEC, load_spec, resolve, speed_grid


def _write(tmp_path, text: str):
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def _default_text() -> str:
    return DEFAULT_SPEC.read_text()


def test_default_spec_loads_and_resolves(vehicle):
    spec = load_spec()
    res = resolve(spec, vehicle)
    assert res.limit_depth_m == vehicle.values["limits"]["test_depth_m"] == 300.0
    assert speed_grid(spec) == [float(u) for u in range(2, 21)]
    assert spec["search"]["tolerance_m"] <= 0.5
    assert set(res.scenarios) == {"jam_dive", "flooding", "jam_rise"}
    jd = res.scenarios["jam_dive"]
    assert jd.fault["stern_plane_jam_rad"] == pytest.approx(math.radians(25.0))
    assert jd.recovery["rpm_cmd"] == -vehicle.values["shaft"]["rpm_max"]
    assert jd.recovery["sail_plane_cmd_rad"] == -vehicle.values["sail_plane"]["max_rad"]
    assert jd.recovery["blow_fwd"] == jd.recovery["blow_aft"] == 1.0
    assert res.scenarios["jam_rise"].fault["stern_plane_jam_rad"] < 0
    fl = res.scenarios["flooding"]
    assert fl.fault == {"hole_area_m2_mid": 0.05}
    assert fl.recovery["rpm_cmd"] == vehicle.values["shaft"]["rpm_max"]
    bc = fl.blow_control
    assert (bc.bow, bc.stern) == (("fwd",), ("aft",))       # by the groups' x positions
    assert bc.bow_shut_rad == pytest.approx(math.radians(25.0))
    assert bc.stern_open_rad == bc.stern_vent_rad == pytest.approx(math.radians(15.0))
    assert bc.lead_s == 15.0 and "blow valves steer the pitch" in fl.description
    assert res.scenarios["jam_dive"].blow_control is None


def test_every_value_of_the_default_spec_has_a_reason():
    """Each key = value line is preceded by a comment block (its reason) within its section."""
    lines = _default_text().splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^[a-z_]+\s*=", line) and not line.startswith(("spec_version", "name",
                                                                   "description")):
            j = i - 1
            while j >= 0 and re.match(r"^[a-z_]+\s*=", lines[j]):
                j -= 1          # consecutive keys may share one reason
            assert j >= 0 and lines[j].lstrip().startswith("#"), f"no reason above: {line}"


def test_unknown_key_is_rejected_naming_file_and_key(tmp_path):
    text = _default_text().replace("[flooding]\n", "[flooding]\nhole_diameter_m = 0.25\n")
    p = _write(tmp_path, text)
    with pytest.raises(SchemaError) as e:
        load_spec(p)
    msg = str(e.value)
    assert str(p) in msg and "unknown key" in msg
    assert re.search(r"flooding\.'?hole_diameter_m", msg)
    assert "hole_area_m2" in msg          # says what is allowed


def test_unknown_top_level_key_is_rejected(tmp_path):
    p = _write(tmp_path, "colour = 'blue'\n" + _default_text())
    with pytest.raises(SchemaError, match=r"unknown key 'colour'"):
        load_spec(p)


def test_missing_key_is_rejected(tmp_path):
    text = re.sub(r"\npeak_pitch_deg = 45.0\n", "\n", _default_text())
    with pytest.raises(SchemaError, match=r"missing key criteria\.peak_pitch_deg"):
        load_spec(_write(tmp_path, text))


def test_mistyped_value_is_rejected(tmp_path):
    text = _default_text().replace("crash_stop = true", "crash_stop = 'yes'", 1)
    with pytest.raises(SchemaError, match=r"jam_dive\.crash_stop: expected true/false"):
        load_spec(_write(tmp_path, text))


def test_out_of_range_and_bad_choice_are_rejected(tmp_path):
    text = _default_text().replace("peak_pitch_deg = 45.0", "peak_pitch_deg = 120.0")
    with pytest.raises(SchemaError, match=r"criteria\.peak_pitch_deg.*outside"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace('sail_planes = "full_rise"', 'sail_planes = "up"')
    with pytest.raises(SchemaError, match=r"jam_dive\.sail_planes.*one of"):
        load_spec(_write(tmp_path, text))


def test_vehicle_names_are_checked_when_resolved(tmp_path, vehicle):
    text = _default_text().replace('compartment = "mid"', 'compartment = "galley"')
    spec = load_spec(_write(tmp_path, text))
    with pytest.raises(SchemaError, match=r"galley.*compartments are"):
        resolve(spec, vehicle)
    text = _default_text().replace('blow = "all"', 'blow = "fwd, middle"', 1)
    spec = load_spec(_write(tmp_path, text))
    with pytest.raises(SchemaError, match=r"unknown MBT group.*middle"):
        resolve(spec, vehicle)


def test_inconsistent_spec_is_rejected(tmp_path):
    text = _default_text().replace("max_kn = 20.0", "max_kn = 1.0", 1)
    with pytest.raises(SchemaError, match=r"speeds\.max_kn"):
        load_spec(_write(tmp_path, text))


def test_limit_depth_can_be_set(tmp_path, vehicle):
    text = _default_text().replace("peak_pitch_deg = 45.0",
                                   "peak_pitch_deg = 45.0\nlimit_depth_m = 250.0")
    res = resolve(load_spec(_write(tmp_path, text)), vehicle)
    assert res.limit_depth_m == 250.0
    assert res.deep_grid()[-1] == 250.0


def test_default_spec_is_valid_toml_with_version():
    raw = tomllib.loads(_default_text())
    assert raw["spec_version"] == 1


def test_blow_control_keys_are_checked(tmp_path, vehicle):
    text = re.sub(r"\nvent_bow_above_deg = 35.0\n", "\n", _default_text())
    with pytest.raises(SchemaError, match=r"blow_control needs flooding\.vent_bow_above_deg"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace("vent_stern_below_deg = 15.0", "vent_stern_below_deg = 20.0")
    with pytest.raises(SchemaError, match=r"vent_stern_below_deg must not be above"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace("vent_bow_above_deg = 35.0", "vent_bow_above_deg = 20.0")
    with pytest.raises(SchemaError, match=r"vent_bow_above_deg must not be below"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace("blow_control = true", "blow_control = false")
    assert resolve(load_spec(_write(tmp_path, text)), vehicle).scenarios[
        "flooding"].blow_control is None
    text = _default_text().replace('blow = "all"\nplanes', 'blow = "fwd"\nplanes')
    fl = resolve(load_spec(_write(tmp_path, text)), vehicle).scenarios["flooding"]
    assert (fl.blow_control.bow, fl.blow_control.stern) == (("fwd",), ())
