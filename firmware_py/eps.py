"""Envelope protection: estimate → dynamic trim → command limits, per limit parameter.

Three channels, as in the paper: **speed** (limits the speed order), **depth** (limits the depth
order) and **pitch** (limits the pitch command the depth loop asks of the pitch loop). For each:

* limits from the SOE table at the present speed (deep boundary z_max(U), shallow boundary
  z_min(U)); the speed limits at the present depth are the speeds whose boundary lies below it;
* an :mod:`estimator` — linear approximation of the closed loop + linear compensator + model
  error Δ̂ (:mod:`model_error`: quantised prior Δ̂₀ + online network Δ̂₁);
* the dynamic-trim solves (:mod:`dynamic_trim`) for the orders at which the parameter would
  settle on its limits, one channel per tick in turn (all three on the first);
* a :mod:`limiter` clamping the order to those commands with rate limit and hysteresis.

The EPS is a parameter record :data:`PARAMS` (filled once by :func:`~eps_data.load_params` from
``eps_<vehicle>.toml``, ``eps_model_<vehicle>.json``, the prior weights files and the SOE table)
and a state record :data:`STATE`, whose ``status`` is the :data:`~signals.EPS_STATUS` group by
name, with :class:`~signals.EpsLimit` and :class:`~signals.EpsChannel` bits and the SOE table's
id, boundary and samples (:func:`stamp_provenance`, from the parameters, every
:func:`measure`: three stores, and a status a consumer or a partial copy overwrote is whole
again on the next tick). The firmware's tick calls, in this order: :func:`measure` (which primes the
EPS with :func:`reset` on its first call), :func:`limit_speed`, :func:`limit_depth`,
:func:`guard_pitch_order` (under a pitch order), :func:`limit_pitch` (which writes the status
bits) and :func:`guard_rudder`; all are kernels taking ``(s, p, …)``,
the state and parameter record views. They allocate nothing and never raise. (A Python front
end for tests: ``tests/firmware/eps_blocks.py``.)

The SOE-derived limits are *soft*: with the operator's override engaged (:mod:`override`,
:func:`override_request` outside the tick) the limiters hold only the *hard* limits of the
configuration (test depth, ±30° pitch, the speed range) and the status carries
``EpsLimit.OVERRIDE``; the soft limits are still computed and reported.
"""

from __future__ import annotations

import math

import numpy as np

from subeps.firmware_py import estimator, limiter, override
from subeps.firmware_py.arith import clip
from subeps.firmware_py.record import F, Record, kernel
from subeps.firmware_py.signals import (
    CHANNEL_DEPTH,
    CHANNEL_PITCH,
    CHANNEL_SPEED,
    EPS_STATUS,
    LIMIT_DEPTH_HI,
    LIMIT_DEPTH_LO,
    LIMIT_OVERRIDE,
    LIMIT_PITCH_HI,
    LIMIT_PITCH_LO,
    LIMIT_SPEED_HI,
    LIMIT_SPEED_LO,
    OVERRIDE_ENGAGED,
    EpsChannel,
)

ROUND_ROBIN = (EpsChannel.DEPTH, EpsChannel.PITCH, EpsChannel.SPEED)
"""The channels in the order of their round-robin slots (tick % 3), of their records' fields
and of the per-channel settings of the NN trainer."""
CHANNELS = tuple(c.name.lower() for c in ROUND_ROBIN)
N_SLOTS = len(ROUND_ROBIN)
_DEPTH, _PITCH, _SPEED = (ROUND_ROBIN.index(c) for c in (EpsChannel.DEPTH, EpsChannel.PITCH,
                                                          EpsChannel.SPEED))
MAX_SOE_ROWS = 64

STATUS = Record("eps_status", tuple(F(g.name, g.unit, g.doc, g.dtype)
                                    for g in EPS_STATUS.signals), EPS_STATUS.doc)
"""The status as a record type: the fields of :data:`~signals.EPS_STATUS`, in its order."""

