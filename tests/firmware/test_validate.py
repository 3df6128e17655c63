"""Sensor frame validation: each rejection reason, held values, staleness, counters, table."""

import math

import numpy as np
import pytest

from subeps.firmware_py import validate as V
from subeps.firmware_py.record import ParameterError
from subeps.firmware_py.signals import SENSOR, SNS

GOOD = SENSOR.new(0.0)[0]
GOOD["depth_m"], GOOD["yaw_rad"], GOOD["speed_mps"], GOOD["shaft_rpm"] = 100.0, 1.0, 5.0, 33.0
GOOD["mbt_fwd_water_frac"] = GOOD["mbt_aft_water_frac"] = 1.0
GOOD["hp_air_bar"] = 250.0
GOOD_VEC = np.array(GOOD.tolist())


def frame(**kw) -> np.ndarray:
    f = GOOD_VEC.copy()
    for k, x in kw.items():
        f[getattr(SNS, k)] = x
    return f


def make(path=None, stuck_check: bool = False):
    """Validator records from the table; the tests of the other reasons feed one constant frame
    over seconds, so the stuck check (a value repeated exactly, its own test) is off unless
    asked for."""
    p, s = V.PARAMS.new(), V.STATE.new()
    V.load_params(p[0], path)
    if not stuck_check:
        p[0]["stuck_s"][:] = 0.0
    return s[0], p[0]


@pytest.fixture
def v():
    s, p = make()
    assert V.validate(s, p, GOOD_VEC.copy(), 0.0, 0.0) == 0
    return s, p


@pytest.mark.parametrize("bad,bit,reason", [
    (math.nan, V.NONFINITE, "nonfinite"), (math.inf, V.NONFINITE, "nonfinite"),
    (-math.inf, V.NONFINITE, "nonfinite"), (1000.0, V.OUT_OF_RANGE, "out_of_range"),
    (-20.0, V.OUT_OF_RANGE, "out_of_range"), (130.0, V.JUMP, "jump")])
def test_rejects_and_counts_each_reason_holding_the_last_good_value(v, bad, bit, reason):
    s, p = v
    status = V.validate(s, p, frame(depth_m=bad), 0.1, 0.1)
    assert status & bit and s["field_status"][SNS.depth_m] == bit
    assert s["held"][SNS.depth_m] == 100.0                       # last good value held
    assert s["held"][SNS.yaw_rad] == 1.0                          # the others still update
    counts = V.counts(s)
    assert counts["depth_m"][reason] == 1 and sum(counts["depth_m"].values()) == 1
    assert counts["frame"]["rejected_frames"] == 1 and counts["frame"]["valid_frames"] == 1


def test_jump_check_allows_what_time_allows(v):
    s, p = v
    # 15 m/s max rate + 0.5 m noise: +1 m in 0.02 s is a jump, +1 m after 1 s is not
    assert V.validate(s, p, frame(depth_m=101.0), 0.02, 0.02) & V.JUMP
    assert V.validate(s, p, frame(depth_m=101.0), 1.0, 1.0) == 0
    assert s["held"][SNS.depth_m] == 101.0


def test_heading_jump_is_taken_modulo_two_pi(v):
    s, p = v
    assert V.validate(s, p, frame(yaw_rad=math.pi - 0.01), 5.0, 5.0) == 0
    assert V.validate(s, p, frame(yaw_rad=-math.pi + 0.01), 5.02, 5.02) == 0   # 0.02 rad


def test_staleness_per_field_and_per_frame(v):
    s, p = v
    assert V.validate(s, p, GOOD_VEC, 0.0, 0.4) == 0      # same timestamp: old frame, no fault
    status = V.validate(s, p, GOOD_VEC, 0.0, 0.6)
    assert status & V.FRAME_STALE and np.all(s["field_status"] & V.STALE)
    V.validate(s, p, GOOD_VEC, 0.0, 0.7)
    assert V.counts(s)["frame"]["stale_events"] == 1
    assert all(V.counts(s)[f]["stale"] == 1 for f in SENSOR.names)
    assert V.validate(s, p, GOOD_VEC, 0.8, 0.8) == 0          # a fresh frame clears it
    for k in range(1, 40):                                     # one required field fails
        t = 0.8 + 0.02 * k
        status = V.validate(s, p, frame(speed_mps=math.nan), t, t)
    assert status & V.FRAME_STALE and s["field_status"][SNS.speed_mps] & V.STALE
    assert not s["field_status"][SNS.depth_m] & V.STALE
    assert s["held"][SNS.speed_mps] == 5.0


