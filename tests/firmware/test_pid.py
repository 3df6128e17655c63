"""PID: anti-windup, derivative on measurement, saturation, limit flag, gains, fault handling."""

import math

import numpy as np
import pytest

from subeps.firmware_py import pid


def make(kp, ki, kd, lo, hi, tf=0.0, tracking=0.0):
    p, s = pid.PARAMS.new(), pid.STATE.new()
    p[0]["out_min"], p[0]["out_max"], p[0]["tf_s"], p[0]["tracking_s"] = lo, hi, tf, tracking
    pid.set_gains(s[0], p[0], kp, ki, kd)
    pid.reset(s[0], p[0], 0.0)
    return s[0], p[0]


def step_response(s, p, target=10.0, t_end=120.0, dt=0.05, limit=False):
    """Integrating plant ẏ = u (a depth from a depth-rate order), |u| ≤ 1, target step."""
    y, ys = 0.0, []
    for _ in range(int(t_end / dt)):
        y += pid.update(s, p, target, y, dt, 0.0, limit) * dt
        ys.append(y)
    return np.array(ys)


def settling_time(ys, target, dt=0.05, band=0.02):
    outside = np.nonzero(np.abs(ys - target) > band * target)[0]
    return (outside[-1] + 1) * dt if outside.size else 0.0


def test_back_calculation_recovers_faster_than_a_plain_integrator():
    """A tracking time far longer than the run is a plain integrator: it winds up over the
    ~10 s on the stop and overshoots; back-calculation does not."""
    plain = step_response(*make(0.5, 0.2, 0.0, -1.0, 1.0, tracking=1e9))
    aw = step_response(*make(0.5, 0.2, 0.0, -1.0, 1.0))
    assert plain.max() - 10.0 > 3.0
    assert aw.max() - 10.0 < 0.3 * (plain.max() - 10.0)
    assert settling_time(aw, 10.0) < 0.6 * settling_time(plain, 10.0)
    assert abs(aw[-1] - 10.0) < 0.02


def test_the_sign_of_a_loop_is_the_sign_of_its_gains():
    s, p = make(-2.0, 0.0, 0.0, -10.0, 10.0)
    assert pid.update(s, p, 1.0, 0.0, 0.1, 0.0) == pytest.approx(-2.0)   # gain·(target − y)


def test_output_saturates_and_flags():
    s, p = make(2.0, 0.0, 0.0, -0.4, 0.4)
    assert pid.update(s, p, 10.0, 0.0, 0.1, 0.0) == 0.4 and s["saturated"] == 1
    assert pid.update(s, p, -10.0, 0.0, 0.1, 0.0) == -0.4 and s["saturated"] == -1
    assert pid.update(s, p, 0.1, 0.0, 0.1, 0.0) == pytest.approx(0.2) and s["saturated"] == 0


def test_limit_flag_lets_the_integrator_only_shrink():
    s, p = make(0.0, 1.0, 0.0, -100.0, 100.0)
    for _ in range(10):
        pid.update(s, p, 1.0, 0.0, 0.1, 0.0, True)
    assert s["integral"] == 0.0                                     # cannot grow from zero
    for _ in range(10):
        pid.update(s, p, 1.0, 0.0, 0.1, 0.0)
    grown = float(s["integral"])
    assert grown == pytest.approx(1.0)
    pid.update(s, p, 1.0, 0.0, 0.1, 0.0, True)
    assert s["integral"] == grown                                   # growing further: held
    pid.update(s, p, -1.0, 0.0, 0.1, 0.0, True)
    assert s["integral"] < grown                                    # shrinking: allowed


def test_derivative_on_measurement_does_not_kick_on_a_target_step():
    s, p = make(0.0, 0.0, 5.0, -10.0, 10.0)
    pid.update(s, p, 0.0, 1.0, 0.1, 0.0)
    assert pid.update(s, p, 50.0, 1.0, 0.1, 0.0) == 0.0            # target step, y still
    assert pid.update(s, p, 50.0, 1.1, 0.1, 0.0) == pytest.approx(-5.0)   # −kd·ẏ


def test_derivative_filter_smooths_a_measurement_step():
    raw, filt = make(0.0, 0.0, 1.0, -100.0, 100.0), make(0.0, 0.0, 1.0, -100.0, 100.0, 0.5)
    for s, p in (raw, filt):
        pid.update(s, p, 0.0, 0.0, 0.1, 0.0)
    assert pid.update(*raw, 0.0, 1.0, 0.1, 0.0) == pytest.approx(-10.0)
    assert pid.update(*filt, 0.0, 1.0, 0.1, 0.0) == pytest.approx(-1.0 / 0.6)


def test_a_change_of_ki_is_bumpless():
    s, p = make(0.0, 0.5, 0.0, -10.0, 10.0)
    for _ in range(10):
        pid.update(s, p, 1.0, 0.0, 0.1, 0.0)
    before = pid.update(s, p, 0.0, 0.0, 0.1, 0.0)
    pid.set_gains(s, p, 0.0, 5.0, 0.0)
    assert pid.update(s, p, 0.0, 0.0, 0.1, 0.0) == before


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 0.1), (0.0, math.inf, 0.1), (1.0, 0.0, 0.0),
                                 (1.0, 0.0, -0.1), (1.0, 0.0, math.nan)])
def test_invalid_input_holds_output_and_counts(bad):
    s, p = make(1.0, 0.1, 0.0, -1.0, 1.0)
    u0 = pid.update(s, p, 0.5, 0.0, 0.1, 0.0)
    assert pid.update(s, p, *bad, 0.0) == u0
    assert s["faults"] == 1 and math.isfinite(s["integral"])
