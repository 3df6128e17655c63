"""Failsafes of the tick: bad or stale input gives a documented safe state, counted; nothing
raises out of the tick; commands stay finite and inside the actuator limits."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.signals import (
    CMD,
    FS_SENSOR_INVALID,
    FS_SENSOR_STALE,
    MODE_FAILSAFE,
    MODE_NORMAL,
    N_SENSOR,
    SENSOR,
    SNS,
)

GOOD_REC = SENSOR.new(0.0)[0]
GOOD_REC["depth_m"], GOOD_REC["speed_mps"], GOOD_REC["shaft_rpm"] = 100.0, 5.0, 33.0
GOOD_REC["mbt_fwd_water_frac"] = GOOD_REC["mbt_aft_water_frac"] = 1.0
GOOD_REC["hp_air_bar"] = 250.0
GOOD = np.array(GOOD_REC.tolist())


def good(k: int) -> np.ndarray:
    """The good frame of tick k: GOOD with a live sensor's small, never-repeating noise (a
    value repeated exactly for 0.5 s is a stuck sensor)."""
    return GOOD + 1e-3 * np.sin(0.7 * k + 0.3 * np.arange(N_SENSOR))


def within_limits(fw: Firmware) -> bool:
    c, ap = fw.cmd, fw.p["autopilot"]
    rise = fw.p["recovery"]["flooding"]
    plane = max(float(ap["stern_max_rad"]), float(rise["stern_max_rad"]))
    return bool(np.all(np.isfinite(c)) and abs(c[CMD.stern_plane_cmd_rad]) <= plane + 1e-12
                and abs(c[CMD.sail_plane_cmd_rad]) <= float(ap["sail_max_rad"]) + 1e-12
                and abs(c[CMD.rpm_cmd]) <= float(ap["rpm_max"]) + 1e-9
                and np.all((c[CMD.blow_fwd:] >= 0) & (c[CMD.blow_fwd:] <= 1)))


def test_stale_frames_enter_and_leave_the_safe_state():
    fw = Firmware("suboff70", 20, eps=False)
    for k in range(40):                      # 2 s of good frames
        fw.tick(k * 0.05, good(k), k * 0.05)
    assert fw.mode == MODE_NORMAL and fw.failsafe == 0
    frozen = 39 * 0.05
    for k in range(40, 80):                  # the link stops: same old frame for 2 s
        fw.tick(k * 0.05, good(39), frozen)
    assert fw.mode == MODE_FAILSAFE and fw.failsafe & FS_SENSOR_STALE
    c = fw.cmd
    assert c[CMD.stern_plane_cmd_rad] == c[CMD.sail_plane_cmd_rad] == c[CMD.rudder_cmd_rad] == 0
    assert c[CMD.rpm_cmd] == fw.p["safe_rpm"]                  # slow ahead
    n = fw.counters()
    first_stale = next(k for k in range(40, 80) if (k * 0.05 - frozen) > 0.5)
    assert n["failsafe_entries"] == 1 and n["failsafe_ticks"] == 80 - first_stale
    for k in range(80, 120):                 # frames resume: control resumes, no new entry
        fw.tick(k * 0.05, good(k), k * 0.05)
    assert fw.mode == MODE_NORMAL and fw.failsafe == 0
    assert fw.counters()["failsafe_entries"] == 1
    assert fw.counters()["validator"]["frame"]["stale_events"] >= 1


def test_nan_and_implausible_values_are_rejected_and_counted():
    fw = Firmware("suboff70", 20, eps=False)
    for k in range(20):
        fw.tick(k * 0.05, good(k), k * 0.05)
    bad = good(20)
    bad[SNS.depth_m] = math.nan
    fw.tick(1.0, bad, 1.0)
    assert fw.failsafe & FS_SENSOR_INVALID and fw.mode == MODE_NORMAL
    jump = good(21)
    jump[SNS.depth_m] = 150.0                  # 50 m in one tick
    fw.tick(1.05, jump, 1.05)
    pitch90 = good(22)
    pitch90[SNS.pitch_rad] = math.pi / 2 + 0.1
    fw.tick(1.10, pitch90, 1.10)
    counts = fw.counters()["validator"]
    assert counts["depth_m"]["nonfinite"] == 1 and counts["depth_m"]["jump"] == 1
    assert counts["pitch_rad"]["out_of_range"] == 1
    assert within_limits(fw) and fw.counters()["internal_errors"] == 0
    assert fw.s["validator"]["held"][SNS.depth_m] == good(22)[SNS.depth_m]   # the last good one


def test_a_wrong_input_type_is_caught_counted_and_answered_with_the_safe_state():
    fw = Firmware("suboff70", 20, eps=False)
    fw.tick(0.0, GOOD, 0.0)
    fw.tick(0.05, ["not", "a", "vector"], 0.05)                       # type: ignore[arg-type]
    assert fw.internal_exceptions == 1 and fw.counters()["internal_errors"] == 1
    assert fw.cmd[CMD.rpm_cmd] == fw.p["safe_rpm"] and within_limits(fw)


@settings(max_examples=300, deadline=None)
@given(frame=st.one_of(arrays(np.float64, st.integers(0, 30),
                              elements=st.floats(allow_nan=True, allow_infinity=True,
                                                 width=64)),
                       arrays(np.float64, N_SENSOR, elements=st.floats(-1e12, 1e12))),
       t_frame=st.floats(allow_nan=True, allow_infinity=True))
def test_no_input_makes_the_tick_raise(frame, t_frame):
    fw = _FW
    fw.tick(fw.ticks * 0.05, frame, t_frame)
    assert within_limits(fw)


_FW = Firmware("suboff70", 20, eps=False)


def test_fuzzed_firmware_took_the_bad_input_without_internal_errors():
    """Runs after the fuzz test (file order): bad input is handled by validation, not by the
    last line of defence."""
    assert _FW.ticks > 0
    assert _FW.counters()["internal_errors"] == 0
    assert _FW.counters()["validator"]["frame"]["malformed"] > 0
