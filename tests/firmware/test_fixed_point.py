"""Dynamic-trim fixed-point solver: contraction, damping, saturation, failure and fallback."""

import math

import numpy as np
import pytest

from subeps.firmware_py.fixed_point import (
    CONVERGED,
    DIVERGED,
    MAX_ITERATIONS,
    NO_AUTHORITY,
    NON_FINITE,
    SATURATED,
    DynamicTrimSolver,
)
from subeps.firmware_py.nn import OnlineNetwork, quantise

# closed-loop pitch as a second-order system: a₀ = −ω², b₀ = ω² (so u_lim = y_lim − Δ̂/ω²)
A0, B0, C0 = -0.25, 0.25, 0.01
Y_LIM = 0.35


def linear_delta(slope_over_b0: float, offset: float = 0.02):
    def delta(y, xs, u):
        return slope_over_b0 * B0 * u + offset
    return delta


def analytic(slope_over_b0: float, offset: float = 0.02) -> float:
    return -(A0 * Y_LIM + C0 + offset) / (B0 * (1.0 + slope_over_b0))


def solver(**kw) -> DynamicTrimSolver:
    args = dict(u_min=-1.0, u_max=1.0, tolerance=1e-10, max_iterations=60)
    args.update(kw)
    return DynamicTrimSolver(**args)


def test_converges_to_analytic_limit_where_contraction_holds():
    s = solver()
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(0.5), None, 0.0, -0.5)
    assert s.converged and s.status == CONVERGED
    assert u == pytest.approx(analytic(0.5), abs=1e-9)
    assert abs(s.residual) < 1e-9
    assert s.slope == pytest.approx(-0.5) and s.relaxation == 1.0


def test_no_modelling_error_gives_the_linear_limit_in_two_evaluations():
    s = solver()
    u = s.solve(Y_LIM, A0, B0, 0.0, lambda y, xs, u: 0.0, None, 0.0, -0.5)
    assert u == pytest.approx(Y_LIM) and s.iterations == 2


def test_damps_and_converges_where_plain_iteration_diverges():
    plain = [0.0]
    for _ in range(20):  # undamped map has slope −1.5: it diverges
        plain.append(-(A0 * Y_LIM + C0 + linear_delta(1.5)(Y_LIM, None, plain[-1])) / B0)
    assert abs(plain[-1] - analytic(1.5)) > 10 * abs(plain[1] - analytic(1.5))
    s = solver(u_min=-1e6, u_max=1e6)
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(1.5), None, 0.0, -0.5)
    assert s.converged and s.status == CONVERGED
    assert u == pytest.approx(analytic(1.5), abs=1e-9)
    assert s.relaxation == pytest.approx(1.0 / 2.5) and s.iterations <= 5


def test_nonlinear_modelling_error_within_contraction():
    def delta(y, xs, u):
        return 0.1 * math.sin(3.0 * u) + 0.05 * y

    s = solver()
    u = s.solve(Y_LIM, A0, B0, C0, delta, None, 0.0, -0.5)
    assert s.converged
    assert abs(A0 * Y_LIM + B0 * u + C0 + delta(Y_LIM, None, u)) < 1e-9


def test_limit_beyond_command_range_saturates_on_the_bound():
    assert analytic(0.5) > 0.1
    s = solver(u_min=-0.1, u_max=0.1)
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(0.5), None, 0.0, -0.1)
    assert u == 0.1 and s.converged and s.status == SATURATED
    assert s.residual < 0.0  # at u_max y still settles below its limit: the limit is inactive


def test_anti_contracting_modelling_error_falls_back_and_reports():
    s = solver()
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(-2.0), None, 0.0, -0.3)
    assert not s.converged and s.status == DIVERGED
    assert u == -0.3 and s.u_lim == -0.3 and math.isnan(s.residual)
    assert s.failures == 1


def test_erratic_modelling_error_is_bounded_by_the_iteration_count():
    def erratic(y, xs, u):  # jumps by several b₀ for tiny changes of u
        return 3.0 * B0 * math.sin(1e3 * u)

    s = solver(max_iterations=8, patience=100)
    u = s.solve(Y_LIM, A0, B0, C0, erratic, None, 0.0, -0.3)
    assert not s.converged and s.status in (MAX_ITERATIONS, DIVERGED)
    assert s.iterations <= 8 and u == -0.3


def test_non_finite_and_no_authority():
    s = solver()
    assert s.solve(Y_LIM, A0, B0, C0, lambda y, xs, u: math.nan, None, 0.0, -0.3) == -0.3
    assert s.status == NON_FINITE
    assert s.solve(math.nan, A0, B0, C0, linear_delta(0.5), None, 0.0, -0.3) == -0.3
    assert s.status == NON_FINITE
    assert s.solve(Y_LIM, A0, 0.0, C0, linear_delta(0.5), None, 0.0, math.inf) == 0.0
    assert s.status == NO_AUTHORITY  # a non-finite safe value falls back to mid-range


def test_with_the_quantised_network_as_modelling_error():
    net = OnlineNetwork(2, 6, input_scale=[0.5, 1.0], seed=3)
    net.W[:] = np.random.default_rng(3).uniform(-0.02, 0.02, net.W.shape)
    q = quantise(net, [-0.5, -1.0], [0.5, 1.0]).network
    x = np.zeros(2)

    def delta(y, xs, u):
        x[0] = y
        x[1] = u
        return q.predict(x)

    s = solver(tolerance=1e-9)
    u = s.solve(Y_LIM, A0, B0, C0, delta, None, 0.0, -0.3)
    assert s.converged
    # the quantised map is piecewise constant at its resolution: the fixed point is exact there
    assert abs(A0 * Y_LIM + B0 * u + C0 + delta(Y_LIM, None, u)) <= abs(B0) * 1e-9
