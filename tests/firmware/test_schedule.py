"""Speed schedules: interpolation, end values held, bad speed ignored."""

import math

import numpy as np
import pytest

from subeps.firmware_py.arith import lerp_table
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


def test_schedule_shortcuts_match_a_fresh_interpolation():
    bp = [0.5, 1.0, 2.5, 4.0, 6.0, 9.0]
    cols = {"a": [1.0, -2.0, 3.5, 0.25, 7.0, -1.0], "b": [0.1, 0.2, 0.3, 0.5, 0.8, 1.3]}
    s = SpeedSchedule(bp, cols)
    rng = np.random.default_rng(0)
    xs = list(rng.uniform(-1.0, 10.0, 2000)) + bp + [x for x in bp for _ in range(2)]
    xs += [math.nan, 3.0, 3.0, math.inf, 3.0, -0.0, 0.0]
    for x in xs:
        s.at(x)
        if not math.isfinite(x):
            continue
        fresh = SpeedSchedule(bp, cols)
        fresh.at(x)
        assert repr(s.values) == repr(fresh.values), x


def test_lerp_table_gives_the_schedules_floats():
    """The EPS's coefficient and SOE tables (arith.lerp_table over fixed-size arrays) give the
    same floats as a SpeedSchedule of the same table, so the port kept its outputs."""
    bp = [0.5, 1.0, 2.5, 4.0, 6.0, 9.0]
    col = [1.0, -2.0, 3.5, 0.25, 7.0, -1.0]
    s = SpeedSchedule(bp, {"a": col})
    xs_, ys = np.zeros(8), np.zeros(8)
    xs_[:6], ys[:6] = bp, col
    for x in list(np.random.default_rng(1).uniform(-1.0, 10.0, 3000)) + bp:
        s.at(x)
        assert repr(lerp_table(xs_, ys, 6, x)) == repr(float(s.values[0])), x
