"""The EPS's Python front end for the tests, and representative instances of the EPS blocks
and their per-tick kernels.

Shared by the estimator tests and the allocation test so that they exercise the same thing: a
channel with a 4-input, 8-hidden network, a quantised network, a solver, a limiter, and the
whole EPS. (The tick's timing per stage is `subeps bench firmware`'s.)
Kernels are called on record *views* (``a[0]``), as the firmware's compiled tick calls them.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from subeps.firmware_py import (
    dynamic_trim,
    estimator,
    limiter,
    model_error,
    network,
    quantised,
)
from subeps.firmware_py import eps as E
from subeps.firmware_py import override as override_
from subeps.firmware_py.eps import PARAMS, STATE
from subeps.firmware_py.eps_data import load_params
from subeps.firmware_py.network import Network
from subeps.firmware_py.quantiser import quantise
from subeps.firmware_py.record import fill, kernel

SPEEDS = (1.0, 3.0, 6.0, 10.0)
OMEGA = (0.15, 0.3, 0.45, 0.6)
ZETA = 0.7


def set_pitch_table(pe) -> None:
    """Closed-loop pitch channel as a second-order system ω(U), ζ = 0.7 (illustrative)."""
    n = len(SPEEDS)
    pe["n_rows"] = n
    pe["speed_mps"][:n] = SPEEDS
    pe["a0"][:n] = [-w * w for w in OMEGA]
    pe["a1"][:n] = [-2 * ZETA * w for w in OMEGA]
    pe["b0"][:n] = [w * w for w in OMEGA]
    pe["c0"][:n] = 0.0


NETWORK = dict(input_offset=[0.0, 0.0, 0.0, 5.0], input_scale=[0.5, 0.1, 0.5, 5.0],
               gamma_w=5.0, gamma_v=2.0, kappa=0.01)
"""Network for Δ̂(y, ẏ, u, U) of the pitch channel."""


def make_estimator(net: dict | None = None, *, relative_degree: int = 2, gain_y: float = 1.0,
                   gain_rate: float = 2.0, u_min: float = -0.6, u_max: float = 0.6,
                   tolerance: float = 1e-6, max_iterations: int = 12, table=set_pitch_table):
    """(params, state) of an estimator: the pitch table, gains, and (if ``net`` gives the
    online network's arguments) a model error with that network and no prior."""
    p, s = estimator.PARAMS.new(), estimator.STATE.new()
    pe = p[0]
    fill(estimator.PARAMS, pe, dict(gain_y=gain_y, gain_rate=gain_rate, rate_weight=0.0),
         "test", skip=("relative_degree", "delta_limit", "learn", "n_rows"))
    pe["relative_degree"] = relative_degree
    table(pe)
    fill(dynamic_trim.PARAMS, pe["solver"], dict(u_min=u_min, u_max=u_max, tolerance=tolerance,
                                                 max_iterations=max_iterations,
                                                 min_relaxation=0.05, patience=3), "test")
    pm = pe["model"]
    pm["prior_limit"] = pm["online_limit"] = pm["online_trim_limit"] = math.inf
    if net is not None:
        network.configure(pm["online"], 4, net.get("n_hidden", 8),
                          **{k: v for k, v in net.items() if k != "n_hidden"})
        pm["has_online"] = True
    _est_reset(s, p, 0.0, 0.0)
    return p, s


class Estimator:
    """Test-side front end of an estimator's records (the firmware calls the kernels)."""

    def __init__(self, params, state):
        self.params, self.state = params, state
        self.p, self.s = params[0], state[0]

    @property
    def learn(self) -> bool:
        return bool(self.p["learn"])

    @learn.setter
    def learn(self, on: bool) -> None:
        self.p["learn"] = on

    def __getattr__(self, name):
        if name in ("upper", "lower"):
            return self.s[name]
        return self.s[name].item()

    def online(self):
        """Views of the online network's V and W (sizes in use)."""
        on, po = self.s["model"]["online"], self.p["model"]["online"]
        n_in, n_h = int(po["n_inputs"]), int(po["n_hidden"])
        return on["V"][:n_in + 1, :n_h], on["W"][:n_h + 1]

    def reset(self, y, rate=0.0):
        _est_reset(self.state, self.params, y, rate)

    def update(self, u, y, y_rate, speed, dt):
        return _est_update(self.state, self.params, u, y, y_rate, speed, dt)

    def dynamic_trim(self):
        return _est_trim(self.state)

    def upper_limit_command(self, y_max, u_safe):
        return _est_upper(self.state, self.params, y_max, u_safe)

    def lower_limit_command(self, y_min, u_safe):
        return _est_lower(self.state, self.params, y_min, u_safe)


@kernel
def _est_reset(s, p, y, rate):
    estimator.reset(s[0], p[0], y, rate)


@kernel
def _est_update(s, p, u, y, y_rate, speed, dt):
    return estimator.update(s[0], p[0], u, y, y_rate, speed, dt)


@kernel
def _est_trim(s):
    return estimator.predicted_trim(s[0])


@kernel
def _est_upper(s, p, y, u_safe):
    return estimator.upper_limit_command(s[0], p[0], y, u_safe)


@kernel
def _est_lower(s, p, y, u_safe):
    return estimator.lower_limit_command(s[0], p[0], y, u_safe)


@kernel
def eps_tick(s, p, now, z, zd, th, q, u, dt, speed_order, depth_order, pitch_cmd) -> float:
    """The EPS part of one firmware tick: measure and the three limits."""
    E.measure(s, p, now, z, zd, th, q, u, dt)
    E.limit_speed(s, p, speed_order, z, u, dt)
    E.limit_depth(s, p, depth_order, z, u, dt)
    return E.limit_pitch(s, p, pitch_cmd, th, u, dt)


@kernel
def eps_tick_a(s, p, now, z, zd, th, q, u, dt, speed_order, depth_order, pitch_cmd) -> float:
    return eps_tick(s[0], p[0], now, z, zd, th, q, u, dt, speed_order, depth_order, pitch_cmd)


def per_tick_calls() -> dict[str, tuple[Callable[[], object], int]]:
    """name → (zero-argument call of one per-tick kernel with representative inputs, number
    of arrays it hands to numba from Python, each boxed once per call)."""
    calls: dict[str, tuple[Callable[[], object], int]] = {}
    net = Network(4, 8, seed=0, **NETWORK)
    x = np.array([0.1, 0.01, 0.12, 5.0])
    sv, pv = net.s, net.p
    calls["network.forward"] = (lambda: network.forward(sv, pv, x), 1)
    calls["network.predict"] = (lambda: network.predict(sv, pv, x), 1)
    calls["network.update"] = (lambda: network.update(sv, pv, 0.01, 0.02), 0)
    calls["network.step"] = (lambda: network.step(sv, pv, x, 0.01, 0.02), 1)

    q = quantise(Network(4, 8, seed=1, **NETWORK), [-0.5, -0.1, -0.5, 0.0],
                 [0.5, 0.1, 0.5, 10.0]).network
    calls["quantised.evaluate"] = (lambda: quantised.evaluate(q.s, q.p, x), 1)

    p, s = make_estimator(NETWORK)
    pe, se = p[0], s[0]
    calls["estimator.update"] = (lambda: estimator.update(se, pe, 0.12, 0.1, 0.01, 5.0, 0.02),
                                 0)
    calls["estimator.predicted_trim"] = (lambda: estimator.predicted_trim(se), 0)
    calls["estimator.upper_limit_command (warm)"] = (
        lambda: estimator.upper_limit_command(se, pe, 0.35, 0.0), 0)

    def cold_limit() -> float:
        se["lower"]["converged"] = False  # forget the warm start: solve from the present order
        return estimator.lower_limit_command(se, pe, -0.35, 0.0)

    calls["estimator.lower_limit_command (cold)"] = (cold_limit, 0)
    calls["model_error.step"] = (
        lambda: model_error.step(se["model"], pe["model"], x, 0.01, 0.02), 1)

    lp, ls = limiter.PARAMS.new()[0], limiter.STATE.new()[0]
    fill(limiter.PARAMS, lp, dict(u_min=-0.5, u_max=0.5, rate_limit=0.05, hysteresis=0.01),
         "test")
    calls["limiter.update"] = (lambda: limiter.update(ls, lp, 0.36, -0.35, 0.35, 0.02), 0)

    ep, es = PARAMS.new(), STATE.new()
    load_params(ep, "suboff70", 0.05)
    clock = [0.0]

    def tick() -> float:
        clock[0] += 0.05
        return eps_tick_a(es, ep, clock[0], 150.0 + math.sin(clock[0]), 0.1, 0.01, 0.0, 6.0,
                          0.05, 10.0, 290.0, -0.2)

    calls["eps: measure + 3 limits (arrays)"] = (tick, 2)
    assert math.isfinite(estimator.update(se, pe, 0.12, 0.1, 0.01, 5.0, 0.02))
    return calls


class Eps:
    """The EPS of one vehicle with its own records, for the tests: the kernels behind the same
    method names (the firmware's tick calls the kernels on its records).

    ``params``/``state`` are the 1-element record arrays, ``p``/``s`` their views; ``status``
    is the status record view (fields of :data:`~signals.EPS_STATUS`).
    """

    def __init__(self, vehicle: str = "suboff70", dt: float = 0.05, **kw):
        self.params = E.PARAMS.new()
        self.state = E.STATE.new()
        self.p = self.params[0]
        self.s = self.state[0]
        load_params(self.p, vehicle, dt, **kw)
        self.dt = dt
        _warm_up(self.params)

    @property
    def status(self):
        return self.s["status"]

    def status_dict(self) -> dict:
        return E.STATUS.as_dict(self.s["status"])

    def reset(self, z: float, zd: float, th: float, q: float, u: float) -> None:
        _reset_a(self.state, self.params, z, zd, th, q, u)

    def measure(self, now_s: float, z: float, zd: float, th: float, q: float, u: float,
                dt: float) -> None:
        _measure_a(self.state, self.params, now_s, z, zd, th, q, u, dt)

    def limit_speed(self, order_mps: float, z: float, u: float, dt: float) -> float:
        return _limit_speed_a(self.state, self.params, order_mps, z, u, dt)

    def limit_depth(self, order_m: float, z: float, u: float, dt: float) -> float:
        return _limit_depth_a(self.state, self.params, order_m, z, u, dt)

    def guard_pitch_order(self, order_rad: float, z: float, zd: float = 0.0) -> float:
        return _guard_a(self.state, self.params, order_rad, z, zd)

    def limit_pitch(self, cmd_rad: float, th: float, u: float, dt: float) -> float:
        return _limit_pitch_a(self.state, self.params, cmd_rad, th, u, dt)

    def guard_rudder(self, rudder_rad: float, rudder_max_rad: float, z: float) -> float:
        return _guard_rudder_a(self.state, self.params, rudder_rad, rudder_max_rad, z)

    def override_tick(self, now_s: float) -> None:
        _override_tick_a(self.state, self.params, now_s)

    def override_request(self, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
        return E.override_request(self.s, self.p, kind, now_s, authenticated)

    def override_counters(self) -> dict:
        return override_.counters(self.s["override"])

    @property
    def override_engaged(self) -> bool:
        return int(self.s["override"]["state"]) == E.OVERRIDE_ENGAGED

    def interventions(self) -> int:
        return int(self.s["status"]["interventions"])


@kernel
def _reset_a(s, p, z, zd, th, q, u):
    E.reset(s[0], p[0], z, zd, th, q, u)


@kernel
def _measure_a(s, p, now_s, z, zd, th, q, u, dt):
    E.measure(s[0], p[0], now_s, z, zd, th, q, u, dt)


@kernel
def _limit_speed_a(s, p, order, z, u, dt):
    return E.limit_speed(s[0], p[0], order, z, u, dt)


@kernel
def _limit_depth_a(s, p, order, z, u, dt):
    return E.limit_depth(s[0], p[0], order, z, u, dt)


@kernel
def _guard_a(s, p, order, z, zd):
    return E.guard_pitch_order(s[0], p[0], order, z, zd)


@kernel
def _guard_rudder_a(s, p, rudder, rudder_max, z):
    return E.guard_rudder(s[0], p[0], rudder, rudder_max, z)


@kernel
def _limit_pitch_a(s, p, cmd, th, u, dt):
    return E.limit_pitch(s[0], p[0], cmd, th, u, dt)


@kernel
def _override_tick_a(s, p, now_s):
    E.override_tick(s[0], p[0], now_s)


def _warm_up(params: np.ndarray) -> None:
    """Compile (or load from the cache) the front end's kernels on scratch records, so that
    the first tick is not a compile and no state changes."""
    s = E.STATE.new()
    p = params.copy()
    _reset_a(s, p, 100.0, 0.0, 0.0, 0.0, 5.0)
    _measure_a(s, p, 0.0, 100.0, 0.0, 0.0, 0.0, 5.0, 0.05)
    _limit_speed_a(s, p, 5.0, 100.0, 5.0, 0.05)
    _limit_depth_a(s, p, 100.0, 100.0, 5.0, 0.05)
    _guard_a(s, p, 0.0, 100.0, 0.0)
    _limit_pitch_a(s, p, 0.0, 0.0, 5.0, 0.05)
    _override_tick_a(s, p, 0.0)
