"""Online float network: it learns, e-modification and the norm clip bound the weights, the
kernels keep the learning state apart from the solver's probes and survive bad inputs."""

import math

import numpy as np
import pytest
from reference_network import float_outputs

from subeps.firmware_py import network
from subeps.firmware_py.network import Network

LO = np.array([-math.pi, -1.0])
HI = np.array([math.pi, 1.0])
GRID = np.stack(np.meshgrid(np.linspace(-math.pi, math.pi, 41), np.linspace(-1, 1, 21)),
                -1).reshape(-1, 2)


def target(x: np.ndarray) -> np.ndarray:
    return 0.3 * np.sin(x[..., 0]) * x[..., 1]


def rms_error(net: Network) -> float:
    return float(np.sqrt(np.mean((net.outputs(GRID) - target(GRID)) ** 2)))


def train(net: Network, steps: int, seed: int, noise: float = 0.0) -> None:
    rng = np.random.default_rng(seed)
    X = rng.uniform(LO, HI, (steps, 2))
    N = rng.normal(0.0, noise, steps) if noise else np.zeros(steps)
    for x, n in zip(X, N, strict=True):
        nu = net.forward(x)
        net.update(nu - 0.3 * math.sin(x[0]) * x[1] + n, 0.01)


@pytest.mark.parametrize("taylor,factor", [(True, 0.6), (False, 0.3)])
def test_online_update_learns_a_learnable_function(taylor, factor):
    net = Network(2, 10, input_scale=[math.pi, 1.0], gamma_w=5.0, gamma_v=10.0,
                  kappa=0.001, init_scale=2.0, seed=5, taylor_term=taylor)
    before = rms_error(net)
    train(net, 40_000, seed=105)
    assert rms_error(net) < factor * before


def test_e_modification_bounds_the_weights_under_persistent_noise():
    """ξ pure noise (nothing to learn): κ = 0 random-walks, κ > 0 stays in its invariant ball."""
    def max_norm(kappa: float) -> float:
        net = Network(2, 10, input_scale=[math.pi, 1.0], gamma_w=5.0, gamma_v=10.0,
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
    net = Network(2, 10, input_scale=[math.pi, 1.0], gamma_w=50.0, gamma_v=50.0,
                  kappa=0.0, w_max=0.5, v_max=2.0, seed=1)
    train(net, 3000, seed=2, noise=5.0)
    w, v = net.weight_norms()
    assert w <= 0.5 + 1e-12 and v <= 2.0 + 1e-12
    assert w > 0.49 and v > 1.9                    # the clip was reached, not just respected


def test_predict_leaves_the_learning_state_alone_and_step_is_update_then_forward():
    a = Network(2, 6, seed=4, gamma_w=2.0)
    b = Network(2, 6, seed=4, gamma_w=2.0)
    x1, x2, probe = np.array([0.3, -0.2]), np.array([0.1, 0.5]), np.array([2.0, 2.0])
    a.forward(x1)
    b.forward(x1)
    b.predict(probe)
    a.update(0.4, 0.05)
    ya = a.forward(x2)
    yb = b.step(x2, 0.4, 0.05)
    assert ya == yb
    assert np.array_equal(a.W, b.W) and np.array_equal(a.V, b.V)
    assert not np.array_equal(a.W, Network(2, 6, seed=4, gamma_w=2.0).W)   # it did learn


def test_non_finite_error_skips_the_step():
    net = Network(2, 4, seed=0)
    net.forward(np.array([0.1, 0.2]))
    W = net.W.copy()
    net.update(math.nan, 0.01)
    net.update(math.inf, 0.01)
    net.update(0.3, math.nan)
    net.update(0.3, 0.0)
    assert np.array_equal(net.W, W)
    assert math.isnan(net.forward(np.array([math.nan, 0.2])))
    net.update(0.3, 0.01)  # a NaN input must not poison the weights
    assert np.array_equal(net.W, W) and np.all(np.isfinite(net.V))
    net.forward(np.array([0.1, 0.2]))
    net.update(0.3, 0.01)
    assert not np.array_equal(net.W, W)            # a good step does change them


def test_wrong_input_length_gives_nan_and_leaves_the_state():
    net = Network(2, 4, seed=0)
    before = net.state.copy()
    assert math.isnan(net.forward(np.zeros(3)))
    assert math.isnan(net.predict(np.zeros(1)))
    assert math.isnan(net.step(np.zeros(3), 0.1, 0.01))
    assert net.state.tobytes() == before.tobytes()


def test_kernel_matches_the_numpy_reference():
    net = Network(3, 7, input_offset=[1.0, -2.0, 0.5], input_scale=[2.0, 0.5, 3.0], seed=8,
                  init_scale=1.5, W=np.random.default_rng(8).normal(0.0, 0.5, 8))
    X = np.random.default_rng(9).normal(0.0, 2.0, (500, 3))
    np.testing.assert_allclose(net.outputs(X), float_outputs(net, X), rtol=0, atol=1e-13)
    assert np.array_equal(net.outputs(X), np.array([net.predict(x) for x in X]))


def test_reset_restores_the_initial_weights():
    net = Network(2, 5, seed=3, gamma_w=2.0, gamma_v=2.0)
    V0, W0 = net.V.copy(), net.W.copy()
    train(net, 200, seed=1)
    assert not np.array_equal(net.V, V0)
    network._reset_a(net.state, net.params)
    assert np.array_equal(net.V, V0) and np.array_equal(net.W, W0)


def test_configuration_is_checked():
    with pytest.raises(ValueError, match="n_hidden"):
        Network(2, network.MAX_HIDDEN + 1)
    with pytest.raises(ValueError, match="input_scale"):
        Network(2, 4, input_scale=[1.0, 0.0])
    with pytest.raises(ValueError, match="V must be"):
        Network(2, 4, V=np.zeros((2, 4)))
    with pytest.raises(ValueError, match="one output"):
        Network(2, 4, 2)
