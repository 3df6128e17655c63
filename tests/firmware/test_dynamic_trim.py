"""Dynamic-trim fixed-point solver: contraction, damping, saturation, failure and fallback; and
bit for bit the same as the plain-Python reference solver, for analytic Δ̂ and for the EPS's
own Δ̂ inside the estimator's compiled solve."""

import math

import numpy as np
import pytest
import reference_dynamic_trim as ref

from subeps.firmware_py import dynamic_trim as dt
from subeps.firmware_py import estimator, model_error
from subeps.firmware_py.eps import PARAMS, STATE
from subeps.firmware_py.eps_data import load_params
from subeps.firmware_py.network import Network
from subeps.firmware_py.quantiser import quantise
from subeps.firmware_py.record import kernel

# closed-loop pitch as a second-order system: a₀ = −ω², b₀ = ω² (so u_lim = y_lim − Δ̂/ω²)
A0, B0, C0 = -0.25, 0.25, 0.01
Y_LIM = 0.35
FIELDS = ("u_lim", "converged", "status", "iterations", "residual", "slope", "relaxation",
          "failures")


class Solver:
    """The compiled solver's records, driven from Python with a Python Δ̂ (tests only)."""

    def __init__(self, u_min=-1.0, u_max=1.0, tolerance=1e-10, max_iterations=60,
                 min_relaxation=0.05, patience=3):
        self.params = dt.PARAMS.new()
        self.state = dt.STATE.new()
        self.p, self.s = self.params[0], self.state[0]
        for k, v in dict(u_min=u_min, u_max=u_max, tolerance=tolerance,
                         max_iterations=max_iterations, min_relaxation=min_relaxation,
                         patience=patience).items():
            self.p[k] = v

    def solve(self, y_lim, a0, b0, c0, delta, xs, u_start, u_safe) -> float:
        s, p = self.s, self.p
        if dt.begin(s, p, y_lim, a0, b0, c0, u_start, u_safe):
            while dt.advance(s, p, delta(y_lim, xs, float(s["u"]))):
                pass
        return float(s["u_lim"])

    def __getattr__(self, name):
        v = self.s[name]
        return bool(v) if name == "converged" else (int(v) if v.dtype.kind == "i" else float(v))


def linear_delta(slope_over_b0: float, offset: float = 0.02):
    def delta(y, xs, u):
        return slope_over_b0 * B0 * u + offset
    return delta


def analytic(slope_over_b0: float, offset: float = 0.02) -> float:
    return -(A0 * Y_LIM + C0 + offset) / (B0 * (1.0 + slope_over_b0))


def test_converges_to_analytic_limit_where_contraction_holds():
    s = Solver()
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(0.5), None, 0.0, -0.5)
    assert s.converged and s.status == dt.CONVERGED
    assert u == pytest.approx(analytic(0.5), abs=1e-9)
    assert abs(s.residual) < 1e-9
    assert s.slope == pytest.approx(-0.5) and s.relaxation == 1.0


def test_no_modelling_error_gives_the_linear_limit_in_two_evaluations():
    s = Solver()
    u = s.solve(Y_LIM, A0, B0, 0.0, lambda y, xs, u: 0.0, None, 0.0, -0.5)
    assert u == pytest.approx(Y_LIM) and s.iterations == 2


def test_damps_and_converges_where_plain_iteration_diverges():
    plain = [0.0]
    for _ in range(20):  # undamped map has slope −1.5: it diverges
        plain.append(-(A0 * Y_LIM + C0 + linear_delta(1.5)(Y_LIM, None, plain[-1])) / B0)
    assert abs(plain[-1] - analytic(1.5)) > 10 * abs(plain[1] - analytic(1.5))
    s = Solver(u_min=-1e6, u_max=1e6)
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(1.5), None, 0.0, -0.5)
    assert s.converged and s.status == dt.CONVERGED
    assert u == pytest.approx(analytic(1.5), abs=1e-9)
    assert s.relaxation == pytest.approx(1.0 / 2.5) and s.iterations <= 5


def test_nonlinear_modelling_error_within_contraction():
    def delta(y, xs, u):
        return 0.1 * math.sin(3.0 * u) + 0.05 * y

    s = Solver()
    u = s.solve(Y_LIM, A0, B0, C0, delta, None, 0.0, -0.5)
    assert s.converged
    assert abs(A0 * Y_LIM + B0 * u + C0 + delta(Y_LIM, None, u)) < 1e-9


def test_limit_beyond_command_range_saturates_on_the_bound():
    assert analytic(0.5) > 0.1
    s = Solver(u_min=-0.1, u_max=0.1)
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(0.5), None, 0.0, -0.1)
    assert u == 0.1 and s.converged and s.status == dt.SATURATED
    assert s.residual < 0.0  # at u_max y still settles below its limit: the limit is inactive


def test_anti_contracting_modelling_error_falls_back_and_reports():
    s = Solver()
    u = s.solve(Y_LIM, A0, B0, C0, linear_delta(-2.0), None, 0.0, -0.3)
    assert not s.converged and s.status == dt.DIVERGED
    assert u == -0.3 and s.u_lim == -0.3 and math.isnan(s.residual)
    assert s.failures == 1


def test_erratic_modelling_error_is_bounded_by_the_iteration_count():
    def erratic(y, xs, u):  # jumps by several b₀ for tiny changes of u
        return 3.0 * B0 * math.sin(1e3 * u)

    s = Solver(max_iterations=8, patience=100)
    u = s.solve(Y_LIM, A0, B0, C0, erratic, None, 0.0, -0.3)
    assert not s.converged and s.status in (dt.MAX_ITERATIONS, dt.DIVERGED)
    assert s.iterations <= 8 and u == -0.3


