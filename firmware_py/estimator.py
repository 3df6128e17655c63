"""Per-channel limit-parameter estimator: linear model + linear compensator + model error Δ̂.

For one EPS channel (speed, depth or pitch) the closed-loop dynamics of the limit parameter y
under its order u are approximated by

    relative degree 1:  ẏ = a₀y + b₀u + c₀ + Δ
    relative degree 2:  ÿ = a₁ẏ + a₀y + b₀u + c₀ + Δ

with a₀, a₁, b₀, c₀ tables against speed (identified by ``tools/linear_model.py`` from the plant
flown by the autopilot, interpolated with :func:`~arith.lerp_table`) and Δ the modelling error.
The estimator runs the model with a linear compensator that keeps it on the measurement,

    rd 1:  dŷ/dt = a₀ŷ + b₀u + c₀ + Δ̂ + k_y(y − ŷ)
    rd 2:  dŷ/dt = v̂ + k_y(y − ŷ),   dv̂/dt = a₁v̂ + a₀ŷ + b₀u + c₀ + Δ̂ + k_v(ẏ − v̂)

and the model error Δ̂(y, ẏ, u, U) (:mod:`model_error`) learns Δ online from the estimation
error ξ = ŷ − y (rd 1) or ξ = (v̂ − ẏ) + λ(ŷ − y) (rd 2; the filter from Δ̂ − Δ to ξ,
(s + k_y + λ)/(s² + (k_y + k_v − a₁)s + k_y(k_v − a₁) − a₀), is strictly positive real for
0 ≤ λ < k_v − a₁ with k_y + λ > 0). States are integrated with the tick's dt semi-implicitly
(the compensator and damping terms implicit), so the gains do not limit the tick rate.

Outputs for the EPS: the dynamic-trim prediction y_DT = −(b₀u + c₀ + Δ̂)/a₀ (the value y settles
to under the present order, Δ̂ held; for the second-order closed-loop approximation
a₀ = −ω², b₀ = ω² this is y_DT = u + Δ̂/ω²), and the limit commands for an upper and a lower
limit of y, each from its own :mod:`dynamic_trim` solve warm-started at its last solution
(for a Δ̂ that does not depend on u, u_lim = y_max − Δ̂/ω²).

A non-finite measurement skips the compensator and the learning for that tick and counts a
fault; a non-finite order or speed holds the last one; an estimate that is not finite restarts
from the next finite measurement (also a fault). The kernels allocate nothing.
"""

from __future__ import annotations

import math

from subeps.firmware_py import dynamic_trim, model_error
from subeps.firmware_py.arith import lerp_table
from subeps.firmware_py.record import F, Record, kernel

MAX_ROWS = 16
"""Capacity of the coefficient tables against speed."""

PARAMS = Record("estimator_params", (
    F("relative_degree", "", "1 or 2", "i8", init=2, lo=1, hi=2),
    F("gain_y", "1/s", "compensator gain k_y", lo=0.0),
    F("gain_rate", "1/s", "compensator gain k_v on the rate (relative degree 2)", lo=0.0),
    F("rate_weight", "1/s", "λ of the learning error ξ (relative degree 2)", lo=0.0),
    F("delta_limit", "ÿ", "bound on |Δ̂| as the model uses it", init=math.inf, lo=0.0),
    F("learn", "", "the online part of Δ̂ learns", "?", init=True),
    F("n_rows", "", "rows of the coefficient tables in use", "i8", init=1),
    F("speed_mps", "m/s", "breakpoints of the tables (increasing)", shape=(MAX_ROWS,)),
    F("a0", "1/s²", "a₀ at each breakpoint (1/s for relative degree 1)", shape=(MAX_ROWS,)),
    F("a1", "1/s", "a₁ at each breakpoint (relative degree 2)", shape=(MAX_ROWS,)),
    F("b0", "1/s²", "b₀ at each breakpoint", shape=(MAX_ROWS,)),
    F("c0", "ÿ", "c₀ at each breakpoint", shape=(MAX_ROWS,)),
    F("model", "", "the model error Δ̂", model_error.PARAMS),
    F("solver", "", "the dynamic-trim solves (range: the order's)", dynamic_trim.PARAMS),
), "Model, compensator and solver constants of one limit parameter.")

STATE = Record("estimator_state", (
    F("a0", "1/s²", "a₀ at the present speed"),
    F("a1", "1/s", "a₁ at the present speed"),
    F("b0", "1/s²", "b₀ at the present speed"),
    F("c0", "ÿ", "c₀ at the present speed"),
    F("y_hat", "y", "estimate ŷ"),
    F("rate_hat", "y/s", "estimate v̂ of ẏ"),
    F("delta", "ÿ", "Δ̂ in the model"),
    F("xi", "y/s", "learning error ξ"),
    F("command", "u", "order in use"),
    F("speed", "m/s", "speed in use"),
    F("faults", "", "ticks with a non-finite measurement or a bad dt", "i8"),
    F("x", "", "Δ̂ inputs (y, ẏ, u, U) of this tick", shape=(4,)),
    F("x_trim", "", "Δ̂ inputs of the solver's probes", shape=(4,)),
    F("model", "", "work values of Δ̂", model_error.STATE),
    F("upper", "", "the upper limit's solve", dynamic_trim.STATE),
    F("lower", "", "the lower limit's solve", dynamic_trim.STATE),
), "Estimate and limit solves of one limit parameter.")


