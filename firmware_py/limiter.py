"""Limit avoidance by command limiting: ``u_cmd = clip(u_req, u_lo, u_hi)`` for one channel.

The EPS computes, each tick, the command limits ``[u_lo, u_hi]`` at which a limit parameter
(depth, pitch, speed) would settle on its boundary; :func:`update` clamps the helmsman's or
autopilot's order to them:

* the limited command moves at most ``rate_limit·dt`` per tick (a limit that jumps does not make
  the planes or shaft jump), so after that transient it stays inside ``[u_lo, u_hi]``;
* the *active-limit* flag has hysteresis: it rises when the request crosses a limit and falls
  only when the request is back inside by ``hysteresis``, so a noisy request sitting on the
  boundary does not make the flag (and the operator's cue, and the intervention count) chatter;
* the request's margin to the nearer limit (negative beyond it), for the EPS status;
* an intervention counter (rising edges of the active flag) and a count of limited ticks, for
  the EPS status.

Which limits are in force (the SOE's soft ones, or the hard ones while the operator's override
is engaged) is the caller's choice: :mod:`eps` passes them as ``lo``/``hi``.

A non-finite request holds the last command; non-finite limits keep the last valid ones;
crossed limits (no admissible command) collapse to their midpoint; each of these counts a
fault. The kernels allocate nothing and never raise.
"""

from __future__ import annotations

import math

from subeps.firmware_py.record import F, Record, kernel

PARAMS = Record("limiter_params", (
    F("u_min", "u", "lower end of the order's physical range"),
    F("u_max", "u", "upper end of the order's physical range"),
    F("rate_limit", "u/s", "bound on the rate of the limited command", lo=1e-300),
    F("hysteresis", "u", "how far inside a limit the request must be to clear the flag",
      lo=0.0),
), "Constants of one channel's command limiter.")

STATE = Record("limiter_state", (
    F("command", "u", "limited command"),
    F("lo", "u", "lower limit in force"),
    F("hi", "u", "upper limit in force"),
    F("active", "", "a limit holds the request", "?"),
    F("side", "", "+1 clipped at the upper limit, −1 at the lower, 0 inactive", "i8"),
    F("margin", "u", "request's distance to the nearer limit (negative beyond)",
      init=math.inf),
    F("interventions", "", "rising edges of the active flag", "i8"),
    F("limited_ticks", "", "ticks with the flag up", "i8"),
    F("faults", "", "non-finite requests or limits, crossed limits", "i8"),
), "State of one channel's command limiter.")


@kernel
def reset(s, p, command: float) -> None:
    """Start from ``command`` (the present value of the order) with the physical range as the
    limits in force; the flags and counters are kept."""
    s.command = command
    s.lo = p.u_min
    s.hi = p.u_max


@kernel
def update(s, p, request: float, lo: float, hi: float, dt: float) -> float:
    """Limit ``request`` to ``[lo, hi]`` for one tick of ``dt`` s; return the command."""
    command = s.command
    if not abs(request) < math.inf:
        s.faults += 1
        request = command
    umin = p.u_min
    umax = p.u_max
    if abs(lo) < math.inf and abs(hi) < math.inf:
        if lo > hi:
            s.faults += 1
            lo = hi = 0.5 * (lo + hi)
        lo = lo if lo > umin else umin
        lo = lo if lo < umax else umax
        hi = hi if hi < umax else umax
        hi = hi if hi > umin else umin
        s.lo = lo
        s.hi = hi
    else:
        s.faults += 1
        lo = s.lo
        hi = s.hi
    h = p.hysteresis

    # active-limit flag with hysteresis, judged on the request
    active = s.active
    if active:
        side = s.side
        if side > 0 and request < lo:
            side = -1
        elif side < 0 and request > hi:
            side = 1
        if (side > 0 and request < hi - h) or (side < 0 and request > lo + h):
            active = False
            side = 0
        s.active = active
        s.side = side
    elif request > hi or request < lo:
        active = True
        s.active = True
        s.side = 1 if request > hi else -1
        s.interventions += 1
    margin = hi - request
    if request - lo < margin:
        margin = request - lo
    s.margin = margin
    target = request if request < hi else hi
    target = target if target > lo else lo
    if active:
        s.limited_ticks += 1

    if not abs(command) < math.inf:
        # started on a bad value: the limited request, at once (a rate from nowhere is none)
        s.faults += 1
        command = target
        s.command = command
    # rate limit on the limited command
    if dt > 0.0 and abs(dt) < math.inf:
        step = p.rate_limit * dt
        du = target - command
        du = du if du < step else step
        du = du if du > -step else -step
        command += du
        s.command = command
    return command