def test_non_finite_and_no_authority():
    s = Solver()
    assert s.solve(Y_LIM, A0, B0, C0, lambda y, xs, u: math.nan, None, 0.0, -0.3) == -0.3
    assert s.status == dt.NON_FINITE
    assert s.solve(math.nan, A0, B0, C0, linear_delta(0.5), None, 0.0, -0.3) == -0.3
    assert s.status == dt.NON_FINITE and s.iterations == 0
    assert s.solve(Y_LIM, A0, 0.0, C0, linear_delta(0.5), None, 0.0, math.inf) == 0.0
    assert s.status == dt.NO_AUTHORITY  # a non-finite safe value falls back to mid-range
    assert s.failures == 3


def test_with_the_quantised_network_as_modelling_error():
    net = Network(2, 6, input_scale=[0.5, 1.0], seed=3)
    net.W[:] = np.random.default_rng(3).uniform(-0.02, 0.02, net.W.shape)
    q = quantise(net, [-0.5, -1.0], [0.5, 1.0]).network
    x = np.zeros(2)

    def delta(y, xs, u):
        x[0] = y
        x[1] = u
        return q.predict(x)

    s = Solver(tolerance=1e-9)
    u = s.solve(Y_LIM, A0, B0, C0, delta, None, 0.0, -0.3)
    assert s.converged
    # the quantised map is piecewise constant at its resolution: the fixed point is exact there
    assert abs(A0 * Y_LIM + B0 * u + C0 + delta(Y_LIM, None, u)) <= abs(B0) * 1e-9


def _same(a, b) -> None:
    for f in FIELDS:
        va, vb = getattr(a, f), getattr(b, f)
        assert type(va) is type(vb) and repr(va) == repr(vb), (f, va, vb)


@pytest.mark.parametrize("kind", ["linear", "sine", "erratic", "nan"])
def test_compiled_solver_is_the_reference_bit_for_bit(kind):
    rng = np.random.default_rng({"linear": 1, "sine": 2, "erratic": 3, "nan": 4}[kind])
    for k in range(400):
        slope = rng.uniform(-3.0, 3.0)
        off = rng.normal() * 0.05

        def delta(y, xs, u, slope=slope, off=off):
            if kind == "linear":
                return slope * B0 * u + off
            if kind == "sine":
                return 0.2 * math.sin(slope * 4.0 * u) + off * y
            if kind == "erratic":
                return 3.0 * B0 * math.sin(1e3 * u + slope)
            return math.nan if u > 0.2 else slope * B0 * u
        cfg = dict(u_min=-rng.uniform(0.1, 2.0), u_max=rng.uniform(0.1, 2.0),
                   tolerance=10.0 ** rng.uniform(-10, -2), max_iterations=int(rng.integers(1, 30)),
                   min_relaxation=rng.uniform(0.01, 1.0), patience=int(rng.integers(1, 5)))
        a, b = Solver(**cfg), ref.DynamicTrimSolver(**cfg)
        args = (rng.uniform(-1.0, 1.0), -rng.uniform(0.01, 1.0),
                rng.uniform(0.01, 1.0) * (1 if k % 5 else 1e-13), rng.normal() * 0.01)
        u0, us = rng.uniform(-2.0, 2.0), (rng.uniform(-1.0, 1.0) if k % 7 else math.nan)
        for _ in range(2):           # a second solve starts from the first one's state
            assert repr(a.solve(*args, delta, None, u0, us)) == repr(
                b.solve(*args, delta, None, u0, us))
            _same(a, b)


@kernel
def _at_trim(se, pe, x, limit):
    return model_error.at_trim(se.model, pe.model, x, limit)


@pytest.mark.parametrize("prior", [True, False])
def test_the_estimators_compiled_solve_is_the_reference_with_the_eps_model_error(prior):
    """upper_limit_command (one compiled call: begin/advance around the model-error network)
    against the reference solver with the same Δ̂ evaluated from Python."""
    p, s = PARAMS.new()[0], STATE.new()[0]
    load_params(p, "suboff70", 0.05, prior=prior)
    rng = np.random.default_rng(7)
    x = np.zeros(4)
    for ch in ("depth", "pitch", "speed"):
        pe, se = p[ch], s[ch]
        sol = pe["solver"]
        lo, hi = float(sol["u_min"]), float(sol["u_max"])
        b = ref.DynamicTrimSolver(u_min=lo, u_max=hi, tolerance=float(sol["tolerance"]),
                                  max_iterations=int(sol["max_iterations"]),
                                  min_relaxation=float(sol["min_relaxation"]),
                                  patience=int(sol["patience"]))

        def delta(y, speed, u, se=se, pe=pe):
            x[:] = (y, 0.0, u, speed)
            return _at_trim(se, pe, x, float(pe["delta_limit"]))
        for k in range(500):
            speed = rng.uniform(0.0, 11.0)
            cmd = rng.uniform(lo, hi)
            y_lim = rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo))
            u_safe = rng.uniform(lo, hi) if k % 7 else math.nan
            estimator.coefficients(se, pe, speed)
            se["speed"], se["command"] = speed, cmd
            warm = bool(k % 3)                 # warm start from the last solution or not
            se["upper"]["converged"] = se["upper"]["converged"] and warm
            b.converged = b.converged and warm
            start = b.u_lim if b.converged else cmd
            got = estimator.upper_limit_command(se, pe, y_lim, u_safe)
            want = b.solve(y_lim, float(se["a0"]), float(se["b0"]), float(se["c0"]), delta,
                           speed, start, u_safe)
            assert repr(got) == repr(want)
            up = se["upper"]
            for f in FIELDS:
                va = up[f].item()
                vb = getattr(b, f)
                assert repr(type(vb)(va)) == repr(vb), (ch, k, f, va, vb)
