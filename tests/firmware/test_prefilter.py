"""Second-order command prefilter: exact step response, overshoot, settling, limits."""

import math

import numpy as np
import pytest

from subeps.firmware_py.prefilter import CommandPrefilter


def continuous_step(t: np.ndarray, wn: float, z: float) -> np.ndarray:
    """Unit step response of ωn²/(s² + 2ζωn s + ωn²) for ζ < 1."""
    wd = wn * math.sqrt(1 - z * z)
    return 1 - np.exp(-z * wn * t) * (np.cos(wd * t) + z * wn / wd * np.sin(wd * t))


def run(pre: CommandPrefilter, c: float, n: int, dt: float) -> np.ndarray:
    return np.array([pre.update(c, dt) for _ in range(n)])


@pytest.mark.parametrize("wn,zeta", [(0.5, 0.5), (2.0, 0.3), (0.2, 0.8)])
def test_step_overshoot_matches_omega_zeta_and_settles(wn, zeta):
    dt = 0.02
    pre = CommandPrefilter(wn, zeta)
    n = int(40.0 / (zeta * wn) / dt)
    x = run(pre, 1.0, n, dt)
    t = dt * np.arange(1, n + 1)
    # exact discretisation: samples lie on the continuous response
    assert np.max(np.abs(x - continuous_step(t, wn, zeta))) < 1e-9
    expected = math.exp(-math.pi * zeta / math.sqrt(1 - zeta * zeta))
    assert x.max() - 1.0 == pytest.approx(expected, abs=2e-3)
    t_peak = math.pi / (wn * math.sqrt(1 - zeta * zeta))
    assert t[np.argmax(x)] == pytest.approx(t_peak, abs=dt)
    assert abs(x[-1] - 1.0) < 1e-6 and abs(pre.rate) < 1e-6


@pytest.mark.parametrize("zeta", [1.0, 2.0])
def test_critically_and_over_damped_do_not_overshoot(zeta):
    pre = CommandPrefilter(1.0, zeta)
    x = run(pre, 5.0, 5000, 0.01)
    assert x.max() <= 5.0 + 1e-12
    assert abs(x[-1] - 5.0) < 1e-3


def test_rate_and_acceleration_limits_hold_and_still_settle():
    dt = 0.05
    pre = CommandPrefilter(0.5, 0.9, rate_limit=0.5, acceleration_limit=0.2)
    xs, vs = [], []
    for _ in range(2000):
        xs.append(pre.update(20.0, dt))
        vs.append(pre.rate)
    vs = np.array(vs)
    assert np.max(np.abs(vs)) <= 0.5 + 1e-12
    dv = np.diff(np.concatenate([[0.0], vs]))
    assert np.max(np.abs(dv)) <= 0.2 * dt + 1e-12
    assert abs(xs[-1] - 20.0) < 1e-3


def test_reset_and_invalid_input():
    pre = CommandPrefilter(1.0, 0.7)
    pre.reset(100.0)
    assert pre.update(100.0, 0.1) == pytest.approx(100.0)
    assert pre.update(math.nan, 0.1) == pytest.approx(100.0)
    assert pre.update(90.0, 0.0) == pytest.approx(100.0)
    assert pre.faults == 2
    with pytest.raises(ValueError):
        CommandPrefilter(0.0, 0.7)