_LIMITS = (
    F("pitch_max_rad", "rad", "operational pitch limit", lo=1e-3, hi=1.5),
    F("pitch_cmd_range_rad", "rad", "pitch commands are confined to ±this", lo=1e-3, hi=1.5),
    F("pitch_order_depth_band_m", "m", "a pitch order fades out within this of a depth limit",
      lo=1e-3),
    F("pitch_order_lead_s", "s", "... judged this far ahead at the present depth rate", lo=0.0),
    F("pitch_margin_rad", "rad", "pitch limit command inside the pitch limit by this", lo=0.0),
    F("turn_guard_band_m", "m", "within this of the deep limit the rudder is limited", lo=1e-3),
    F("turn_guard_rudder_rad", "rad", "... down to this at the deep limit and beyond", lo=0.0),
    F("depth_margin_m", "m", "deep limit above the SOE's deep boundary by this"),
    F("depth_shallow_margin_m", "m", "shallow limit below the SOE's shallow boundary by this"),
    F("depth_cmd_beyond_limit_m", "m", "how far a depth limit command may lie beyond the limit",
      lo=0.0),
    F("depth_cmd_inside_limit_m", "m", "how far inside the limit a depth limit command may lie",
      lo=0.0),
    F("depth_order_max_m", "m", "depth orders are confined to [0, this]", lo=1e-3),
    F("speed_order_max_mps", "m/s", "speed orders are confined to [0, this]", lo=1e-3),
    F("speed_margin_mps", "m/s", "upper speed limit below the table's fastest safe speed",
      lo=0.0),
    F("speed_control_min_mps", "m/s", "the slowest speed at which the planes hold depth (the "
      "stern planes' reversal speed and a margin): where its own SOE row is not safe, the "
      "boat is sent to a slower safe row only if no row at least this fast is safe", lo=0.0),
    F("speed_trim_filter_s", "s", "time constant of the speed limits' trim correction",
      lo=1e-3),
    F("boundary_lead_s", "s", "the SOE boundary is read at the present speed and at the speed "
      "this far ahead at the present acceleration: the worse of the two holds", lo=0.0),
    F("speed_row_slack_m", "m", "a row's band counts as holding the boat for the speed limits "
      "this far past the depth limits: the depth loop's overshoot of a depth limit must not cut "
      "the speed", lo=0.0),
    F("speed_pull_back_mps", "m/s", "above the table's upper speed limit at its depth, the "
      "boundary is read this much slower, no slower than that limit: the speed the speed "
      "channel brings the boat back to within the boundary lead", lo=0.0),
    F("speed_rate_filter_s", "s", "time constant of the acceleration estimate (a washout of "
      "the measured speed, smoothed once more)", lo=1e-3),
    F("hard_depth_min_m", "m", "hard shallow depth limit"),
    F("hard_depth_max_m", "m", "hard deep depth limit"),
    F("hard_pitch_max_rad", "rad", "hard pitch limit", lo=1e-3, hi=1.5),
    F("hard_speed_max_mps", "m/s", "hard speed limit", lo=0.0),
)

PARAMS = Record("eps_params", (
    F("dt_s", "s", "tick period the EPS was configured for (the kernels take each tick's dt)"),
    F("n_soe", "", "rows of the SOE table in use", "i8", init=1),
    F("soe_speed_mps", "m/s", "SOE table speeds (increasing)", shape=(MAX_SOE_ROWS,)),
    F("soe_z_max_m", "m", "deep boundary at each speed (−1: no safe depth)",
      shape=(MAX_SOE_ROWS,)),
    F("soe_z_min_m", "m", "shallow boundary at each speed", shape=(MAX_SOE_ROWS,)),
    F("soe_table_id", "", "the table's id (soe_table.table_id of its file's sha256)", "i8"),
    F("soe_boundary", "", "signals.SoeBoundary of the boundary in use", "i8"),
    F("soe_samples", "", "robust samples the table was built from (0: nominal)", "i8"),
    *_LIMITS,
    *(F(ch, "", f"{ch} estimator", estimator.PARAMS) for ch in CHANNELS),
    *(F(f"{ch}_limiter", "", f"{ch} order limiter", limiter.PARAMS) for ch in CHANNELS),
    F("override", "", "override procedure timing", override.PARAMS),
), "Everything the EPS of one vehicle is configured with.")

