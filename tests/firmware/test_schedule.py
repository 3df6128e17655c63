"""Speed schedules: interpolation, end values held, bad speed ignored."""

import math

import pytest

from subeps.firmware_py.schedule import SpeedSchedule


def test_interpolates_holds_ends_and_ignores_nan():
    s = SpeedSchedule([2.0, 4.0, 10.0], {"a": [1.0, 3.0, 0.0], "b": [0.0, 0.0, 6.0]})
    s.at(3.0)
    assert s.values == [pytest.approx(2.0), 0.0]
    s.at(7.0)
    assert s.values == [pytest.approx(1.5), pytest.approx(3.0)]
    s.at(4.0)
    assert s.values == [3.0, 0.0]
    s.at(-1.0)
    assert s.values == [1.0, 0.0]
    s.at(99.0)
    assert s.values == [0.0, 6.0]
    s.at(math.nan)
    assert s.values == [0.0, 6.0] and s.value("b") == 6.0


def test_rejects_malformed_tables():
    with pytest.raises(ValueError, match="increase"):
        SpeedSchedule([1.0, 1.0], {"a": [0.0, 1.0]})
    with pytest.raises(ValueError, match="values"):
        SpeedSchedule([1.0, 2.0], {"a": [0.0]})
