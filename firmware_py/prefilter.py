"""Second-order command prefilter ``ẍ = ω_n²(c − x) − 2ζω_n·ẋ`` with rate and acceleration limits.

Put in front of the depth loop so that the closed loop the EPS models (a second-order
approximation with known ω, ζ) sees smooth orders, and so that the output rate can feed the
loops forward. Unconstrained, each tick is the exact zero-order-hold step: with the order held
over the tick, ``[x − c, ẋ]`` evolves by Φ = exp(A·dt), in closed form for under-, critically
and over-damped ζ (recomputed only when dt changes). Where the exact step would break a limit,
that tick is a limited semi-implicit Euler step (acceleration clipped, then rate, position by
the trapezoid of the rates). A non-finite order or dt ≤ 0 holds the output and counts a fault.
"""

from __future__ import annotations

import math

from subeps.firmware_py.arith import clip
from subeps.firmware_py.record import F, Record, kernel

PARAMS = Record("prefilter_params", (
    F("omega_radps", "rad/s", "natural frequency ω_n", lo=1e-6),
    F("zeta", "1", "damping ratio ζ", lo=1e-6),
    F("accel_limit", "u/s²", "bound on |ẍ| (inf: none)", init=math.inf, lo=0.0),
))

STATE = Record("prefilter_state", (
    F("position", "u", "filtered order x"),
    F("rate", "u/s", "ẋ"),
    F("acceleration", "u/s²", "ẍ"),
    F("rate_limit", "u/s", "bound on |ẋ| in use (the caller may schedule it)", init=math.inf),
    F("limited", "", "the last step was limited", "?"),
    F("dt", "s", "dt of the transition matrix", init=-1.0),
    F("p11"), F("p12"), F("p21"), F("p22"),
    F("faults", "", "updates skipped for a non-finite input", "i8"),
))


@kernel
def reset(s, position: float, rate: float) -> None:
    """Start from ``position`` (e.g. the measured depth) so the first order is not a step."""
    s.position = position
    s.rate = rate
    s.acceleration = 0.0


@kernel
def _set_dt(s, p, dt: float) -> None:
    w = p.omega_radps
    z = p.zeta
    e = math.exp(-z * w * dt)
    if z < 1.0:
        wd = w * math.sqrt(1.0 - z * z)
        c = math.cos(wd * dt)
        sn = math.sin(wd * dt) / wd
    elif z > 1.0:
        wd = w * math.sqrt(z * z - 1.0)
        c = math.cosh(wd * dt)
        sn = math.sinh(wd * dt) / wd
    else:
        c = 1.0
        sn = dt
    s.p11 = e * (c + z * w * sn)
    s.p12 = e * sn
    s.p21 = -e * w * w * sn
    s.p22 = e * (c - z * w * sn)
    s.dt = dt


@kernel
def update(s, p, command: float, dt: float) -> float:
    """Advance one tick toward ``command``; return the filtered order."""
    if not dt > 0.0 or not abs(command + dt) < math.inf:
        s.faults += 1
        return s.position
    if dt != s.dt:
        _set_dt(s, p, dt)
    x = s.position
    v = s.rate
    w2 = p.omega_radps * p.omega_radps
    d = 2.0 * p.zeta * p.omega_radps
    err = x - command
    xn = command + s.p11 * err + s.p12 * v
    vn = s.p21 * err + s.p22 * v
    amax = p.accel_limit
    vmax = s.rate_limit
    a0 = w2 * (command - x) - d * v
    s.limited = False
    if abs(vn) > vmax or abs(a0) > amax or abs(vn - v) > amax * dt:
        s.limited = True
        a = clip(a0, -amax, amax)
        vn = clip(v + a * dt, -vmax, vmax)
        xn = x + 0.5 * (v + vn) * dt
    s.position = xn
    s.rate = vn
    s.acceleration = clip(w2 * (command - xn) - d * vn, -amax, amax)
    return xn