STATE = Record("eps_state", (
    F("primed", "", "the first measurement has been taken", "?"),
    F("tick", "", "measurements since priming (the round robin's clock)", "i8"),
    F("boundary_speed_mps", "m/s", "last finite speed (the SOE boundary is read at it)",
      init=math.nan),
    F("z_max_m", "m", "SOE deep boundary at that speed (or ahead, the worse)"),
    F("z_min_m", "m", "SOE shallow boundary at that speed (or ahead, the worse)"),
    F("speed_lp_mps", "m/s", "low-passed speed (the acceleration estimate's washout)",
      init=math.nan),
    F("accel_mps2", "m/s²", "estimated acceleration"),
    F("depth_ahead_m", "m", "depth ``boundary_lead_s`` ahead at the present depth rate, no "
      "deeper than the depth order in force (the speed limits hold there too)", init=math.nan),
    *(F(ch, "", f"{ch} estimator", estimator.STATE) for ch in CHANNELS),
    *(F(f"{ch}_limiter", "", f"{ch} order limiter", limiter.STATE) for ch in CHANNELS),
    F("override", "", "override procedure", override.STATE),
    F("depth_hi_m", "m", "deep depth limit command in force"),
    F("depth_lo_m", "m", "shallow depth limit command in force"),
    F("pitch_hi_rad", "rad", "bow-up pitch limit command in force"),
    F("pitch_lo_rad", "rad", "bow-down pitch limit command in force"),
    F("speed_hi_mps", "m/s", "upper speed limit command in force"),
    F("speed_lo_mps", "m/s", "lower speed limit command in force"),
    F("speed_up_mps", "m/s", "smoothed dynamic-trim correction of the upper speed limit"),
    F("speed_down_mps", "m/s", "smoothed dynamic-trim correction of the lower speed limit"),
    F("converged", "", "EpsChannel bits: the channel's last limit refresh converged", "i8"),
    F("iterations", "", "largest fixed-point iteration count of this tick's solves", "i8"),
    F("status", "", "what the EPS is doing this tick (signals.EPS_STATUS)", STATUS),
), "State of the EPS of one vehicle.")


# --------------------------------------------------------------------------- kernels
@kernel
def _min(a: float, b: float) -> float:
    """Python's ``min(a, b)``: b only if b < a (so a NaN ``a`` is kept)."""
    return b if b < a else a


@kernel
def _max(a: float, b: float) -> float:
    """Python's ``max(a, b)``: b only if b > a."""
    return b if b > a else a


@kernel
def _engaged(s) -> bool:
    return s.override.state == OVERRIDE_ENGAGED


@kernel
def _due(s, slot: int) -> bool:
    """Round robin: each tick re-solves one channel's limits (all three on the first).

    Limits move with speed and Δ̂, both slow against the tick: refreshing each channel at a
    third of the tick rate bounds the worst tick to one channel's two solves.
    """
    return s.tick <= 1 or s.tick % N_SLOTS == slot


@kernel
def _solved(s, channel: int, ok: bool, iterations: int) -> None:
    """Record a channel's limit refresh: its convergence bit and the tick's iteration count."""
    s.converged = (s.converged | channel) if ok else (s.converged & ~channel)
    if iterations > s.iterations:
        s.iterations = iterations


