"""PID: anti-windup, derivative on measurement, saturation, gain scheduling, fault handling."""

import math

import numpy as np
import pytest

from subeps.firmware_py.pid import PID
from subeps.firmware_py.schedule import SpeedSchedule


def step_response(pid: PID, target: float = 10.0, t_end: float = 120.0, dt: float = 0.05):
    """Integrating plant ẏ = u (e.g. depth from a depth-rate order), |u| ≤ 1, setpoint step."""
    y = 0.0
    ys = []
    for _ in range(int(t_end / dt)):
        u = pid.update(target, y, dt)
        y += u * dt
        ys.append(y)
    return np.array(ys)


def settling_time(ys: np.ndarray, target: float, dt: float = 0.05, band: float = 0.02) -> float:
    outside = np.nonzero(np.abs(ys - target) > band * target)[0]
    return (outside[-1] + 1) * dt if outside.size else 0.0


@pytest.mark.parametrize("mode", ["back_calculation", "conditional"])
def test_anti_windup_recovers_faster_than_plain_integrator(mode):
    gains = dict(kp=0.5, ki=0.2, kd=0.0, u_min=-1.0, u_max=1.0)
    plain = step_response(PID(**gains, anti_windup="none"), 10.0)
    aw = step_response(PID(**gains, anti_windup=mode), 10.0)
    over_plain = plain.max() - 10.0
    over_aw = aw.max() - 10.0
    # the plain integrator winds up over the ~10 s on the stop and overshoots a lot
    assert over_plain > 3.0
    assert over_aw < 0.3 * over_plain
    assert settling_time(aw, 10.0) < 0.6 * settling_time(plain, 10.0)
    assert abs(aw[-1] - 10.0) < 0.02


def test_output_saturates_and_flags():
    pid = PID(2.0, 0.0, 0.0, -0.4, 0.4)
    assert pid.update(10.0, 0.0, 0.1) == 0.4 and pid.saturated == 1
    assert pid.update(-10.0, 0.0, 0.1) == -0.4 and pid.saturated == -1
    assert pid.update(0.1, 0.0, 0.1) == pytest.approx(0.2) and pid.saturated == 0


def test_derivative_on_measurement_does_not_kick_on_setpoint_step():
    pid = PID(0.0, 0.0, 5.0, -10.0, 10.0)
    pid.update(0.0, 1.0, 0.1)
    assert pid.update(50.0, 1.0, 0.1) == 0.0  # setpoint step, measurement still
    assert pid.update(50.0, 1.1, 0.1) == pytest.approx(-5.0)  # −kd·ẏ


def test_derivative_filter_smooths_a_measurement_step():
    raw = PID(0.0, 0.0, 1.0, -100.0, 100.0)
    filt = PID(0.0, 0.0, 1.0, -100.0, 100.0, derivative_filter=0.5)
    for p in (raw, filt):
        p.update(0.0, 0.0, 0.1)
    assert raw.update(0.0, 1.0, 0.1) == pytest.approx(-10.0)
    assert filt.update(0.0, 1.0, 0.1) == pytest.approx(-1.0 / 0.6)


def test_gain_schedule_interpolates_and_ki_change_is_bumpless():
    sched = SpeedSchedule([2.0, 10.0], {"kp": [1.0, 0.2], "ki": [0.1, 0.02], "kd": [0.0, 0.0]})
    pid = PID(1.0, 0.1, 0.0, -10.0, 10.0, schedule=sched)
    pid.schedule_on(6.0)
    assert (pid.kp, pid.ki) == (pytest.approx(0.6), pytest.approx(0.06))
    pid.schedule_on(50.0)
    assert pid.kp == pytest.approx(0.2)
    # error zero: a change of ki alone does not move the output
    p = PID(0.0, 0.5, 0.0, -10.0, 10.0)
    for _ in range(10):
        p.update(1.0, 0.0, 0.1)
    before = p.update(0.0, 0.0, 0.1)
    p.set_gains(0.0, 5.0, 0.0)
    assert p.update(0.0, 0.0, 0.1) == before


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.1), (0.0, math.inf, 0.1), (1.0, 0.0, 0.0),
                                 (1.0, 0.0, -0.1), (1.0, 0.0, math.nan)])
def test_invalid_input_holds_output_and_counts(bad):
    pid = PID(1.0, 0.1, 0.0, -1.0, 1.0)
    u0 = pid.update(0.5, 0.0, 0.1)
    assert pid.update(*bad) == u0
    assert pid.faults == 1
    assert math.isfinite(pid.integral)
