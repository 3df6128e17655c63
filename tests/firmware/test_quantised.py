"""Quantised network: integer formats with stated scales, within its stated bound of the float
network, bit-exact against the independent NumPy reference, deterministic, robust."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_network import float_outputs, quantised_outputs

from subeps.firmware_py.network import Network
from subeps.firmware_py.quantised import LUT_SIZE, QuantisedNetwork
from subeps.firmware_py.quantiser import quantise, tanh_table

LO = np.array([-math.pi, -1.0])
HI = np.array([math.pi, 1.0])


def random_network(seed: int, n_in: int = 2, n_h: int = 10, scale: float = 1.0):
    rng = np.random.default_rng(seed)
    return Network(n_in, n_h, input_scale=np.ones(n_in), seed=seed, init_scale=2.0,
                   W=rng.normal(0.0, scale / math.sqrt(n_h), (n_h + 1, 1)))


@pytest.fixture(scope="module")
def trained():
    net = Network(2, 10, input_scale=[math.pi, 1.0], gamma_w=5.0, gamma_v=10.0,
                  kappa=0.001, init_scale=2.0, seed=5, taylor_term=False)
    rng = np.random.default_rng(105)
    for x in rng.uniform(LO, HI, (20_000, 2)):
        nu = net.forward(x)
        net.update(nu - 0.3 * math.sin(x[0]) * x[1], 0.01)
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
        assert nq == quantised_outputs(q, x)[0]  # kernel is bit-exact to the reference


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
    assert np.array_equal(first, quantised_outputs(q, X))
    assert np.array_equal(first, q.outputs(X))
    # integer in, integer out: the output is the int32 accumulator times a power of two
    assert first[-1] == int(q.acc2[0]) * q.out_scale


def test_quantised_inference_survives_bad_inputs(trained):
    _, qz = trained
    q = qz.network
    for bad in ([math.nan, 0.0], [math.inf, -math.inf], [1e300, -1e300]):
        assert math.isfinite(q.predict(np.array(bad)))
    assert math.isnan(q.predict(np.zeros(3)))          # wrong length: no output


def test_tanh_table():
    t = tanh_table()
    z = -8.0 + np.arange(LUT_SIZE) / 64.0
    assert np.max(np.abs(t / 32768.0 - np.tanh(z))) <= 2.0 ** -15
    assert t[LUT_SIZE // 2] == 0 and t.max() == 32767 and t.min() == -32767


def test_values_that_do_not_fit_are_refused(trained):
    _, qz = trained
    q = qz.network
    args = (q.in_offset, q.in_gain, q.Vq, q.bias1, q.v_exponent, q.Wq, q.bias2, q.w_exponent,
            q.lut)
    bad_v = q.Vq.astype(np.int64)
    bad_v[0, 0] = 128
    with pytest.raises(ValueError, match="int8"):
        QuantisedNetwork(args[0], args[1], bad_v, *args[3:])
    big = np.full_like(q.Vq, 127)
    with pytest.raises(ValueError, match="overflow"):
        QuantisedNetwork(args[0], args[1], big, np.full(q.n_hidden, 2**31 - 1), *args[4:])
    with pytest.raises(ValueError, match="tanh table"):
        QuantisedNetwork(*args[:8], q.lut[:-1])