def test_an_optional_field_going_stale_marks_only_itself(v):
    """The INS/DVL velocity is optional: its loss is the navigation filter's business (it
    falls back to the depth gauge), not the stale-sensor failsafe."""
    s, p = v
    for k in range(1, 40):
        t = 0.02 * k
        status = V.validate(s, p, frame(w_mps=math.nan, v_mps=math.nan), t, t)
    assert status == 0
    assert s["optional_status"] & V.STALE
    assert not V.usable(s, SNS.w_mps) and V.usable(s, SNS.depth_m)


def test_never_valid_is_stale_and_time_regression_is_refused():
    s, p = make()
    assert V.validate(s, p, frame(depth_m=math.nan), 0.0, 0.0) & V.FRAME_STALE
    assert math.isnan(s["held"][SNS.depth_m]) and s["held"][SNS.yaw_rad] == 1.0
    assert V.validate(s, p, GOOD_VEC, 1.0, 1.0) == 0
    status = V.validate(s, p, frame(depth_m=50.0), 0.5, 1.02)
    assert status & V.TIME_REGRESSION and s["held"][SNS.depth_m] == 100.0
    assert V.validate(s, p, GOOD_VEC, math.nan, 1.04) & V.TIME_REGRESSION
    assert V.counts(s)["frame"]["time_regressions"] == 2


def test_wrong_vector_length_and_bad_clock_never_raise(v):
    s, p = v
    assert V.validate(s, p, np.zeros(3), 1.0, 1.0) & V.MALFORMED
    assert V.counts(s)["frame"]["malformed"] == 1
    assert V.validate(s, p, GOOD_VEC, 1.0, math.nan) & V.FRAME_STALE


def test_ranges_are_data_with_sources(tmp_path):
    text = V.SENSOR_LIMITS_PATH.read_text()
    assert text.count("source =") >= len(SENSOR.names)
    custom = tmp_path / "limits.toml"
    custom.write_text(text.replace("max = 450.0", "max = 120.0"))
    s, p = make(custom)
    V.validate(s, p, GOOD_VEC, 0.0, 0.0)
    assert V.validate(s, p, frame(depth_m=121.0), 1.0, 1.0) & V.OUT_OF_RANGE
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("[fields.w_mps]", "[fields.sonar_m]"))
    with pytest.raises(ParameterError, match="unknown.*sonar_m.*missing.*w_mps"):
        make(bad)
    wrong = tmp_path / "unit.toml"
    wrong.write_text(text.replace('unit = "m/s"\nmin = -5.0\nmax = 15.0', 'unit = "kn"\n'
                                  'min = -5.0\nmax = 15.0', 1))
    with pytest.raises(ParameterError, match="speed_mps.unit"):
        make(wrong)


def test_a_value_repeated_exactly_is_a_stuck_sensor_and_goes_stale():
    """A live sensor's noise never repeats itself for 0.5 s: a depth gauge frozen at one value
    is not taken after 0.5 s and goes stale 0.5 s later (the stale-sensor failsafe), while the
    others, changing, stay good; the ballast gauges, which rest on their stops, are not checked."""
    s, p = make(stuck_check=True)
    assert V.validate(s, p, GOOD_VEC.copy(), 0.0, 0.0) == 0
    rng = np.random.default_rng(0)
    status = []
    for k in range(1, 31):                      # 1.5 s at 20 Hz
        f = GOOD_VEC + 1e-3 * rng.standard_normal(GOOD_VEC.size)
        f[SNS.depth_m] = 100.0                  # stuck
        f[SNS.mbt_fwd_water_frac] = 1.0         # on its stop
        status.append(V.validate(s, p, f, 0.05 * k, 0.05 * k))
    fs = s["field_status"]
    assert fs[SNS.depth_m] & V.STUCK and fs[SNS.depth_m] & V.STALE
    assert status[9] == 0 and status[11] & V.STUCK     # 0.5 s of repeats, then stuck
    assert status[-1] & V.STALE
    assert fs[SNS.pitch_rad] == 0 and fs[SNS.mbt_fwd_water_frac] == 0
    assert V.counts(s)["depth_m"]["stuck"] >= 1
    f = GOOD_VEC + 1e-3 * rng.standard_normal(GOOD_VEC.size)   # it moves again: good again
    V.validate(s, p, f, 1.6, 1.6)
    assert s["field_status"][SNS.depth_m] == 0