@kernel
def reset(s, p, z: float, zd: float, th: float, q: float, u: float) -> None:
    """Start from the present measurement: estimates on it, the online networks at their
    initial weights, the depth and speed limiters' commands at the present depth and speed
    (the pitch limiter's at level), all three channels solved on the next tick. Counters and
    the override are kept. :func:`measure` calls it on its first tick."""
    estimator.reset(s.depth, p.depth, z, zd)
    estimator.reset(s.pitch, p.pitch, th, q)
    estimator.reset(s.speed, p.speed, u, 0.0)
    limiter.reset(s.depth_limiter, p.depth_limiter, z)
    limiter.reset(s.pitch_limiter, p.pitch_limiter, 0.0)
    limiter.reset(s.speed_limiter, p.speed_limiter, u)
    s.depth.command = z
    s.pitch.command = 0.0
    s.speed.command = u
    s.speed_lp_mps = u
    s.accel_mps2 = 0.0
    s.tick = 0
    s.primed = True


@kernel
def override_tick(s, p, now_s: float) -> None:
    """Expiry of an engaged override or an unused arm (:func:`measure` runs it too)."""
    override.tick(s.override, p.override, now_s)


@kernel
def stamp_provenance(s, p) -> None:
    """Name the SOE table in the status (id, boundary, samples: constants of the parameters).
    :func:`measure` runs it every tick; the firmware copies the same fields at start-up, so a
    status sent before the first measurement names its table too."""
    st = s.status
    st.soe_table_id = p.soe_table_id
    st.soe_boundary = p.soe_boundary
    st.soe_samples = p.soe_samples


@kernel
def measure(s, p, now_s: float, z: float, zd: float, th: float, q: float, u: float,
            dt: float) -> None:
    """Feed the estimators this tick's measurements (their orders are last tick's commands)
    and read the SOE boundary at the present speed and ``boundary_lead_s`` ahead (the worse
    holds). A boat faster than the table's upper speed limit at its depth
    (:func:`speed_limits`) is read at the speed the speed channel brings it back to
    (``speed_pull_back_mps`` slower, not below the limit), now and ahead: the depth limit
    at a speed the boat is leaving asked a 14.5 kn boat at 82 m for a 15° climb to 41 m, the
    15 kn row's, while it slowed to 13.5 kn in 20 s, and the pull-out read as 8 t of flooding
    (campaign seed 5 run 6727). Ahead, the speed is read no faster than that limit either: the
    speed channel stops an acceleration there, and read past it the 15 kn row's 41 m limit
    pulled the depth reference of a boat accelerating to 13.4 kn at 82 m up 40 m (seed 7 run
    2249)."""
    if not s.primed:
        reset(s, p, z, zd, th, q, u)
    s.tick += 1
    s.iterations = 0
    stamp_provenance(s, p)
    override.tick(s.override, p.override, now_s)
    estimator.update(s.depth, p.depth, s.depth_limiter.command, z, zd, u, dt)
    estimator.update(s.pitch, p.pitch, s.pitch_limiter.command, th, q, u, dt)
    estimator.update(s.speed, p.speed, s.speed_limiter.command, u, math.nan, u, dt)
    if abs(u) < math.inf:
        s.boundary_speed_mps = u
        tau = p.speed_rate_filter_s
        if not abs(s.speed_lp_mps) < math.inf:
            s.speed_lp_mps = u
        a = dt / (tau + dt) if dt > 0.0 else 0.0
        s.speed_lp_mps += a * (u - s.speed_lp_mps)
        s.accel_mps2 += a * ((u - s.speed_lp_mps) / tau - s.accel_mps2)
    s.depth_ahead_m = z
    if abs(zd) < math.inf and zd > 0.0:
        s.depth_ahead_m = _max(z, _min(z + zd * p.boundary_lead_s, s.depth_limiter.command))
    u_now = s.boundary_speed_mps
    u_ahead = u_now + s.accel_mps2 * p.boundary_lead_s
    hi = speed_limits(s, p, z)[1]
    if u_now > hi:
        u_now = _max(hi, u_now - p.speed_pull_back_mps)
        u_ahead = _min(u_ahead, u_now)
    elif u_ahead > hi:
        u_ahead = hi
    zx, zn = boundary(p, u_now)
    ax, an = boundary(p, u_ahead)
    s.z_max_m, s.z_min_m = _min(zx, ax), _max(zn, an)
    s.status.z_max_m = s.z_max_m
    s.status.z_min_m = s.z_min_m


