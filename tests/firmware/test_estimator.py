"""Limit-parameter estimator: tracking, online learning of Δ, dynamic trim and limit commands."""

import math

import numpy as np
import pytest
from eps_blocks import Estimator, make_estimator

from subeps.firmware_py.dynamic_trim import CONVERGED
from subeps.firmware_py.network import Network

DT = 0.02
SPEED = 6.0
OMEGA, ZETA = 0.45, 0.7  # the pitch table at 6 m/s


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


PITCH_NETWORK = dict(input_offset=[0.0, 0.0, 0.0, 5.0], input_scale=[0.5, 0.1, 0.5, 5.0],
                     gamma_w=5.0, gamma_v=1.0, kappa=0.01, taylor_term=False, seed=2)


def pitch_estimator(with_network: bool) -> Estimator:
    return Estimator(*make_estimator(PITCH_NETWORK if with_network else None))


def excite(est: Estimator, plant: PitchPlant, t_end: float, seed: int = 0):
    """Random pitch orders held 15 s each; returns the estimation errors ξ."""
    rng = np.random.default_rng(seed)
    xis = []
    theta_c = 0.0
    for k in range(int(t_end / DT)):
        if k % int(15.0 / DT) == 0:
            theta_c = rng.uniform(-0.45, 0.45)
        est.update(theta_c, plant.theta, plant.q, SPEED, DT)
        xis.append(est.xi)
        plant.step(theta_c)
    return np.array(xis)


def test_pitch_table_is_the_second_order_approximation():
    est = pitch_estimator(False)
    est.update(0.0, 0.0, 0.0, SPEED, DT)
    assert est.a0 == pytest.approx(-OMEGA**2) and est.b0 == pytest.approx(OMEGA**2)
    assert est.a1 == pytest.approx(-2 * ZETA * OMEGA)
    est.update(0.0, 0.0, 0.0, 4.5, DT)             # between breakpoints: interpolated
    assert est.a0 == pytest.approx(-0.5 * (0.3**2 + 0.45**2))
    est.update(0.0, 0.0, 0.0, 99.0, DT)            # beyond the table: the end value held
    assert est.b0 == pytest.approx(0.36)
    est.update(0.0, 0.0, 0.0, math.nan, DT)        # no speed: the last one held
    assert est.b0 == pytest.approx(0.36) and est.speed == 99.0


@pytest.fixture(scope="module")
def learned():
    est = pitch_estimator(True)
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
    assert est.upper["converged"] and est.upper["status"] == CONVERGED
    # held open loop, the first learned limit command already lands near the limit ...
    first = PitchPlant().settle(u_nn)
    # ... and ordered at the limit in closed loop (estimator running) it settles on it
    plant = PitchPlant()
    for _ in range(int(300.0 / DT)):
        est.update(u_nn, plant.theta, plant.q, SPEED, DT)
        u_nn = est.upper_limit_command(theta_max, 0.0)
        plant.step(u_nn)
    settled_nn = plant.theta

    lin = pitch_estimator(False)
    u_lin = lin.upper_limit_command(theta_max, 0.0)
    assert u_lin == pytest.approx(theta_max)  # no Δ̂: the order itself
    settled_lin = PitchPlant().settle(u_lin)
    assert settled_lin - theta_max > 0.08  # the linear model's limit overshoots by ~5°
    assert abs(first - theta_max) < 0.03
    assert abs(settled_nn - theta_max) < 0.002
    # and the dynamic-trim prediction agrees with where the boat settled
    assert est.dynamic_trim() == pytest.approx(settled_nn, abs=0.01)


