"""Second-order command prefilter: exact step response, overshoot, settling, limits."""

import math

import numpy as np
import pytest

from subeps.firmware_py import prefilter
from subeps.firmware_py.record import ParameterError, fill


def make(wn, zeta, rate_limit=math.inf, accel=math.inf):
    p, s = prefilter.PARAMS.new(), prefilter.STATE.new()
    fill(prefilter.PARAMS, p[0], {"omega_radps": wn, "zeta": zeta, "accel_limit": accel},
         "test")
    s[0]["rate_limit"] = rate_limit
    return s[0], p[0]


def continuous_step(t, wn, z):
    """Unit step response of ωn²/(s² + 2ζωn s + ωn²) for ζ < 1."""
    wd = wn * math.sqrt(1 - z * z)
    return 1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))


def run(s, p, c, n, dt):
    return np.array([prefilter.update(s, p, c, dt) for _ in range(n)])


@pytest.mark.parametrize("wn,zeta", [(0.5, 0.5), (2.0, 0.3), (0.2, 0.8)])
def test_step_overshoot_matches_omega_zeta_and_settles(wn, zeta):
    dt = 0.02
    s, p = make(wn, zeta)
    n = int(40.0 / (zeta * wn) / dt)
    x = run(s, p, 1.0, n, dt)
    t = dt * np.arange(1, n + 1)
    assert np.max(np.abs(x - continuous_step(t, wn, zeta))) < 1e-9   # exact discretisation
    expected = math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))
    assert x.max() - 1.0 == pytest.approx(expected, abs=2e-3)
    t_peak = math.pi / (wn * math.sqrt(1 - zeta * zeta))
    assert t[np.argmax(x)] == pytest.approx(t_peak, abs=dt)
    assert abs(x[-1] - 1.0) < 1e-6 and abs(s["rate"]) < 1e-6


@pytest.mark.parametrize("zeta", [1.0, 2.0])
def test_critically_and_over_damped_do_not_overshoot(zeta):
    s, p = make(1.0, zeta)
    x = run(s, p, 5.0, 5000, 0.01)
    assert x.max() <= 5.0 + 1e-12 and abs(x[-1] - 5.0) < 1e-3


def test_rate_and_acceleration_limits_hold_and_still_settle():
    dt = 0.05
    s, p = make(0.5, 0.9, 0.5, 0.2)
    xs, vs = [], []
    for _ in range(2000):
        xs.append(prefilter.update(s, p, 20.0, dt))
        vs.append(float(s["rate"]))
    vs = np.array(vs)
    assert np.max(np.abs(vs)) <= 0.5 + 1e-12
    assert np.max(np.abs(np.diff(np.concatenate([[0.0], vs])))) <= 0.2 * dt + 1e-12
    assert abs(xs[-1] - 20.0) < 1e-3


def test_reset_and_invalid_input():
    s, p = make(1.0, 0.7)
    prefilter.reset(s, 100.0, 0.0)
    assert prefilter.update(s, p, 100.0, 0.1) == pytest.approx(100.0)
    assert prefilter.update(s, p, math.nan, 0.1) == pytest.approx(100.0)
    assert prefilter.update(s, p, 90.0, 0.0) == pytest.approx(100.0)
    assert s["faults"] == 2
    with pytest.raises(ParameterError, match="omega_radps"):
        make(0.0, 0.7)