@kernel
def boundary(p, u: float):
    """(z_max, z_min): the SOE's deep and shallow boundary at speed ``u``. Between two rows of
    the table the worse of the two holds (the shallower deep boundary, the deeper shallow one):
    the boundary can fall steeply between rows (jam to rise at speed) and the table does not say
    where; beyond the table's ends its end rows hold."""
    n = p.n_soe
    sp = p.soe_speed_mps
    if n <= 1 or not u > sp[0]:
        return p.soe_z_max_m[0], p.soe_z_min_m[0]
    if u >= sp[n - 1]:
        return p.soe_z_max_m[n - 1], p.soe_z_min_m[n - 1]
    k = 1
    while sp[k] < u:
        k += 1
    if u == sp[k]:
        return p.soe_z_max_m[k], p.soe_z_min_m[k]
    return (_min(p.soe_z_max_m[k - 1], p.soe_z_max_m[k]),
            _max(p.soe_z_min_m[k - 1], p.soe_z_min_m[k]))


@kernel
def _row_violation(p, i: int, z: float) -> float:
    """How far depth z lies outside row i's band (less the margins, widened by
    ``speed_row_slack_m``); 0 inside it."""
    hi = p.soe_z_max_m[i] - p.depth_margin_m + p.speed_row_slack_m
    lo = p.soe_z_min_m[i] + p.depth_shallow_margin_m - p.speed_row_slack_m
    if hi < lo:
        return math.inf
    return _max(z - hi, 0.0) + _max(lo - z, 0.0)


@kernel
def _nearest_safe_row(p, here: int, z: float, slowest_mps: float) -> int:
    """The row nearest to row ``here`` whose band holds depth z, the faster of two as near;
    other than ``here`` itself only rows at least ``slowest_mps`` fast; −1 if none."""
    n = p.n_soe
    for d in range(n):
        for i in (here + d, here - d):
            if (0 <= i < n and (d == 0 or p.soe_speed_mps[i] >= slowest_mps)
                    and _row_violation(p, i, z) == 0.0):
                return i
    return -1


@kernel
def speed_limits(s, p, z: float):
    """(lo, hi): the speeds at which depth z lies inside the SOE less its margins — both the
    deep boundary less ``depth_margin_m`` and the shallow one plus ``depth_shallow_margin_m``,
    each widened by ``speed_row_slack_m`` — as the run of adjacent safe table rows around the
    present speed. Where its own row is not safe, the run around the safe row nearest to it,
    the faster of two as near, and a row slower than ``speed_control_min_mps`` only if no row
    at least that fast is safe: below the stern planes' reversal speed the depth loop cannot
    hold the boat in the band (a dive plane lifts it). Between safe rows the speeds are safe
    (:func:`boundary` takes the worse row). hi is moved down by ``speed_margin_mps`` where the
    next row is not safe (the boundary may fall steeply just above it), lo up by the same where
    the row below is not; the table's ends mean 0 and the speed range. Nowhere safe at this
    depth: the speed of the row nearest to safety, held."""
    n = p.n_soe
    sp = p.soe_speed_mps
    u = s.boundary_speed_mps
    here = 0
    while here + 1 < n and sp[here + 1] <= u:
        here += 1
    if here + 1 < n and abs(sp[here + 1] - u) < abs(u - sp[here]):
        here += 1
    worst = math.inf
    best = _nearest_safe_row(p, here, z, p.speed_control_min_mps)
    if best < 0:
        best = _nearest_safe_row(p, here, z, -math.inf)
    if best < 0:
        for i in range(n):
            v = _row_violation(p, i, z)
            if v < worst:
                worst = v
                best = i
        return sp[best], sp[best]
    i0 = best
    while i0 > 0 and _row_violation(p, i0 - 1, z) == 0.0:
        i0 -= 1
    i1 = best
    while i1 + 1 < n and _row_violation(p, i1 + 1, z) == 0.0:
        i1 += 1
    lo = 0.0 if i0 == 0 else sp[i0] + p.speed_margin_mps
    hi = p.speed_order_max_mps if i1 == n - 1 else sp[i1] - p.speed_margin_mps
    if lo > hi:
        lo = hi = 0.5 * (sp[i0] + sp[i1])
    return lo, hi


