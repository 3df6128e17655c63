"""The EPS's model error Δ̂ = clip(Δ̂₀) + clip(Δ̂₁) in one kernel call equals what its parts give
when evaluated on their own (the quantised prior twice, trim-referenced; the online network),
and the prior vanishes exactly at a trim."""

import math

import numpy as np
import pytest

from subeps.firmware_py import estimator
from subeps.firmware_py import model_error as me
from subeps.firmware_py.eps import CHANNELS, PARAMS, STATE
from subeps.firmware_py.eps_data import DATA_DIR, load_params
from subeps.firmware_py.network import Network
from subeps.firmware_py.record import kernel
from subeps.firmware_py.signals import KNOT_MPS
from subeps.firmware_py.weights import load_weights


def _clip(d, lim):
    if not math.isfinite(d):
        return 0.0
    return d if -lim <= d <= lim else (lim if d > 0.0 else -lim)


@kernel
def _forward(s, p, x):
    return me.forward(s.model, p.model, x)


@kernel
def _predict(s, p, x):
    return me.predict(s.model, p.model, x)


@kernel
def _step(s, p, x, xi, dt):
    return me.step(s.model, p.model, x, xi, dt)


@kernel
def _prior(s, p, x):
    return me.prior(s.model, p.model, x)


def _online_copy(pe, se) -> Network:
    """A front-end network holding a copy of the channel's online part."""
    on = pe["model"]["online"]
    net = Network(int(on["n_inputs"]), int(on["n_hidden"]))
    net.params[0] = on
    net.state[0] = se["model"]["online"]
    return net


@pytest.mark.parametrize("prior", [True, False])
def test_model_error_is_its_parts(prior):
    p, s = PARAMS.new()[0], STATE.new()[0]
    load_params(p, "suboff70", 0.05, prior=prior)
    rng = np.random.default_rng(3)
    for ch in CHANNELS:
        pe, se = p[ch], s[ch]
        pm = pe["model"]
        q = load_weights(DATA_DIR / f"nn_suboff70_{ch}.json") if prior else None
        lim0, lim1 = float(pm["prior_limit"]), float(pm["online_limit"])
        se["model"]["online_bound"] = lim1          # the bound at a speed where a₀ is stiff
        lo, hi = float(pe["solver"]["u_min"]), float(pe["solver"]["u_max"])
        # give the online part some weights, so that both parts are non-zero
        se["model"]["online"]["W"][:7] = rng.normal(0.0, 0.01, 7)
        for k in range(300):
            x = np.array([rng.uniform(lo, hi), rng.normal() * 0.1, rng.uniform(lo, hi),
                          rng.uniform(0.0, 10.0)])
            d0 = 0.0
            if prior:
                d0 = _clip(q.predict(x) - q.predict(np.array([x[0], 0.0, x[0], x[3]])), lim0)
            ref = _online_copy(pe, se)
            want = d0 + _clip(ref.predict(x), lim1)
            assert repr(_predict(se, pe, x)) == repr(want)
            assert repr(_forward(se, pe, x)) == repr(want)
            assert se["model"]["delta_prior"] == d0
            # a step: the same update applied to a copy of the online part, then the parts
            ref = _online_copy(pe, se)
            xi = rng.normal() * 0.01 if k % 10 else math.nan
            got = _step(se, pe, x, xi, 0.05)
            want_online = _clip(ref.step(x, xi, 0.05), lim1)
            assert ref.state.tobytes() == se["model"]["online"].tobytes()
            assert repr(got) == repr(d0 + want_online)
            assert se["model"]["delta_online"] == want_online
            assert se["model"]["delta_prior"] == d0
        if prior:
            assert abs(float(se["model"]["delta_prior"])) > 0.0


@kernel
def _coefficients(s, p, speed):
    estimator.coefficients(s, p, speed)


def test_the_online_part_shifts_a_trim_by_at_most_its_trim_limit():
    """At low speed the linear model is soft (a₀ small): Δ̂₁ is bounded there so that the trim
    it moves, Δ̂₁/a₀, stays within ``online_trim_limit``; at speed ``online_limit`` holds."""
    p, s = PARAMS.new()[0], STATE.new()[0]
    load_params(p, "suboff70", 0.05)
    for ch in CHANNELS:
        pe, se = p[ch], s[ch]
        pm = pe["model"]
        for kn in (4.0, 8.0, 12.0, 20.0):
            _coefficients(se, pe, kn * KNOT_MPS)
            bound = float(se["model"]["online_bound"])
            a0 = abs(float(se["a0"]))
            assert bound <= float(pm["online_limit"])
            assert bound / a0 <= float(pm["online_trim_limit"]) * (1 + 1e-12)
            assert bound == min(float(pm["online_limit"]), float(pm["online_trim_limit"]) * a0)
        _coefficients(se, pe, 4.0 * KNOT_MPS)
        se["model"]["online"]["W"][:7] = 10.0                    # a wild online part
        x = np.array([float(pe["solver"]["u_min"]), 0.0, float(pe["solver"]["u_min"]), 2.0])
        d = _predict(se, pe, x) - (me.prior(se["model"], pm, x) if pm["has_prior"] else 0.0)
        assert abs(d) <= float(se["model"]["online_bound"]) + 1e-12


def test_prior_is_zero_at_a_trim_and_clipped():
    p, s = PARAMS.new()[0], STATE.new()[0]
    load_params(p, "suboff70", 0.05)
    rng = np.random.default_rng(1)
    for ch in CHANNELS:
        pe, se = p[ch], s[ch]
        lo, hi = float(pe["solver"]["u_min"]), float(pe["solver"]["u_max"])
        for _ in range(100):
            y = rng.uniform(lo, hi)
            assert _prior(se, pe, np.array([y, 0.0, y, rng.uniform(0, 10)])) == 0.0
        pe["model"]["prior_limit"] = 1e-6
        x = np.array([lo + 0.9 * (hi - lo), 0.0, lo + 0.1 * (hi - lo), 5.0])
        assert abs(_prior(se, pe, x)) > 1e-6
        assert abs(_forward(se, pe, x)) == 1e-6


def test_clip_delta():
    assert me.clip_delta(math.nan, 1.0) == 0.0
    assert me.clip_delta(math.inf, 1.0) == 0.0
    assert me.clip_delta(-3.0, 1.0) == -1.0 and me.clip_delta(0.5, 1.0) == 0.5
