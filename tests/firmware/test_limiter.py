"""Command limiting: bounds after the rate-limited transient, rate limits, hysteresis, margin."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from subeps.firmware_py import limiter
from subeps.firmware_py.record import fill


class Limiter:
    """Test-side front end of one limiter's records."""

    def __init__(self, *, u_min, u_max, rate_limit, hysteresis, initial=None):
        self.p, self.s = limiter.PARAMS.new()[0], limiter.STATE.new()[0]
        fill(limiter.PARAMS, self.p, dict(u_min=u_min, u_max=u_max, rate_limit=rate_limit,
                                          hysteresis=hysteresis), "test")
        start = 0.5 * (u_min + u_max) if initial is None else initial
        limiter.reset(self.s, self.p, start)

    def update(self, request, lo, hi, dt) -> float:
        return limiter.update(self.s, self.p, request, lo, hi, dt)

    def __getattr__(self, name):
        return self.s[name].item()


def pitch_limiter(**kw) -> Limiter:
    args = dict(u_min=-0.5, u_max=0.5, rate_limit=0.05, hysteresis=0.02, initial=0.0)
    args.update(kw)
    return Limiter(**args)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), lo=st.floats(-0.45, 0.0), width=st.floats(0.02, 0.5))
def test_never_outside_limits_after_transient_and_rate_limited(seed, lo, width):
    hi = lo + width
    dt = 0.05
    lim = pitch_limiter()
    rng = np.random.default_rng(seed)
    transient = int(math.ceil(max(abs(lo), abs(hi)) / (0.05 * dt))) + 1
    prev = lim.command
    for k in range(transient + 400):
        req = rng.uniform(-1.0, 1.0) if k % 50 < 25 else rng.normal(hi, 0.05)
        u = lim.update(req, lo, hi, dt)
        assert abs(u - prev) <= 0.05 * dt + 1e-12  # rate limit
        assert -0.5 <= u <= 0.5
        if k >= transient:
            assert lo - 1e-12 <= u <= hi + 1e-12
        prev = u


def test_limit_step_is_followed_at_the_rate_limit():
    lim = pitch_limiter(initial=0.3)
    dt = 0.1
    out = [lim.update(0.3, -0.4, 0.1, dt) for _ in range(60)]
    # 0.2 to go at 0.05/s: exactly 40 ticks of 0.005
    assert out[0] == pytest.approx(0.295)
    assert out[39] == pytest.approx(0.1) and out[-1] == pytest.approx(0.1)


@pytest.mark.parametrize("hysteresis,max_interventions", [(0.02, 1), (0.0, None)])
def test_hysteresis_stops_the_active_flag_chattering(hysteresis, max_interventions):
    lim = pitch_limiter(hysteresis=hysteresis)
    rng = np.random.default_rng(1)
    hi = 0.3
    flags = []
    for _ in range(2000):
        lim.update(hi + rng.uniform(-0.008, 0.008), -0.3, hi, 0.05)
        flags.append(lim.active)
    toggles = int(np.count_nonzero(np.diff(np.array(flags, dtype=int))))
    if max_interventions is None:  # without hysteresis the same noise chatters
        assert lim.interventions > 100 and toggles > 200
    else:
        assert lim.interventions == max_interventions and toggles == 0
        assert lim.limited_ticks == 2000
    # the request then backs off clearly: the flag falls, once
    for _ in range(5):
        lim.update(hi - 0.1, -0.3, hi, 0.05)
    assert not lim.active and lim.side == 0


def test_margin_is_the_requests_distance_to_the_nearer_limit():
    lim = pitch_limiter(rate_limit=100.0)
    lim.update(0.27, -0.3, 0.3, 0.05)
    assert lim.margin == pytest.approx(0.03) and not lim.active
    lim.update(-0.2, -0.3, 0.3, 0.05)
    assert lim.margin == pytest.approx(0.1)
    assert lim.update(0.4, -0.3, 0.3, 0.05) == pytest.approx(0.3)
    assert lim.active and lim.margin == pytest.approx(-0.1)        # negative beyond it
    assert lim.update(0.9, -0.3, 0.7, 0.05) == pytest.approx(0.5)  # the physical range holds


def test_lower_side_and_switching_sides():
    lim = pitch_limiter(rate_limit=100.0)
    assert lim.update(-0.45, -0.3, 0.3, 0.05) == pytest.approx(-0.3)
    assert lim.side == -1 and lim.interventions == 1
    assert lim.update(0.45, -0.3, 0.3, 0.05) == pytest.approx(0.3)
    assert lim.side == 1 and lim.active


def test_faults_hold_and_never_raise():
    lim = pitch_limiter(rate_limit=100.0)
    u = lim.update(0.1, -0.3, 0.3, 0.05)
    assert lim.update(math.nan, -0.3, 0.3, 0.05) == u
    assert lim.update(0.2, math.nan, 0.3, 0.05) == pytest.approx(0.2)  # last valid limits
    assert lim.update(0.2, 0.25, 0.15, 0.05) == pytest.approx(0.2)  # crossed: midpoint
    assert lim.lo == lim.hi == pytest.approx(0.2)
    assert lim.faults == 3
    assert lim.update(0.4, -0.3, 0.3, 0.0) == pytest.approx(0.2)    # dt 0: the command holds


def test_each_channel_clips_at_both_limits():
    """The three EPS orders (depth, pitch, speed ranges), each limited on its own."""
    mk = dict(rate_limit=1e3, hysteresis=0.0)
    depth = Limiter(u_min=0, u_max=400, **mk)
    pitch = Limiter(u_min=-0.5, u_max=0.5, **mk)
    speed = Limiter(u_min=-5, u_max=12, **mk)
    assert depth.update(300.0, 20.0, 250.0, 1.0) == 250.0
    assert pitch.update(0.0, -0.3, 0.3, 1.0) == 0.0
    assert speed.update(11.0, -4.0, 10.0, 1.0) == 10.0
    assert depth.interventions + pitch.interventions + speed.interventions == 2
    assert depth.update(-10.0, 20.0, 250.0, 1.0) == 20.0 and depth.side == -1