def test_limit_is_theta_max_minus_delta_over_omega_squared_when_delta_ignores_u():
    est = pitch_estimator(True)
    V, W = est.online()
    V[3, :] = 0.0  # row of the command input: Δ̂ does not depend on u
    W[:] = np.random.default_rng(0).uniform(-0.05, 0.05, W.shape)
    est.learn = False
    est.update(0.1, 0.1, 0.0, SPEED, DT)
    u = est.upper_limit_command(0.35, 0.0)
    net = Network(4, 8)
    net.params[0] = est.p["model"]["online"]
    net.state[0] = est.s["model"]["online"]
    d = net.predict(np.array([0.35, 0.0, 123.0, SPEED]))
    assert u == pytest.approx(0.35 - d / OMEGA**2, abs=1e-12)
    assert abs(d / OMEGA**2) > 0.01
    assert est.upper["iterations"] == 2
    low = est.lower_limit_command(-0.35, 0.0)
    assert low == pytest.approx(-0.35 - net.predict(np.array([-0.35, 0.0, 0.0, SPEED]))
                                / OMEGA**2, abs=1e-12)


def _speed_table(pe) -> None:
    pe["n_rows"] = 2
    pe["speed_mps"][:2] = (0.0, 10.0)
    pe["a0"][:2] = -0.05
    pe["b0"][:2] = 0.005
    pe["c0"][:2] = 0.0


def test_first_order_channel_tracks_and_predicts_trim():
    """Speed: U̇ = a₀U + b₀n + c₀ (+ an unmodelled drag); linear estimator, no network."""
    est = Estimator(*make_estimator(None, relative_degree=1, gain_y=0.5, gain_rate=0.0,
                                    u_min=-200.0, u_max=200.0, table=_speed_table))
    u, n = 0.0, 80.0
    for _ in range(int(400.0 / DT)):
        est.update(n, u, math.nan, u, DT)
        u += DT * (-0.05 * u + 0.005 * n - 0.002 * u * abs(u))
    assert est.dynamic_trim() == pytest.approx(8.0)  # b₀n/−a₀ of the model
    # the compensator holds the estimate within |Δ|/(k_y − a₀) of the measurement, where the
    # model alone would sit at its own trim, 8 m/s
    assert est.y_hat - u == pytest.approx(0.002 * u * u / (0.5 + 0.05), rel=0.02)
    assert abs(est.y_hat - u) < 0.1 * abs(8.0 - u)
    rpm = est.upper_limit_command(6.0, 0.0)
    assert rpm == pytest.approx(60.0)


def test_bad_measurements_do_not_raise_or_learn():
    est = pitch_estimator(True)
    _, W = est.online()
    W0 = W.copy()
    for bad in ((math.nan, 0.0), (0.1, math.nan), (math.inf, 0.0)):
        est.update(0.1, *bad, SPEED, DT)
    assert est.faults == 3 and np.array_equal(W, W0)
    assert math.isfinite(est.y_hat) and math.isfinite(est.dynamic_trim())
    assert est.update(0.1, 0.1, 0.0, SPEED, 0.0) == est.y_hat and est.faults == 4
    assert est.update(0.1, 0.1, 0.0, SPEED, math.nan) == est.y_hat and est.faults == 5
    est.update(math.nan, 0.1, 0.0, SPEED, DT)       # no order: the last one held
    assert est.command == 0.1
    est.update(0.1, 0.2, 0.01, SPEED, DT)
    assert not np.array_equal(W, W0)                # a good tick learns


def test_reset_puts_the_estimate_on_the_measurement_and_forgets_the_learning(learned):
    est = pitch_estimator(True)
    excite(est, PitchPlant(), 20.0)
    V, W = est.online()
    assert np.any(W != 0.0)
    est.reset(0.2, -0.01)
    assert est.y_hat == 0.2 and est.rate_hat == -0.01 and est.xi == 0.0
    assert np.all(W == 0.0) and np.array_equal(V, est.p["model"]["online"]["V0"][:5, :8])


def test_same_inputs_give_the_same_outputs_bit_for_bit():
    def run() -> list[float]:
        est = pitch_estimator(True)
        plant = PitchPlant()
        out = []
        for k in range(3000):
            theta_c = 0.4 * math.sin(0.01 * k)
            out.append(est.update(theta_c, plant.theta, plant.q, SPEED, DT))
            out.append(est.upper_limit_command(0.35, 0.0))
            out.append(est.lower_limit_command(-0.35, 0.0))
            plant.step(theta_c)
        return out

    a, b = run(), run()
    assert np.array(a).tobytes() == np.array(b).tobytes()
