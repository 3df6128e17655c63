"""Limit-parameter estimator: tracking, online learning of Δ, dynamic trim and limit commands."""

import math

import numpy as np
import pytest
from eps_blocks import pitch_schedule

from subeps.firmware_py.estimator import LimitParameterEstimator
from subeps.firmware_py.fixed_point import CONVERGED
from subeps.firmware_py.nn import OnlineNetwork
from subeps.firmware_py.schedule import SpeedSchedule

DT = 0.02
SPEED = 6.0
OMEGA, ZETA = 0.45, 0.7  # pitch_schedule() at 6 m/s


def true_delta(theta: float) -> float:
    """What the linear model misses: a trim moment and a loss of stiffness (rad/s²)."""
    return 0.04 - 0.05 * theta


class PitchPlant:
    """Closed-loop pitch θ̈ = −ω²(θ − θ_c) − 2ζω·q + Δ(θ), integrated finely."""

    def __init__(self):
        self.theta = 0.0
        self.q = 0.0

    def step(self, theta_c: float, dt: float = DT, sub: int = 10) -> None:
        h = dt / sub
        for _ in range(sub):
            a = -OMEGA**2 * (self.theta - theta_c) - 2 * ZETA * OMEGA * self.q
            a += true_delta(self.theta)
            self.q += a * h
            self.theta += self.q * h

    def settle(self, theta_c: float, t: float = 200.0) -> float:
        for _ in range(int(t / DT)):
            self.step(theta_c)
        return self.theta


def pitch_network() -> OnlineNetwork:
    return OnlineNetwork(4, 8, input_offset=[0.0, 0.0, 0.0, 5.0], input_scale=[0.5, 0.1, 0.5, 5.0],
                         gamma_w=5.0, gamma_v=1.0, kappa=0.01, taylor_term=False, seed=2)


def pitch_estimator(network: OnlineNetwork | None) -> LimitParameterEstimator:
    return LimitParameterEstimator(pitch_schedule(), relative_degree=2, gain_y=1.0,
                                   gain_rate=2.0, u_min=-0.6, u_max=0.6, network=network)


def excite(est: LimitParameterEstimator, plant: PitchPlant, t_end: float, seed: int = 0):
    """Random pitch orders held 15 s each; returns the estimation errors ξ."""
    rng = np.random.default_rng(seed)
    xis = []
    theta_c = 0.0
    for k in range(int(t_end / DT)):
        if k % int(15.0 / DT) == 0:
            theta_c = rng.uniform(-0.45, 0.45)
        est.update(plant.theta, plant.q, theta_c, SPEED, DT)
        xis.append(est.xi)
        plant.step(theta_c)
    return np.array(xis)


def test_pitch_schedule_is_the_second_order_approximation():
    est = pitch_estimator(None)
    est.update(0.0, 0.0, 0.0, SPEED, DT)
    assert est.a0 == pytest.approx(-OMEGA**2) and est.b0 == pytest.approx(OMEGA**2)
    assert est.a1 == pytest.approx(-2 * ZETA * OMEGA)


@pytest.fixture(scope="module")
def learned():
    est = pitch_estimator(pitch_network())
    plant = PitchPlant()
    xis = excite(est, plant, 900.0)
    return est, plant, xis


def test_online_learning_reduces_the_estimation_error(learned):
    _, _, xis = learned
    n = int(100.0 / DT)
    assert np.sqrt(np.mean(xis[-n:] ** 2)) < 0.3 * np.sqrt(np.mean(xis[:n] ** 2))