@kernel
def limit_speed(s, p, order_mps: float, z: float, u: float, dt: float) -> float:
    """The speed order after limiting, to the speeds safe both at depth z and at the depth
    the boat dives to within ``boundary_lead_s`` (:func:`measure`): a boat diving from 35 m
    to 96 m at 13.4 kn under a 16.5 kn order was told of the 15 kn row's 42 m only when it
    passed there, at 14.1 kn and sinking 0.75 m/s (campaign seed 46 run 7575). Where no speed
    is safe at both, the present depth's limits hold (the depth limits stop the dive)."""
    lo, hi = speed_limits(s, p, z)
    za = s.depth_ahead_m
    if za > z:
        lo_a, hi_a = speed_limits(s, p, za)
        if _max(lo, lo_a) <= _min(hi, hi_a):
            lo, hi = _max(lo, lo_a), _min(hi, hi_a)
    if _due(s, _SPEED):
        # the dynamic-trim correction of the table's speed limits, smoothed: the speed loop
        # is slow (a₀ ≈ −0.05/s), so Δ̂ reaches the solution magnified by 1/|a₀| (a
        # 0.025 m/s² swing is 1 kn); never beyond the limit (the loop settles on its order);
        # the channel is solved every N_SLOTS ticks
        k = _min(1.0, N_SLOTS * dt / p.speed_trim_filter_s)
        up = _min(estimator.upper_limit_command(s.speed, p.speed, hi, hi) - hi, 0.0)
        n_it = s.speed.upper.iterations
        ok = s.speed.upper.converged
        down = 0.0
        if lo > 0.0:
            down = _max(estimator.lower_limit_command(s.speed, p.speed, lo, lo) - lo, 0.0)
            n_it = _max(n_it, s.speed.lower.iterations)
            ok = ok and s.speed.lower.converged
        _solved(s, CHANNEL_SPEED, ok, n_it)
        s.speed_up_mps += k * (up - s.speed_up_mps)
        s.speed_down_mps += k * (down - s.speed_down_mps)
        s.speed_hi_mps = hi + s.speed_up_mps
        s.speed_lo_mps = lo + s.speed_down_mps if lo > 0.0 else 0.0
    u_hi = s.speed_hi_mps
    u_lo = s.speed_lo_mps
    if u_lo > u_hi:
        # the corrections cross: the band is too narrow for the loop's transients. The upper
        # one holds, down to the table's lower limit: the deep boundary falls steeply above a
        # row (the speed cliff), and with the lower one in force at a one-row band at 213 m the
        # order went to 14.1 kn against a 14.0 kn limit and the boat 0.2 m past the deep
        # boundary for 1.75 s (campaign seed 43 run 9603)
        u_hi = _max(u_hi, lo)
        u_lo = u_hi
    st = s.status
    st.speed_hi_mps = u_hi           # the limit commands the limiter holds (with the override
    st.speed_lo_mps = u_lo           # off), as for the depth channel
    if _engaged(s):
        u_hi = p.hard_speed_max_mps
        u_lo = 0.0
    cmd = limiter.update(s.speed_limiter, p.speed_limiter, order_mps, u_lo, _max(u_hi, u_lo),
                         dt)
    st.speed_margin_mps = s.speed_limiter.margin
    st.trim_speed_mps = estimator.predicted_trim(s.speed)
    st.speed_requested_mps = order_mps
    st.speed_limited_mps = cmd
    return cmd