@kernel
def coefficients(s, p, speed: float) -> None:
    """a₀, a₁, b₀, c₀ at ``speed`` (end values held outside the table)."""
    n = p.n_rows
    s.a0 = lerp_table(p.speed_mps, p.a0, n, speed)
    s.b0 = lerp_table(p.speed_mps, p.b0, n, speed)
    s.c0 = lerp_table(p.speed_mps, p.c0, n, speed)
    s.a1 = lerp_table(p.speed_mps, p.a1, n, speed) if p.relative_degree == 2 else 0.0
    model_error.set_speed(s.model, p.model, s.a0)


@kernel
def reset(s, p, y: float, rate: float) -> None:
    """Put the estimate on the measurement (start-up, or after a long sensor outage), the
    coefficients at the speed in use and the online part of Δ̂ at its initial weights."""
    s.y_hat = y
    s.rate_hat = rate
    s.xi = 0.0
    coefficients(s, p, s.speed)
    model_error.reset(s.model, p.model)


@kernel
def update(s, p, u: float, y: float, y_rate: float, speed: float, dt: float) -> float:
    """Take the tick's order u (last tick's command), the measurement y (and ẏ; NaN for
    relative degree 1) and the speed; advance by dt. Returns ŷ, the estimate predicted for the
    next tick. (Order before measurement, as in every block: target, then measurement.)"""
    if not (dt > 0.0 and abs(dt) < math.inf):
        s.faults += 1
        return s.y_hat
    if abs(speed) < math.inf:
        s.speed = speed
    speed = s.speed
    coefficients(s, p, speed)
    a0 = s.a0
    b0 = s.b0
    c0 = s.c0
    a1 = s.a1
    if abs(u) < math.inf:
        s.command = u
    else:
        u = s.command
    rd2 = p.relative_degree == 2
    rate_ok = abs(y_rate) < math.inf
    measured = abs(y) < math.inf and (rate_ok or not rd2)
    if measured and not (abs(s.y_hat) < math.inf and abs(s.rate_hat) < math.inf):
        # an estimate that is not finite (primed on a bad value) restarts from the measurement
        s.faults += 1
        s.y_hat = y
        s.rate_hat = y_rate if rd2 else 0.0
    y_hat = s.y_hat
    if measured:
        e = y_hat - y
        xi = (s.rate_hat - y_rate) + p.rate_weight * e if rd2 else e
        s.xi = xi
        ky = p.gain_y
        kv = p.gain_rate
    else:
        s.faults += 1
        xi = s.xi
        y = y_hat
        y_rate = s.rate_hat
        ky = 0.0
        kv = 0.0
    x = s.x
    x[0] = y
    x[1] = y_rate if abs(y_rate) < math.inf else 0.0
    x[2] = u
    x[3] = speed
    if measured and p.learn:
        # learn from ξ at the inputs of the last tick, then evaluate at this tick's
        d = model_error.step(s.model, p.model, x, xi, dt)
    else:
        d = model_error.forward(s.model, p.model, x)
    s.delta = model_error.clip_delta(d, p.delta_limit)
    force = b0 * u + c0 + s.delta
    if rd2:
        den = 1.0 - dt * (a1 - kv)
        den = den if den > 0.0 else 1.0
        accel = a0 * y_hat + force + kv * y_rate
        rate_hat = (s.rate_hat + dt * accel) / den
        s.rate_hat = rate_hat
        y_hat = (y_hat + dt * (rate_hat + ky * y)) / (1.0 + dt * ky)
        s.y_hat = y_hat
    else:
        den = 1.0 - dt * (a0 - ky)
        den = den if den > 0.0 else 1.0
        y_hat = (y_hat + dt * (force + ky * y)) / den
        s.y_hat = y_hat
        s.rate_hat = a0 * y_hat + force
    return y_hat


@kernel
def predicted_trim(s) -> float:
    """y_DT: where y settles under the present order with Δ̂ held (NaN if a₀ = 0)."""
    if s.a0 == 0.0:
        return math.nan
    return -(s.b0 * s.command + s.c0 + s.delta) / s.a0


@kernel
def _solve(s, p, sv, y_lim: float, u_safe: float) -> float:
    """The order at which y settles on ``y_lim`` (Δ̂ at trim: y = y_lim, ẏ = 0, present
    speed), warm-started at the solve's last solution if it converged."""
    start = sv.u_lim if sv.converged else s.command
    if dynamic_trim.begin(sv, p.solver, y_lim, s.a0, s.b0, s.c0, start, u_safe):
        x = s.x_trim
        x[0] = y_lim
        x[1] = 0.0
        x[3] = s.speed
        while True:
            x[2] = sv.u
            d = model_error.at_trim(s.model, p.model, x, p.delta_limit)
            if not dynamic_trim.advance(sv, p.solver, d):
                break
    return sv.u_lim


@kernel
def upper_limit_command(s, p, y_max: float, u_safe: float) -> float:
    """The order at which y would settle on its upper limit ``y_max``; ``u_safe`` if the
    solve fails (e.g. the most conservative order for this limit). Status in ``s.upper``."""
    return _solve(s, p, s.upper, y_max, u_safe)


@kernel
def lower_limit_command(s, p, y_min: float, u_safe: float) -> float:
    """As :func:`upper_limit_command` for the lower limit ``y_min`` (status in ``s.lower``)."""
    return _solve(s, p, s.lower, y_min, u_safe)