def test_learned_limit_command_holds_the_limit_the_linear_one_breaks(learned):
    est, _, _ = learned
    theta_max = 0.35
    u_nn = est.upper_limit_command(theta_max, 0.0)
    assert est.upper.converged and est.upper.status == CONVERGED
    # held open loop, the first learned limit command already lands near the limit ...
    first = PitchPlant().settle(u_nn)
    # ... and ordered at the limit in closed loop (estimator running) it settles on it
    plant = PitchPlant()
    for _ in range(int(300.0 / DT)):
        est.update(plant.theta, plant.q, u_nn, SPEED, DT)
        u_nn = est.upper_limit_command(theta_max, 0.0)
        plant.step(u_nn)
    settled_nn = plant.theta

    lin = pitch_estimator(None)
    u_lin = lin.upper_limit_command(theta_max, 0.0)
    assert u_lin == pytest.approx(theta_max)  # no Δ̂: the order itself
    settled_lin = PitchPlant().settle(u_lin)
    assert settled_lin - theta_max > 0.08  # the linear model's limit overshoots by ~5°
    assert abs(first - theta_max) < 0.03
    assert abs(settled_nn - theta_max) < 0.002
    # and the dynamic-trim prediction agrees with where the boat settled
    assert est.dynamic_trim() == pytest.approx(settled_nn, abs=0.01)


def test_limit_is_theta_max_minus_delta_over_omega_squared_when_delta_ignores_u():
    net = pitch_network()
    net.V[3, :] = 0.0  # row of the command input: Δ̂ does not depend on u
    net.W[:] = np.random.default_rng(0).uniform(-0.05, 0.05, net.W.shape)
    est = pitch_estimator(net)
    est.learn = False
    est.update(0.1, 0.0, 0.1, SPEED, DT)
    u = est.upper_limit_command(0.35, 0.0)
    d = net.predict(np.array([0.35, 0.0, 123.0, SPEED]))
    assert u == pytest.approx(0.35 - d / OMEGA**2, abs=1e-12)
    assert abs(d / OMEGA**2) > 0.01
    assert est.upper.iterations == 2
    low = est.lower_limit_command(-0.35, 0.0)
    assert low == pytest.approx(-0.35 - net.predict(np.array([-0.35, 0.0, 0.0, SPEED]))
                                / OMEGA**2, abs=1e-12)


def test_first_order_channel_tracks_and_predicts_trim():
    """Speed: U̇ = a₀U + b₀n + c₀ (+ an unmodelled drag); linear estimator, no network."""
    sched = SpeedSchedule([0.0, 10.0], {"a0": [-0.05, -0.05], "b0": [0.005, 0.005],
                                        "c0": [0.0, 0.0]})
    est = LimitParameterEstimator(sched, relative_degree=1, gain_y=0.5, u_min=-200.0,
                                  u_max=200.0, network=None)
    u, n = 0.0, 80.0
    for _ in range(int(400.0 / DT)):
        est.update(u, math.nan, n, u, DT)
        u += DT * (-0.05 * u + 0.005 * n - 0.002 * u * abs(u))
    assert est.dynamic_trim() == pytest.approx(8.0)  # b₀n/−a₀ of the model
    # the compensator holds the estimate within |Δ|/(k_y − a₀) of the measurement, where the
    # model alone would sit at its own trim, 8 m/s
    assert est.y_hat - u == pytest.approx(0.002 * u * u / (0.5 + 0.05), rel=0.02)
    assert abs(est.y_hat - u) < 0.1 * abs(8.0 - u)
    rpm = est.upper_limit_command(6.0, 0.0)
    assert rpm == pytest.approx(60.0)


def test_bad_measurements_do_not_raise_or_learn():
    net = pitch_network()
    est = pitch_estimator(net)
    W = net.W.copy()
    for bad in ((math.nan, 0.0), (0.1, math.nan), (math.inf, 0.0)):
        est.update(*bad, 0.1, SPEED, DT)
    assert est.faults == 3 and np.array_equal(net.W, W)
    assert math.isfinite(est.y_hat) and math.isfinite(est.dynamic_trim())
    assert est.update(0.1, 0.0, 0.1, SPEED, 0.0) == est.y_hat and est.faults == 4


def test_same_inputs_give_the_same_outputs_bit_for_bit():
    def run() -> list[float]:
        est = pitch_estimator(pitch_network())
        plant = PitchPlant()
        out = []
        for k in range(3000):
            theta_c = 0.4 * math.sin(0.01 * k)
            out.append(est.update(plant.theta, plant.q, theta_c, SPEED, DT))
            out.append(est.upper_limit_command(0.35, 0.0))
            out.append(est.lower_limit_command(-0.35, 0.0))
            plant.step(theta_c)
        return out

    assert run() == run()
