"""Network: online learning, bounded weights, quantised form within its bound, weights files."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from subeps.firmware_py.nn import (
    LUT_SIZE,
    OnlineNetwork,
    QuantisedNetwork,
    WeightsFileError,
    float_outputs,
    load_weights,
    quantise,
    quantised_outputs,
    save_weights,
    tanh_table,
)

LO = np.array([-math.pi, -1.0])
HI = np.array([math.pi, 1.0])
GRID = np.stack(np.meshgrid(np.linspace(-math.pi, math.pi, 41), np.linspace(-1, 1, 21)),
                -1).reshape(-1, 2)


def target(x: np.ndarray) -> np.ndarray:
    return 0.3 * np.sin(x[..., 0]) * x[..., 1]


def rms_error(net: OnlineNetwork) -> float:
    return float(np.sqrt(np.mean((float_outputs(net, GRID)[:, 0] - target(GRID)) ** 2)))


def train(net: OnlineNetwork, steps: int, seed: int, noise: float = 0.0) -> None:
    rng = np.random.default_rng(seed)
    X = rng.uniform(LO, HI, (steps, 2))
    N = rng.normal(0.0, noise, steps) if noise else np.zeros(steps)
    for x, n in zip(X, N, strict=True):
        nu = net.forward(x)
        net.update(nu - 0.3 * math.sin(x[0]) * x[1] + n, 0.01)


@pytest.mark.parametrize("taylor,factor", [(True, 0.6), (False, 0.3)])
def test_online_update_learns_a_learnable_function(taylor, factor):
    net = OnlineNetwork(2, 10, input_scale=[math.pi, 1.0], gamma_w=5.0, gamma_v=10.0,
                        kappa=0.001, init_scale=2.0, seed=5, taylor_term=taylor)
    before = rms_error(net)
    train(net, 40_000, seed=105)
    assert rms_error(net) < factor * before


def test_e_modification_bounds_the_weights_under_persistent_noise():
    """ξ pure noise (nothing to learn): κ = 0 random-walks, κ > 0 stays in its invariant ball."""
    def max_norm(kappa: float) -> float:
        net = OnlineNetwork(2, 10, input_scale=[math.pi, 1.0], gamma_w=5.0, gamma_v=10.0,
                            kappa=kappa, seed=0, w_max=1e9, v_max=1e9)
        rng = np.random.default_rng(0)
        worst = 0.0
        for x, n in zip(rng.uniform(LO, HI, (30_000, 2)), rng.normal(0, 1, 30_000),
                        strict=True):
            net.forward(x)
            net.update(float(n), 0.01)
            worst = max(worst, float(np.linalg.norm(net.W)))
        return worst

    bounded = max_norm(0.1)
    assert bounded <= math.sqrt(1.0 + 10) / 0.1  # ‖σ̄ − σ̄′z‖/κ: the invariant ball
    assert bounded < 3.0
    assert max_norm(0.0) > 5.0 * bounded


def test_norm_clip_projects_the_weights():
    net = OnlineNetwork(2, 10, input_scale=[math.pi, 1.0], gamma_w=50.0, gamma_v=50.0,
                        kappa=0.0, w_max=0.5, v_max=2.0, seed=1)
    train(net, 3000, seed=2, noise=5.0)
    w, v = net.weight_norms()
    assert w <= 0.5 + 1e-12 and v <= 2.0 + 1e-12


def test_predict_leaves_the_learning_state_alone_and_step_is_update_then_forward():
    a = OnlineNetwork(2, 6, seed=4, gamma_w=2.0)
    b = OnlineNetwork(2, 6, seed=4, gamma_w=2.0)
    x1, x2, probe = np.array([0.3, -0.2]), np.array([0.1, 0.5]), np.array([2.0, 2.0])
    a.forward(x1)
    b.forward(x1)
    b.predict(probe)
    a.update(0.4, 0.05)
    ya = a.forward(x2)
    yb = b.step(x2, 0.4, 0.05)
    assert ya == yb
    assert np.array_equal(a.W, b.W) and np.array_equal(a.V, b.V)


def test_non_finite_error_skips_the_step():
    net = OnlineNetwork(2, 4, seed=0)
    net.forward(np.array([0.1, 0.2]))
    W = net.W.copy()
    net.update(math.nan, 0.01)
    net.update(math.inf, 0.01)
    net.update(0.3, math.nan)
    assert np.array_equal(net.W, W)
    assert math.isnan(net.forward(np.array([math.nan, 0.2])))
    net.update(0.3, 0.01)  # a NaN input must not poison the weights
    assert np.array_equal(net.W, W) and np.all(np.isfinite(net.V))


# ---------------------------------------------------------------- quantised form


def random_network(seed: int, n_in: int = 2, n_h: int = 10, scale: float = 1.0):
    rng = np.random.default_rng(seed)
    return OnlineNetwork(n_in, n_h, input_scale=np.ones(n_in), seed=seed, init_scale=2.0,
                         W=rng.normal(0.0, scale / math.sqrt(n_h), (n_h + 1, 1)))


@pytest.fixture(scope="module")
def trained():
    net = OnlineNetwork(2, 10, input_scale=[math.pi, 1.0], gamma_w=5.0, gamma_v=10.0,
                        kappa=0.001, init_scale=2.0, seed=5, taylor_term=False)
    train(net, 20_000, seed=105)
    return net, quantise(net, LO, HI, check_samples=20_000)


def test_quantised_form_is_integer_with_stated_scales(trained):
    _, qz = trained
    q = qz.network
    assert q.Vq.dtype == np.int8 and q.Wq.dtype == np.int8
    assert q.bias1.dtype == np.int32 and q.bias2.dtype == np.int32
    assert q.acc1.dtype == np.int32 and q.acc2.dtype == np.int32
    assert q.xq.dtype == np.int16 and q.zq.dtype == np.int16 and q.sq.dtype == np.int16
    assert q.lut.dtype == np.int16 and q.lut.shape == (LUT_SIZE,)
    assert q.out_scale == 2.0 ** -(q.w_exponent + 15)
    assert np.abs(q.Vq).max() > 63 and np.abs(q.Wq).max() > 63  # scales use the int8 range
    # the bound is useful: small against the function's range (±0.3), and not absurdly loose
    assert qz.bound[0] < 0.05
    assert qz.empirical[0] <= qz.bound[0]
    assert qz.empirical[0] > 0.05 * qz.bound[0]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-math.pi, math.pi), st.floats(-1.0, 1.0)), min_size=1,
                max_size=20))
def test_quantised_agrees_with_float_within_bound(trained, points):
    net, qz = trained
    q = qz.network
    x = np.empty(2)
    for p in points:
        x[:] = p
        nu = net.predict(x)
        nq = q.predict(x)
        assert abs(nq - nu) <= qz.bound[0]
        assert nq == quantised_outputs(q, x)[0, 0]  # kernel is bit-exact to the reference


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n_in=st.integers(1, 4), n_h=st.integers(1, 12),
       scale=st.floats(0.05, 20.0))
def test_bound_holds_for_random_networks(seed, n_in, n_h, scale):
    net = random_network(seed, n_in, n_h, scale)
    lo = -np.ones(n_in) * 2.0
    hi = np.ones(n_in) * 3.0
    qz = quantise(net, lo, hi, check_samples=500, seed=seed)  # raises if a sample breaks it
    X = np.random.default_rng(seed + 1).uniform(lo, hi, (2000, n_in))
    err = np.abs(quantised_outputs(qz.network, X) - float_outputs(net, X))
    assert np.all(err <= qz.bound)


def test_quantised_inference_is_deterministic_and_bit_exact(trained):
    _, qz = trained
    q = qz.network
    X = np.random.default_rng(9).uniform(LO * 1.5, HI * 1.5, (500, 2))  # also outside the box
    first = np.array([q.predict(x) for x in X])
    acc = q.acc2.copy()
    second = np.array([q.predict(x) for x in X])
    assert np.array_equal(first, second) and np.array_equal(acc, q.acc2)
    assert np.array_equal(first, quantised_outputs(q, X)[:, 0])
    # integer in, integer out: the output is the int32 accumulator times a power of two
    assert first[-1] == int(q.acc2[0]) * q.out_scale


def test_quantised_inference_survives_bad_inputs(trained):
    _, qz = trained
    q = qz.network
    for bad in ([math.nan, 0.0], [math.inf, -math.inf], [1e300, -1e300]):
        assert math.isfinite(q.predict(np.array(bad)))


def test_tanh_table():
    t = tanh_table()
    z = -8.0 + np.arange(LUT_SIZE) / 64.0
    assert np.max(np.abs(t / 32768.0 - np.tanh(z))) <= 2.0 ** -15
    assert t[LUT_SIZE // 2] == 0 and t.max() == 32767 and t.min() == -32767


# ---------------------------------------------------------------- weights files


def test_float_weights_round_trip(tmp_path, trained):
    net, _ = trained
    path = tmp_path / "pitch.json"
    digest = save_weights(path, net, command="subeps train --channel pitch", seed=7)
    back = load_weights(path)
    assert isinstance(back, OnlineNetwork)
    assert np.array_equal(back.V, net.V) and np.array_equal(back.W, net.W)
    assert back.kappa == net.kappa and back.taylor_term == net.taylor_term
    assert back.provenance == {"command": "subeps train --channel pitch", "seed": 7}
    x = np.array([0.4, -0.3])
    assert back.predict(x) == net.predict(x)
    assert json.loads(path.read_text())["sha256"] == digest


def test_quantised_weights_round_trip(tmp_path, trained):
    _, qz = trained
    path = tmp_path / "pitch_q.json"
    save_weights(path, qz.network, command="subeps quantise pitch.json", seed=None)
    back = load_weights(path)
    assert isinstance(back, QuantisedNetwork)
    assert np.array_equal(back.Vq, qz.network.Vq) and np.array_equal(back.lut, qz.network.lut)
    assert np.array_equal(back.bound, qz.bound)
    X = np.random.default_rng(3).uniform(LO, HI, (200, 2))
    assert np.array_equal(quantised_outputs(back, X), quantised_outputs(qz.network, X))


def test_tampered_or_foreign_weights_are_refused(tmp_path, trained):
    net, _ = trained
    path = tmp_path / "w.json"
    save_weights(path, net, command="test", seed=1)
    doc = json.loads(path.read_text())
    doc["arrays"]["W"]["data"][3] += 1e-9
    path.write_text(json.dumps(doc))
    with pytest.raises(WeightsFileError, match="checksum"):
        load_weights(path)
    doc["version"] = 99
    path.write_text(json.dumps(doc))
    with pytest.raises(WeightsFileError, match="version"):
        load_weights(path)
    path.write_text("{not json")
    with pytest.raises(WeightsFileError):
        load_weights(path)
