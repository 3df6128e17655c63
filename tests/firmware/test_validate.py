"""Sensor frame validation: each rejection reason, held values, staleness, counters, table."""

import math

import numpy as np
import pytest

from subeps.firmware_py.validate import (
    FRAME_STALE,
    JUMP,
    MALFORMED,
    NONFINITE,
    OUT_OF_RANGE,
    STALE,
    TIME_REGRESSION,
    SensorValidator,
    load_sensor_limits,
)

FIELDS = ("depth", "pitch", "heading", "speed")
GOOD = np.array([100.0, 0.05, 1.0, 5.0])


@pytest.fixture
def v():
    val = SensorValidator(FIELDS)
    assert val.validate(GOOD.copy(), 0.0, 0.0) == 0
    return val


def frame(**kw) -> np.ndarray:
    f = GOOD.copy()
    for k, x in kw.items():
        f[FIELDS.index(k)] = x
    return f


@pytest.mark.parametrize("bad,bit,reason", [
    (math.nan, NONFINITE, "nonfinite"), (math.inf, NONFINITE, "nonfinite"),
    (-math.inf, NONFINITE, "nonfinite"), (1000.0, OUT_OF_RANGE, "out_of_range"),
    (-20.0, OUT_OF_RANGE, "out_of_range"), (130.0, JUMP, "jump")])
def test_rejects_and_counts_each_reason_holding_the_last_good_value(v, bad, bit, reason):
    status = v.validate(frame(depth=bad), 0.1, 0.1)
    assert status & bit and v.field_status[0] == bit
    assert v.held[0] == 100.0  # last good value held
    assert v.held[1:].tolist() == GOOD[1:].tolist()  # the other fields still update
    counts = v.counts()
    assert counts["depth"][reason] == 1
    assert sum(counts["depth"].values()) == 1
    assert counts["frame"]["rejected_frames"] == 1 and counts["frame"]["valid_frames"] == 1


def test_jump_check_allows_what_time_allows(v):
    # 15 m/s max rate + 0.5 m noise: +1 m in 0.02 s is a jump, +1 m after 1 s is not
    assert v.validate(frame(depth=101.0), 0.02, 0.02) & JUMP
    assert v.validate(frame(depth=101.0), 1.0, 1.0) == 0
    assert v.held[0] == 101.0


def test_heading_jump_is_taken_modulo_two_pi(v):
    f = frame(heading=math.pi - 0.01)
    assert v.validate(f, 5.0, 5.0) == 0
    f = frame(heading=-math.pi + 0.01)  # 0.02 rad across the wrap, not 6.26 rad
    assert v.validate(f, 5.02, 5.02) == 0


def test_staleness_per_field_and_per_frame(v):
    # no new frame for longer than the timeout: everything stale, counted once
    assert v.validate(GOOD, 0.0, 0.4) == 0  # same timestamp: an old frame, not a fault
    status = v.validate(GOOD, 0.0, 0.6)
    assert status & FRAME_STALE and np.all(v.field_status & STALE)
    v.validate(GOOD, 0.0, 0.7)
    assert v.counts()["frame"]["stale_events"] == 1
    assert all(v.counts()[f]["stale"] == 1 for f in FIELDS)
    # a fresh frame clears it
    assert v.validate(GOOD, 0.8, 0.8) == 0
    # one field failing for longer than the timeout: that field and the frame go stale
    for k in range(1, 40):
        t = 0.8 + 0.02 * k
        status = v.validate(frame(speed=math.nan), t, t)
    assert status & FRAME_STALE and v.field_status[3] & STALE
    assert not v.field_status[0] & STALE
    assert v.held[3] == 5.0


def test_never_valid_is_stale_and_time_regression_is_refused():
    val = SensorValidator(FIELDS)
    assert val.validate(frame(depth=math.nan), 0.0, 0.0) & FRAME_STALE  # no valid frame yet
    assert math.isnan(val.held[0]) and val.held[1] == GOOD[1]
    assert val.validate(GOOD, 1.0, 1.0) == 0
    status = val.validate(frame(depth=50.0), 0.5, 1.02)
    assert status & TIME_REGRESSION and val.held[0] == 100.0
    assert val.validate(GOOD, math.nan, 1.04) & TIME_REGRESSION
    assert val.counts()["frame"]["time_regressions"] == 2


def test_wrong_frame_length_and_bad_clock_never_raise(v):
    assert v.validate(np.zeros(3), 1.0, 1.0) & MALFORMED
    assert v.counts()["frame"]["malformed"] == 1
    assert v.validate(GOOD, 1.0, math.nan) & FRAME_STALE


def test_ranges_are_data_with_sources(tmp_path):
    table = load_sensor_limits()
    assert table.timeout > 0
    for f in table.fields.values():
        assert f.min < f.max and f.source
    custom = tmp_path / "limits.toml"
    custom.write_text('[frame]\ntimeout = 0.1\n[fields.depth]\nmin = 0.0\nmax = 10.0\n'
                      'max_rate = 1.0\nnoise = 0.0\nsource = "test"\n')
    val = SensorValidator(["depth"], load_sensor_limits(custom))
    assert val.validate(np.array([11.0]), 0.0, 0.0) & OUT_OF_RANGE
    bad = tmp_path / "bad.toml"
    bad.write_text('[frame]\ntimeout = 0.1\n[fields.depth]\nmin = 0.0\nmax = 10.0\n')
    with pytest.raises(ValueError, match="missing"):
        load_sensor_limits(bad)
    with pytest.raises(ValueError, match="not in"):
        SensorValidator(["sonar"])