@kernel
def _depth_band(s, p):
    """(z_lo, z_hi): the shallow and deep depth limits at the present speed (soft ones)."""
    return s.z_min_m + p.depth_shallow_margin_m, s.z_max_m - p.depth_margin_m


@kernel
def limit_depth(s, p, order_m: float, z: float, u: float, dt: float) -> float:
    """The depth order after limiting: the limit commands lie within
    ``depth_cmd_beyond_limit_m`` beyond and ``depth_cmd_inside_limit_m`` inside their limits.
    At low speed the closed loop's gain a₀ is small and the model error's trim shift Δ̂/a₀
    large: at 5.6 kn a solve saturated at the surface, a 0 m deep limit command for 3.5 s,
    which pulled the depth reference from 105 m to the shallow limit (campaign seed 7 run
    300)."""
    z_lo, z_hi = _depth_band(s, p)
    if z_hi < z_lo:
        z_hi = z_lo
    if _due(s, _DEPTH):
        beyond = p.depth_cmd_beyond_limit_m
        inside = p.depth_cmd_inside_limit_m
        s.depth_hi_m = clip(estimator.upper_limit_command(s.depth, p.depth, z_hi, z_hi),
                            z_hi - inside, z_hi + beyond)
        s.depth_lo_m = clip(estimator.lower_limit_command(s.depth, p.depth, z_lo, z_lo),
                            z_lo - beyond, z_lo + inside)
        up, lw = s.depth.upper, s.depth.lower
        _solved(s, CHANNEL_DEPTH, up.converged and lw.converged,
                _max(up.iterations, lw.iterations))
    u_lo, u_hi = depth_limits_in_force(s, p)
    cmd = limiter.update(s.depth_limiter, p.depth_limiter, order_m, u_lo, u_hi, dt)
    st = s.status
    st.depth_hi_m = s.depth_hi_m
    st.depth_lo_m = s.depth_lo_m
    st.depth_margin_m = z_hi - z
    st.trim_depth_m = estimator.predicted_trim(s.depth)
    st.depth_requested_m = order_m
    st.depth_limited_m = cmd
    return cmd


@kernel
def depth_limits_in_force(s, p):
    """(lo, hi): the depth limit commands the depth limiter holds this tick (the hard limits
    with the override engaged)."""
    if _engaged(s):
        return p.hard_depth_min_m, p.hard_depth_max_m
    return s.depth_lo_m, _max(s.depth_hi_m, s.depth_lo_m)


@kernel
def guard_pitch_order(s, p, order_rad: float, z: float, zd: float) -> float:
    """A pitch order replaces the depth loop, but the depth limits still hold: within
    ``pitch_order_depth_band_m`` of the deep (shallow) limit the bow-down (bow-up) part of
    the order fades out linearly, and beyond the limit the guard asks for the opposite
    angle. The distance is the one ``pitch_order_lead_s`` ahead at the present depth rate: a
    boat climbing fast toward the shallow limit keeps climbing while its pitch comes down
    (at 17 kn and +20° it climbs 3 m/s). The limits are the soft ones, or the hard ones with the
    override engaged."""
    if _engaged(s):
        z_lo = p.hard_depth_min_m
        z_hi = p.hard_depth_max_m
    else:
        z_lo, z_hi = _depth_band(s, p)
    pmax = p.pitch_max_rad
    band = p.pitch_order_depth_band_m
    lead = p.pitch_order_lead_s * zd if abs(zd) < math.inf else 0.0
    lo = clip(-pmax * (z_hi - z - _max(lead, 0.0)) / band, -pmax, pmax)
    hi = clip(pmax * (z - z_lo + _min(lead, 0.0)) / band, -pmax, pmax)
    if lo > hi:
        lo = hi = 0.5 * (lo + hi)
    if not abs(order_rad) < math.inf:
        return 0.5 * (lo + hi) if abs(lo + hi) < math.inf else 0.0
    return clip(order_rad, lo, hi)


