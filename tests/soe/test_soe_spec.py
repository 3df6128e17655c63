"""The SOE spec loader: the default spec is complete and bad files fail with clear messages."""

from __future__ import annotations

import math
import re
import tomllib

import pytest

from subeps.firmware_py.signals import KNOT_MPS
from subeps.sim.schema import SchemaError
from subeps.tools.soe.robust import check_keys
from subeps.tools.soe.spec import DEFAULT_SPEC, JAMS, load_spec, resolve, speed_grid

CASUALTIES = {"jam_dive", "jam_rise", "sail_jam_dive", "sail_jam_rise", "rudder_jam",
              "flooding_fwd", "flooding_mid", "flooding_aft"}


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
    assert set(res.scenarios) == CASUALTIES            # every compartment, every surface
    assert res.depth_grid()[0] == spec["limits"]["floor_m"] and res.depth_grid()[-1] == 300.0
    jd = res.scenarios["jam_dive"]
    assert jd.fault["stern_plane_jam_rad"] == pytest.approx(math.radians(25.0))
    assert jd.recovery["rpm_cmd"] == -vehicle.values["shaft"]["rpm_max"]
    assert jd.recovery["sail_plane_cmd_rad"] == -vehicle.values["sail_plane"]["max_rad"]
    assert jd.recovery["blow_fwd"] == jd.recovery["blow_aft"] == 1.0
    assert jd.stop_shaft_above_m == 20.0 and jd.stop_shaft_below_mps is None
    jr = res.scenarios["jam_rise"]
    assert jr.fault["stern_plane_jam_rad"] < 0 and jr.depth_hold.planes == ("sail_plane",)
    assert jr.stop_shaft_below_mps == KNOT_MPS
    for name in ("sail_jam_dive", "sail_jam_rise"):
        s = res.scenarios[name]
        assert s.fault["sail_plane_jammed"] == 1.0 and "rpm_cmd" not in s.recovery
        assert s.depth_hold.planes == ("stern_plane",)
    rj = res.scenarios["rudder_jam"]
    assert rj.fault["rudder_jam_rad"] == pytest.approx(math.radians(30.0))
    assert rj.recovery["rpm_cmd"] == 0.0
    for comp in ("fwd", "mid", "aft"):
        fl = res.scenarios[f"flooding_{comp}"]
        assert fl.fault == {f"hole_area_m2_{comp}": 0.05}
        assert fl.recovery["rpm_cmd"] == vehicle.values["shaft"]["rpm_max"]
        bc = fl.blow_control                 # one recovery for every compartment
        assert (bc.bow, bc.stern) == (("fwd",), ("aft",))
        assert bc == res.scenarios["flooding_mid"].blow_control
    judges = res.judges
    assert judges["jam_rise"].broach and judges["sail_jam_rise"].broach
    assert not judges["jam_dive"].broach and judges["flooding_aft"].must_surface
    assert all(j.check_pitch and j.check_heel for j in judges.values())
    assert res.peak_heel_rad == pytest.approx(math.radians(30.0))


def test_every_value_of_the_default_spec_has_a_reason():
    """Each key = value line is preceded by a comment block (its reason) within its section."""
    lines = _default_text().splitlines()
    for i, line in enumerate(lines):
        if re.match(r"^[a-z_]+\s*=", line) and not line.startswith(("spec_version", "name",
                                                                   "description")):
            j = i - 1
            while j >= 0 and re.match(r"^[a-z_]+\s*=", lines[j]):
                j -= 1          # consecutive keys may share one reason
            assert j >= 0 and lines[j].lstrip().startswith(("#", "[[")), \
                f"no reason above: {line}"


def test_every_perturbation_has_a_source(vehicle):
    spec = load_spec()
    perts = spec["robust"]["perturbation"]
    assert perts and all(p["source"] for p in perts)
    assert any("Roddy 1990" in p["source"] and "static" in p["source"] for p in perts)
    assert any("Roddy 1990" in p["source"] and "rotary" in p["source"] for p in perts)
    check_keys(spec, vehicle)


def test_an_old_spec_version_is_refused(tmp_path):
    text = _default_text().replace("spec_version = 2", "spec_version = 1")
    with pytest.raises(SchemaError, match=r"spec_version 1 is not supported.*spec_version 2"):
        load_spec(_write(tmp_path, text))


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
    text = re.sub(r"\npeak_heel_deg = 30.0\n", "\n", _default_text())
    with pytest.raises(SchemaError, match=r"missing key criteria\.peak_heel_deg"):
        load_spec(_write(tmp_path, text))


def test_mistyped_value_is_rejected(tmp_path):
    text = _default_text().replace('broach = true', "broach = 'yes'", 1)
    with pytest.raises(SchemaError, match=r"jam_rise\.broach: expected true/false"):
        load_spec(_write(tmp_path, text))


