"""Failsafes of the tick: bad or stale input gives a documented safe state, counted; nothing
raises out of the tick; commands stay finite and inside the actuator limits."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.io import (
    FS_ACTUATOR_DISAGREE,
    FS_SENSOR_INVALID,
    FS_SENSOR_STALE,
    MODE_FAILSAFE,
    MODE_JAM_RECOVERY,
    MODE_NORMAL,
    SENSOR_FIELDS,
)

GOOD = np.array([100.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 60.0])
assert len(GOOD) == len(SENSOR_FIELDS)


def within_limits(fw: Firmware) -> bool:
    c = fw.cmd
    cc = fw.casualty
    return (np.all(np.isfinite(c)) and abs(c[0]) <= cc.stern_max_rad + 1e-12
            and abs(c[1]) <= cc.sail_max_rad + 1e-12 and abs(c[3]) <= cc.rpm_max + 1e-9
            and np.all((c[4:] >= 0) & (c[4:] <= 1)))


def test_stale_frames_enter_and_leave_the_safe_state():
    fw = Firmware("suboff70", 20)
    fb = np.zeros(3)
    for k in range(40):                      # 2 s of good frames
        fw.tick(k * 0.05, GOOD, k * 0.05, fb)
    assert fw.mode == MODE_NORMAL and fw.failsafe == 0
    frozen = 39 * 0.05
    for k in range(40, 80):                  # the link stops: same old frame for 2 s
        fw.tick(k * 0.05, GOOD, frozen, fb)
    assert fw.mode == MODE_FAILSAFE and fw.failsafe & FS_SENSOR_STALE
    assert fw.cmd[0] == fw.cmd[1] == fw.cmd[2] == 0.0       # planes and rudder to zero
    assert fw.cmd[3] == fw.casualty.safe_rpm                 # slow ahead
    assert fw.failsafe_entries == 1 and fw.failsafe_ticks > 20
    first_stale = next(k for k in range(40, 80) if (k * 0.05 - frozen) > 0.5)
    assert fw.failsafe_ticks == 80 - first_stale              # entered within the timeout
    for k in range(80, 120):                 # frames resume: control resumes, no new entry
        fw.tick(k * 0.05, GOOD, k * 0.05, fb)
    assert fw.mode == MODE_NORMAL and fw.failsafe == 0
    assert fw.failsafe_entries == 1
    assert fw.counters()["validator"]["frame"]["stale_events"] >= 1


def test_nan_and_implausible_values_are_rejected_and_counted():
    fw = Firmware("suboff70", 20)
    fb = np.zeros(3)
    for k in range(20):
        fw.tick(k * 0.05, GOOD, k * 0.05, fb)
    bad = GOOD.copy()
    bad[0] = math.nan
    fw.tick(1.0, bad, 1.0, fb)
    assert fw.failsafe & FS_SENSOR_INVALID and fw.mode == MODE_NORMAL
    jump = GOOD.copy()
    jump[0] = 150.0                            # 50 m in one tick
    fw.tick(1.05, jump, 1.05, fb)
    pitch90 = GOOD.copy()
    pitch90[2] = math.pi / 2 + 0.1
    fw.tick(1.10, pitch90, 1.10, fb)
    counts = fw.counters()["validator"]
    assert counts["depth"]["nonfinite"] == 1
    assert counts["depth"]["jump"] == 1
    assert counts["pitch"]["out_of_range"] == 1
    assert within_limits(fw) and fw.internal_errors == 0
    assert fw.validator.held[0] == 100.0       # the held value is the last good one


def test_stuck_stern_plane_is_a_jam_and_starts_the_recovery():
    fw = Firmware("suboff70", 20)
    fw.set_orders(depth_m=150.0)               # the planes will move; the feedback will not
    stuck = np.array([0.3, 0.0, 0.0])
    for k in range(200):
        fw.tick(k * 0.05, GOOD, k * 0.05, stuck)
        if fw.mode == MODE_JAM_RECOVERY:
            break
    assert fw.mode == MODE_JAM_RECOVERY
    assert fw.failsafe & FS_ACTUATOR_DISAGREE
    assert fw.cmd[3] == -fw.casualty.rpm_max and fw.cmd[4] == fw.cmd[5] == 1.0
    assert math.isfinite(fw.jam_detected_at)


@settings(max_examples=300, deadline=None)
@given(frame=st.one_of(arrays(np.float64, st.integers(0, 14),
                              elements=st.floats(allow_nan=True, allow_infinity=True,
                                                 width=64)),
                       arrays(np.float64, len(SENSOR_FIELDS),
                              elements=st.floats(-1e12, 1e12))),
       t_frame=st.floats(allow_nan=True, allow_infinity=True),
       fb=arrays(np.float64, 3, elements=st.floats(allow_nan=True, allow_infinity=True)))
def test_no_input_makes_the_tick_raise(frame, t_frame, fb):
    fw = _FW
    now = fw.ticks * 0.05
    fw.tick(now, frame, t_frame, fb)
    assert within_limits(fw)


_FW = Firmware("suboff70", 20)


def test_fuzzed_firmware_took_the_bad_input_without_internal_errors():
    """Runs after the fuzz test (file order): bad input is handled by validation, not by the
    catch-all, which exists only as the last line of defence."""
    assert _FW.ticks > 0
    assert _FW.internal_errors == 0
    assert _FW.counters()["validator"]["frame"]["malformed"] > 0
