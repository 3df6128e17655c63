"""PID controller of the autopilot loops (depth → pitch, pitch → stern plane, speed → rpm).

``u = kp·e + I + D + feedforward`` with e = target − measurement, clipped to [out_min, out_max]
(the sign of a loop lives in its gains, as in ArduPilot's ``AC_PID``):

* derivative on the measurement through a first-order filter (time constant ``tf_s``): a step
  of the target does not kick the planes, and noise is not amplified without bound;
* back-calculation anti-windup (Åström & Hägglund): the integrator is driven back by
  (u_sat − u)/T_t, T_t = ``tracking_s`` (0: √(T_i·T_d), or T_i without D), so the planes can sit
  on their stops in a large depth change without winding the loop up;
* gains are state, installed by :func:`set_gains` (a speed schedule may change them every tick);
  the integrator stores the integral *term*, so a change of ki does not bump the output;
* ``limit`` (as ArduPilot's ``update_all``): while the caller says the loop is limited
  downstream, the integrator may only shrink.

A non-finite input or dt ≤ 0 holds the output and counts a fault.
"""

from __future__ import annotations

import math

from subeps.firmware_py.arith import clip
from subeps.firmware_py.record import F, Record, kernel

PARAMS = Record("pid_params", (
    F("out_min", "out", "lower output limit"),
    F("out_max", "out", "upper output limit"),
    F("tf_s", "s", "derivative filter time constant", lo=0.0),
    F("tracking_s", "s", "anti-windup tracking time T_t (0: from the gains)", lo=0.0),
))

STATE = Record("pid_state", (
    F("kp", "out/in", "proportional gain in use"),
    F("ki", "out/(in·s)", "integral gain in use"),
    F("kd", "out·s/in", "derivative gain in use"),
    F("aw_rate", "1/s", "1/T_t of the gains in use"),
    F("integral", "out", "integral term"),
    F("derivative", "out", "filtered derivative term"),
    F("output", "out", "last saturated output"),
    F("y_prev", "in", "last measurement"),
    F("primed", "", "a measurement has been seen", "?"),
    F("saturated", "", "+1/−1 when the last output was clipped high/low, else 0", "i8"),
    F("faults", "", "updates skipped for a non-finite input", "i8"),
))


@kernel
def set_gains(s, p, kp: float, ki: float, kd: float) -> None:
    """Install gains (tick-safe)."""
    s.kp = kp
    s.ki = ki
    s.kd = kd
    tt = p.tracking_s
    if tt <= 0.0:
        tt = 0.0
        if ki != 0.0 and kp != 0.0 and kp / ki > 0.0:
            ti = kp / ki
            tt = math.sqrt(ti * kd / kp) if kd / kp > 0.0 else ti
    s.aw_rate = 1.0 / tt if tt > 0.0 else 0.0


@kernel
def reset(s, p, integral: float) -> None:
    """Forget the history; start from the integral term ``integral`` (bumpless entry)."""
    s.integral = integral
    s.derivative = 0.0
    s.output = clip(integral, p.out_min, p.out_max)
    s.saturated = 0
    s.primed = False


@kernel
def update(s, p, target: float, measurement: float, dt: float, ff: float,
           limit: bool = False) -> float:
    """Advance one tick of ``dt`` s; return the saturated output."""
    if not dt > 0.0 or not abs(target + measurement + ff + dt) < math.inf:
        s.faults += 1
        return s.output
    e = target - measurement
    if s.primed:
        s.derivative = (p.tf_s * s.derivative - s.kd * (measurement - s.y_prev)) / (p.tf_s + dt)
    else:
        s.derivative = 0.0
        s.primed = True
    s.y_prev = measurement
    v = s.kp * e + s.integral + s.derivative + ff
    u = v
    s.saturated = 0
    if u > p.out_max:
        u = p.out_max
        s.saturated = 1
    elif u < p.out_min:
        u = p.out_min
        s.saturated = -1
    g = s.aw_rate * dt          # back-calculation gain, capped at 1 per tick (stable)
    di = s.ki * e * dt + (g if g < 1.0 else 1.0) * (u - v)
    if not limit or abs(s.integral + di) < abs(s.integral):
        s.integral += di
    s.output = u
    return u
