"""Limit avoidance by command limiting: ``u_cmd = clip(u_req, u_lo, u_hi)`` per channel.

The EPS computes, each tick, the command limits ``[u_lo, u_hi]`` at which a limit parameter
(depth, pitch, speed) would settle on its boundary; this module clamps the helmsman's or
autopilot's order to them:

* the limited command moves at most ``rate_limit·dt`` per tick (a limit that jumps does not make
  the planes or shaft jump), so after that transient it stays inside ``[u_lo, u_hi]``;
* the *active-limit* flag has hysteresis: it rises when the request crosses a limit and falls
  only when the request is back inside by ``hysteresis``, so a noisy request sitting on the
  boundary does not make the flag (and the operator's cue, and the intervention count) chatter;
* protection tier, as in aircraft envelope protection: ADVISORY when the request is within
  ``advisory_margin`` of a limit, SOFT when it is clipped by a limit the operator may override
  by a deliberate action (``override=True``, then only the physical range ``[u_min, u_max]``
  applies), HARD when it is clipped by a limit that is never exceeded;
* an intervention counter (rising edges of the active flag) and a count of limited ticks, for
  the EPS status message.

Scalar Python arithmetic; no allocation per tick; never raises. A non-finite request holds the
last command; non-finite limits keep the last valid ones; crossed limits (no admissible
command) collapse to their midpoint; each of these counts a fault.
"""

from __future__ import annotations

import math

TIER_NONE = 0
TIER_ADVISORY = 1
TIER_SOFT = 2
TIER_HARD = 3
TIER_NAMES = ("none", "advisory", "soft", "hard")

CHANNELS = ("depth", "pitch", "speed")


class ChannelLimiter:
    """Command limiter for one channel (one order: depth, pitch or speed).

    ``u_min``/``u_max``: physical range of the order; ``rate_limit`` [units/s] on the limited
    command; ``hysteresis`` and ``advisory_margin`` in the units of the order; ``hard``: whether
    the EPS limits on this channel are hard (never exceeded) or soft (operator may override).
    """

    def __init__(self, name: str, *, u_min: float, u_max: float, rate_limit: float,
                 hysteresis: float, advisory_margin: float = 0.0, hard: bool = True,
                 initial: float | None = None):
        if not u_min < u_max:
            raise ValueError(f"{name} limiter: need u_min < u_max, got [{u_min}, {u_max}]")
        if not rate_limit > 0.0:
            raise ValueError(f"{name} limiter: rate_limit must be positive")
        if hysteresis < 0.0 or advisory_margin < 0.0:
            raise ValueError(f"{name} limiter: hysteresis and advisory_margin must be ≥ 0")
        self.name = name
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.rate_limit = float(rate_limit)
        self.hysteresis = float(hysteresis)
        self.advisory_margin = float(advisory_margin)
        self.hard = bool(hard)
        start = 0.5 * (self.u_min + self.u_max) if initial is None else float(initial)
        self.command = min(max(start, self.u_min), self.u_max)
        self.lo = self.u_min
        self.hi = self.u_max
        self.active = False
        self.side = 0  # +1 clipped at the upper limit, −1 at the lower, 0 inactive
        self.advisory = False
        self.tier = TIER_NONE
        self.margin = math.inf
        self.overridden = False
        self.interventions = 0
        self.limited_ticks = 0
        self.faults = 0

    def update(self, request: float, lo: float, hi: float, dt: float,
               override: bool = False) -> float:
        """Limit ``request`` to ``[lo, hi]`` for one tick of ``dt`` s; return the command."""
        command = self.command
        if not math.isfinite(request):
            self.faults += 1
            request = command
        if math.isfinite(lo) and math.isfinite(hi):
            if lo > hi:
                self.faults += 1
                lo = hi = 0.5 * (lo + hi)
            umin = self.u_min
            umax = self.u_max
            lo = lo if lo > umin else umin
            lo = lo if lo < umax else umax
            hi = hi if hi < umax else umax
            hi = hi if hi > umin else umin
            self.lo = lo
            self.hi = hi
        else:
            self.faults += 1
            lo = self.lo
            hi = self.hi
        h = self.hysteresis

        # active-limit flag with hysteresis, judged on the request
        active = self.active
        if active:
            side = self.side
            if side > 0 and request < lo:
                side = -1
            elif side < 0 and request > hi:
                side = 1
            if (side > 0 and request < hi - h) or (side < 0 and request > lo + h):
                active = False
                side = 0
            self.active = active
            self.side = side
        elif request > hi or request < lo:
            active = self.active = True
            self.side = 1 if request > hi else -1
            self.interventions += 1
        margin = hi - request
        if request - lo < margin:
            margin = request - lo
        self.margin = margin
        if self.advisory:
            advisory = self.advisory = margin < self.advisory_margin + h
        else:
            advisory = self.advisory = margin < self.advisory_margin

        hard = self.hard
        overridden = self.overridden = bool(override) and not hard and active
        if overridden:
            lo = self.u_min
            hi = self.u_max
        target = request if request < hi else hi
        target = target if target > lo else lo
        if active:
            self.limited_ticks += 1
            self.tier = TIER_HARD if hard else TIER_SOFT
        else:
            self.tier = TIER_ADVISORY if advisory else TIER_NONE

        # rate limit on the limited command
        if dt > 0.0 and math.isfinite(dt):
            step = self.rate_limit * dt
            du = target - command
            du = du if du < step else step
            du = du if du > -step else -step
            command += du
            self.command = command
        return command


class CommandLimiter:
    """The three EPS-limited orders: depth, pitch and speed, each a :class:`ChannelLimiter`."""

    def __init__(self, depth: ChannelLimiter, pitch: ChannelLimiter, speed: ChannelLimiter):
        self.depth = depth
        self.pitch = pitch
        self.speed = speed
        self.channels = (depth, pitch, speed)

    @property
    def interventions(self) -> int:
        """Total interventions over all channels (status message)."""
        return self.depth.interventions + self.pitch.interventions + self.speed.interventions

    def update(self, depth_request: float, depth_lo: float, depth_hi: float,
               pitch_request: float, pitch_lo: float, pitch_hi: float,
               speed_request: float, speed_lo: float, speed_hi: float,
               dt: float, override: bool = False) -> None:
        """Limit all three orders for one tick; read the results from each channel."""
        self.depth.update(depth_request, depth_lo, depth_hi, dt, override)
        self.pitch.update(pitch_request, pitch_lo, pitch_hi, dt, override)
        self.speed.update(speed_request, speed_lo, speed_hi, dt, override)