@kernel
def guard_rudder(s, p, rudder_rad: float, rudder_max_rad: float, z: float) -> float:
    """The rudder near the deep limit: within ``turn_guard_band_m`` of it the rudder's travel
    shrinks linearly from ``rudder_max_rad`` to ``turn_guard_rudder_rad`` at the limit (and
    beyond). A full-rudder turn bleeds speed faster than the depth loop can follow the SOE's
    deep boundary up: at 13.5 kn and 205 m it lost 3 kn in 40 s, the boundary rose 15 m and
    the heeled boat held its depth for 30 s with its planes at full rise (campaign seed 11 run
    6604; 7 deep exits of 2-4 m at 10.5-11 kn on seeds 11 and 12). The limits are the soft
    ones, or the hard ones with the override engaged."""
    z_hi = p.hard_depth_max_m if _engaged(s) else _depth_band(s, p)[1]
    room = z_hi - z
    if not (abs(room) < math.inf and abs(rudder_rad) < math.inf):
        return rudder_rad
    small = _min(p.turn_guard_rudder_rad, rudder_max_rad)
    lim = small + (rudder_max_rad - small) * clip(room / p.turn_guard_band_m, 0.0, 1.0)
    return clip(rudder_rad, -lim, lim)


@kernel
def limit_pitch(s, p, cmd_rad: float, th: float, u: float, dt: float) -> float:
    """The pitch command after limiting; then the status bits of the tick (active limits,
    convergence, iterations, interventions)."""
    lim = p.pitch_max_rad - p.pitch_margin_rad
    if _due(s, _PITCH):
        s.pitch_hi_rad = estimator.upper_limit_command(s.pitch, p.pitch, lim, lim)
        s.pitch_lo_rad = estimator.lower_limit_command(s.pitch, p.pitch, -lim, -lim)
        up, lw = s.pitch.upper, s.pitch.lower
        _solved(s, CHANNEL_PITCH, up.converged and lw.converged,
                _max(up.iterations, lw.iterations))
    u_hi = s.pitch_hi_rad
    u_lo = s.pitch_lo_rad
    if _engaged(s):
        u_hi = p.hard_pitch_max_rad
        u_lo = -p.hard_pitch_max_rad
    out = limiter.update(s.pitch_limiter, p.pitch_limiter, cmd_rad, u_lo, _max(u_hi, u_lo), dt)
    st = s.status
    st.pitch_hi_rad = s.pitch_hi_rad
    st.pitch_lo_rad = s.pitch_lo_rad
    st.pitch_margin_rad = p.pitch_max_rad - abs(th)
    st.trim_pitch_rad = estimator.predicted_trim(s.pitch)
    st.pitch_requested_rad = cmd_rad
    st.pitch_limited_rad = out
    dl, pl, sl = s.depth_limiter, s.pitch_limiter, s.speed_limiter
    bits = 0
    if sl.active:
        bits |= LIMIT_SPEED_HI if sl.side > 0 else LIMIT_SPEED_LO
    if dl.active:
        bits |= LIMIT_DEPTH_HI if dl.side > 0 else LIMIT_DEPTH_LO
    if pl.active:
        bits |= LIMIT_PITCH_HI if pl.side > 0 else LIMIT_PITCH_LO
    if _engaged(s):
        bits |= LIMIT_OVERRIDE
    st.active_limits = bits
    st.converged = s.converged
    st.iterations = s.iterations
    st.interventions = dl.interventions + pl.interventions + sl.interventions
    return out


def override_request(s, p, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
    """An operator's override request (outside the tick) on the EPS record views (or their
    1-element arrays): (MAV_RESULT, event text). See :mod:`override`."""
    if isinstance(s, np.ndarray):
        s, p = s[0], p[0]
    return override.request(s["override"], p["override"], kind, now_s, authenticated)