def test_out_of_range_and_bad_choice_are_rejected(tmp_path):
    text = _default_text().replace("peak_pitch_deg = 45.0", "peak_pitch_deg = 120.0")
    with pytest.raises(SchemaError, match=r"criteria\.peak_pitch_deg.*outside"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace('sail_planes = "full_rise"', 'sail_planes = "up"')
    with pytest.raises(SchemaError, match=r"jam_dive\.sail_planes.*one of"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace('surface = "rudder"', 'surface = "bow_thruster"')
    with pytest.raises(SchemaError, match=r"rudder_jam\.surface.*one of"):
        load_spec(_write(tmp_path, text))


def test_vehicle_names_are_checked_when_resolved(tmp_path, vehicle):
    text = _default_text().replace('compartments = "all"', 'compartments = "fwd, galley"')
    spec = load_spec(_write(tmp_path, text))
    with pytest.raises(SchemaError, match=r"galley.*compartments are"):
        resolve(spec, vehicle)
    text = _default_text().replace('blow = "all"', 'blow = "fwd, middle"', 1)
    spec = load_spec(_write(tmp_path, text))
    with pytest.raises(SchemaError, match=r"unknown MBT group.*middle"):
        resolve(spec, vehicle)
    text = _default_text().replace('compartments = "all"', 'compartments = "aft"')
    res = resolve(load_spec(_write(tmp_path, text)), vehicle)
    assert [n for n in res.scenarios if n.startswith("flooding")] == ["flooding_aft"]


def test_inconsistent_spec_is_rejected(tmp_path):
    text = _default_text().replace("max_kn = 20.0", "max_kn = 1.0", 1)
    with pytest.raises(SchemaError, match=r"speeds\.max_kn"):
        load_spec(_write(tmp_path, text))
    # a crash stop has an end
    text = _default_text().replace("stop_shaft_above_m = 20.0\n", "")
    with pytest.raises(SchemaError, match=r"jam_dive\.shaft = 'crash_stop' needs"):
        load_spec(_write(tmp_path, text))
    # the jammed surface cannot be ordered
    text = _default_text().replace('surface = "sail_plane"\njam_deg = 25.0',
                                   'surface = "sail_plane"\njam_deg = 25.0\n'
                                   'sail_planes = "full_rise"')
    with pytest.raises(SchemaError, match=r"sail_jam_dive\.sail_planes orders the jammed"):
        load_spec(_write(tmp_path, text))


def test_limit_depth_can_be_set(tmp_path, vehicle):
    text = _default_text().replace("peak_pitch_deg = 45.0",
                                   "peak_pitch_deg = 45.0\nlimit_depth_m = 250.0")
    res = resolve(load_spec(_write(tmp_path, text)), vehicle)
    assert res.limit_depth_m == 250.0
    assert res.depth_grid()[-1] == 250.0


@pytest.mark.parametrize("section,line,key", [
    ("criteria", "limit_depth_m = 451.0", r"criteria\.limit_depth_m = 451 m is past suboff70's "
                                          r"collapse depth \(limits\.collapse_depth_m = 450 m in "
                                          r".*suboff70\.toml\)"),
    ("limits", "speed_max_kn = 25.0", r"limits\.speed_max_kn = 25 kn is beyond suboff70's "
                                      r"maximum speed \(limits\.speed_max_kn = 20 kn in "
                                      r".*suboff70\.toml\)"),
    ("speeds", "max_kn = 22.0", r"speeds\.max_kn = 22 kn is beyond suboff70's maximum speed"),
])
def test_a_spec_beyond_the_vehicle_is_an_error_naming_file_and_key(tmp_path, vehicle, section,
                                                                   line, key):
    text = _default_text()
    if section == "speeds":
        text = text.replace("max_kn = 20.0", line, 1)
    else:
        text = text.replace(f"[{section}]\n", f"[{section}]\n{line}\n", 1)
    path = _write(tmp_path, text)
    spec = load_spec(path)
    with pytest.raises(SchemaError, match=re.escape(str(path)) + ": " + key):
        resolve(spec, vehicle, str(path))
    at_limit = text.replace("451.0", "450.0").replace("25.0", "20.0").replace("22.0", "20.0")
    resolve(load_spec(_write(tmp_path, at_limit)), vehicle, str(path))   # the limit itself is ok


def test_default_spec_is_valid_toml_with_version():
    raw = tomllib.loads(_default_text())
    assert raw["spec_version"] == 2
    assert set(JAMS) <= set(raw)


def test_blow_control_keys_are_checked(tmp_path, vehicle):
    text = re.sub(r"\nvent_bow_above_deg = 35.0\n", "\n", _default_text())
    with pytest.raises(SchemaError, match=r"blow_control needs flooding\.vent_bow_above_deg"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace("vent_stern_below_deg = 15.0", "vent_stern_below_deg = 20.0")
    with pytest.raises(SchemaError, match=r"vent_stern_below_deg must not be above"):
        load_spec(_write(tmp_path, text))
    text = _default_text().replace("blow_control = true", "blow_control = false")
    assert resolve(load_spec(_write(tmp_path, text)), vehicle).scenarios[
        "flooding_mid"].blow_control is None


def test_perturbation_keys_are_checked(tmp_path, vehicle):
    text = _default_text().replace('keys = "crossflow.C_d"', 'keys = "crossflow.C_x"')
    with pytest.raises(SchemaError, match=r"robust\.perturbation.*'crossflow\.C_x'.*not a "
                                          r"number of vehicle suboff70"):
        check_keys(load_spec(_write(tmp_path, text)), vehicle)
    text = _default_text().replace('keys = "flooding.hole_area_m2"', 'keys = "flooding.planes"')
    with pytest.raises(SchemaError, match=r"allowed spec keys"):
        check_keys(load_spec(_write(tmp_path, text)), vehicle)
    text = _default_text().replace("rel_sd = 0.045", "rel_sd = 0.4")
    with pytest.raises(SchemaError, match=r"flips the sign"):
        check_keys(load_spec(_write(tmp_path, text)), vehicle)
    text = _default_text().replace("rel_low = -0.08\n", "")
    with pytest.raises(SchemaError, match=r"uniform distribution needs rel_low"):
        load_spec(_write(tmp_path, text))
