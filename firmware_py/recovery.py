"""Casualty recoveries: the procedures the SOE assumed, each with an end, then a held safe state.

A detected casualty starts its procedure (:func:`start`); the procedure takes all actuators
(:func:`update`, once a tick, its orders set once per crew period and held between, as the
SOE's crew does) until its end condition, then the boat is held safe (``HOLD``) until the
operator acknowledges; control then returns to the autopilot with the jammed surface left out.

* **Stern-plane jam to dive** — crash stop (full astern), sail planes full rise, blow the
  MBT groups the procedure names; the shaft goes on astern until the boat is above
  ``stop_shaft_above_m`` (backing keeps the blown rise bow up with way on; stopped, the boat
  rises broadside and rolls). It ends when the shaft has stopped and the boat is not sinking.
* **Stern-plane jam to rise** — crash stop, the sail planes holding the recovery's depth
  (:func:`depth_hold`, the SOE's planesman), no blow; shaft stopped once the headway is off;
  ends once the shaft has stopped.
* **Flooding** — the emergency rise (tools/soe/default_spec.toml [flooding]): both planes hold
  the up-angle ``pitch_hold_rad`` with the planesman's law δ = clip(k_θ(θ − θ_hold) + k_q·q), the
  blow and vent valves steer the pitch predicted ``lead_s`` ahead (the bow group blows below one
  angle and vents above another, the stern group blows above its angle and vents below it),
  full ahead; it ends at the surface (depth above ``surface_m``).
* **Sail-plane jam, rudder jam** — the autopilot flies on with the surface left out at the
  reduced ``speed_mps`` holding the present depth and heading; it ends once the speed is down.
* **A stern-plane jam whose direction is not known yet** (the plane still runs away) — what
  both jam recoveries share: the crash stop, sail planes level, no blow; :func:`name` turns it
  into the jam to dive's or to rise's procedure once the plane has stopped.

Held safe state: shaft at ``hold_rpm``, planes and rudder at zero, vents shut; a group the
procedure blew is kept blown (its blow valve opens again when its gauge reads more water than
``reblow_above_frac``, until it reads less than ``dry_below_frac``): an MBT is open at the
bottom, so a boat that sinks back from the surface takes water into the tanks as the air
compresses and keeps sinking unless the air is renewed.
"""

from __future__ import annotations

import math

from subeps.firmware_py.arith import clip
from subeps.firmware_py.record import F, Record, kernel
from subeps.firmware_py.signals import (
    CASUALTY_FLOODING,
    CASUALTY_RUDDER_JAM,
    CASUALTY_SAIL_JAM,
    CASUALTY_SAIL_JAM_DIVE,
    CASUALTY_SAIL_JAM_RISE,
    CASUALTY_STERN_JAM,
    CASUALTY_STERN_JAM_DIVE,
    CASUALTY_STERN_JAM_RISE,
    CMD,
)

DEPTH_HOLD_PARAMS = Record("depth_hold_params", (
    F("k_depth", "rad/m", "pitch target per m deeper than the recovery's depth", lo=0.0),
    F("k_rate", "rad/(m/s)", "pitch target per m/s of sinking", lo=0.0),
    F("pitch_max_rad", "rad", "the pitch target within ±this", lo=0.0),
    F("k_theta", "1", "rad of plane per rad of pitch above the target"),
    F("k_q", "s", "rad of plane per rad/s of pitch rate"),
    F("plane_max_rad", "rad", "plane order within ±this", lo=0.0),
))
"""The SOE's planesman holding the recovery's depth (sim.casualty.DepthHold,
tools/soe/default_spec.toml [planesman])."""

CRASH_PARAMS = Record("crash_stop_params", (
    F("rpm", "rpm", "shaft order of the crash stop (negative: astern)"),
    F("sail_depth_hold", "", "the sail planes hold the recovery's depth (else sail_rad)", "?"),
    F("sail_rad", "rad", "sail-plane order (+ dive) when not holding the depth"),
    F("blow_fwd", "1", "forward MBT blow valve"),
    F("blow_aft", "1", "aft MBT blow valve"),
    F("stop_shaft_below_mps", "m/s", "the shaft is stopped once |u| is below this (0: not by "
      "speed)", lo=0.0),
    F("stop_shaft_above_m", "m", "... or once the boat is shallower than this (0: not by "
      "depth)", lo=0.0),
    F("end_sink_rate_mps", "m/s", "ends once the shaft is stopped and sinking slower", lo=-5.0),
))

RISE_PARAMS = Record("emergency_rise_params", (
    F("rpm", "rpm", "shaft order (full ahead)"),
    F("pitch_hold_rad", "rad", "up-angle both planes hold"),
    F("k_theta", "1", "planesman: rad of plane per rad of pitch above the hold angle"),
    F("k_q", "s", "planesman: rad of plane per rad/s of pitch rate"),
    F("stern_max_rad", "rad", "stern-plane limit of the planesman", lo=0.0),
    F("sail_max_rad", "rad", "sail-plane limit of the planesman", lo=0.0),
    F("bow_blow_below_rad", "rad", "forward group blows while the predicted pitch is below"),
    F("stern_blow_above_rad", "rad", "aft group blows while the predicted pitch is above"),
    F("stern_vent_below_rad", "rad", "aft group vents while the predicted pitch is below"),
    F("bow_vent_above_rad", "rad", "forward group vents while the predicted pitch is above"),
    F("lead_s", "s", "predicted pitch = θ + lead·q", lo=0.0),
    F("surface_m", "m", "the rise ends above this depth", lo=0.0),
))

SLOW_PARAMS = Record("slow_down_params", (
    F("speed_mps", "m/s", "speed order while a plane or the rudder is out", lo=0.0),
    F("end_speed_margin_mps", "m/s", "ends once the speed is within this of it", lo=0.0),
))

PARAMS = Record("recovery_params", (
    F("crew_period_s", "s", "orders are set once per crew period and held", lo=1e-3),
    F("hold_rpm", "rpm", "shaft order of the held safe state"),
    F("end_persist_s", "s", "an end condition must hold this long", lo=0.0),
    F("reblow_above_frac", "1", "held safe: blow a blown group again above this water fill",
      lo=0.0, hi=1.0),
    F("dry_below_frac", "1", "... until it reads below this", lo=0.0, hi=1.0),
    F("jam_dive", dtype=CRASH_PARAMS),
    F("jam_rise", dtype=CRASH_PARAMS),
    F("flooding", dtype=RISE_PARAMS),
    F("surface_jam", dtype=SLOW_PARAMS),
    F("depth_hold", dtype=DEPTH_HOLD_PARAMS),
))

STATE = Record("recovery_state", (
    F("casualty", "", "the procedure running (signals.Casualty)", "i8"),
    F("started_s", "s", "when it started", init=math.nan),
    F("crew_timer_s", "s", "time since the crew last set the orders"),
    F("orders", "", "the held orders, command vector layout", shape=(8,)),
    F("shaft_stopped", "", "the crash stop has taken the headway off", "?"),
    F("depth_rec_m", "m", "depth at the recovery's first crew instant (the planesman's)",
      init=math.nan),
    F("end_timer_s", "s", "time the end condition has held"),
    F("done", "", "the procedure has ended", "?"),
    F("ended_s", "s", "when it ended", init=math.nan),
    F("blown_fwd", "", "the procedure blew the forward group", "?"),
    F("blown_aft", "", "the procedure blew the aft group", "?"),
    F("reblow_fwd", "", "held safe: the forward group is being blown dry again", "?"),
    F("reblow_aft", "", "held safe: the aft group is being blown dry again", "?"),
))


@kernel
def start(s, casualty: int, now_s: float) -> None:
    s.casualty = casualty
    s.started_s = now_s
    s.crew_timer_s = math.inf          # the crew acts at once, then every period
    s.shaft_stopped = False
    s.depth_rec_m = math.nan
    s.end_timer_s = 0.0
    s.done = False
    s.ended_s = math.nan
    s.blown_fwd = s.blown_aft = s.reblow_fwd = s.reblow_aft = False
    for i in range(8):
        s.orders[i] = 0.0


@kernel
def name(s, casualty: int) -> None:
    """The casualty is now known more exactly (a jam's direction): its procedure takes over at
    once, the crash stop's progress kept."""
    s.casualty = casualty
    s.crew_timer_s = math.inf


@kernel
def depth_hold(h, th: float, q: float, z: float, z_rec: float, depth_rate: float) -> float:
    """The planesman's plane order holding depth z_rec (+ dive): a pitch target from the depth
    error and the depth rate (bow up while deep of it or sinking), flown with the pitch loop
    δ = k_θ(θ − θ_t) + k_q·q. Full rise (or dive) against a jam until the boat levels, then
    eased back toward z_rec at a small angle."""
    if not (th == th and q == q and z == z and depth_rate == depth_rate):
        return 0.0
    target = clip(h.k_depth * (z - z_rec) + h.k_rate * depth_rate, -h.pitch_max_rad,
                  h.pitch_max_rad)
    return clip(h.k_theta * (th - target) + h.k_q * q, -h.plane_max_rad, h.plane_max_rad)


@kernel
def _crash_stop(s, c, h, u: float, depth_rate: float, th: float, q: float, z: float) -> bool:
    """Crew instant of a crash stop: orders and the end condition (this instant)."""
    o = s.orders
    if not s.shaft_stopped and (abs(u) < c.stop_shaft_below_mps
                                or z < c.stop_shaft_above_m):
        s.shaft_stopped = True
    if not s.depth_rec_m == s.depth_rec_m:
        s.depth_rec_m = z
    o[CMD.stern_plane_cmd_rad] = 0.0      # the jammed plane does not answer
    o[CMD.sail_plane_cmd_rad] = (depth_hold(h, th, q, z, s.depth_rec_m, depth_rate)
                                 if c.sail_depth_hold else c.sail_rad)
    o[CMD.rudder_cmd_rad] = 0.0
    o[CMD.rpm_cmd] = 0.0 if s.shaft_stopped else c.rpm
    o[CMD.blow_fwd] = c.blow_fwd
    o[CMD.blow_aft] = c.blow_aft
    o[CMD.vent_fwd] = 0.0
    o[CMD.vent_aft] = 0.0
    return s.shaft_stopped and depth_rate < c.end_sink_rate_mps


@kernel
def _emergency_rise(s, r, th: float, q: float, z: float) -> bool:
    """Crew instant of the emergency rise: planesman, valves; ends at the surface."""
    o = s.orders
    o[CMD.rudder_cmd_rad] = 0.0
    o[CMD.rpm_cmd] = r.rpm
    if not (th == th and q == q):          # no attitude: full rise, blow all
        o[CMD.stern_plane_cmd_rad] = -r.stern_max_rad
        o[CMD.sail_plane_cmd_rad] = -r.sail_max_rad
        o[CMD.blow_fwd] = o[CMD.blow_aft] = 1.0
        o[CMD.vent_fwd] = o[CMD.vent_aft] = 0.0
        return False
    d = r.k_theta * (th - r.pitch_hold_rad) + r.k_q * q
    o[CMD.stern_plane_cmd_rad] = clip(d, -r.stern_max_rad, r.stern_max_rad)
    o[CMD.sail_plane_cmd_rad] = clip(d, -r.sail_max_rad, r.sail_max_rad)
    tp = th + r.lead_s * q
    o[CMD.blow_fwd] = 1.0 if tp < r.bow_blow_below_rad else 0.0
    o[CMD.blow_aft] = 1.0 if tp > r.stern_blow_above_rad else 0.0
    o[CMD.vent_fwd] = 1.0 if tp > r.bow_vent_above_rad else 0.0
    o[CMD.vent_aft] = 1.0 if tp < r.stern_vent_below_rad else 0.0
    return z < r.surface_m


@kernel
def update(s, p, dt: float, cmd, th: float, q: float, z: float, depth_rate: float,
           u: float) -> bool:
    """Run the procedure one tick, writing its orders into the command vector ``cmd``.

    For a sail-plane or rudder jam the caller's autopilot commands (already in ``cmd``, the
    surface left out, at the reduced speed) stand; only the end is judged here. Returns True
    once the procedure has ended (then :func:`hold` applies).
    """
    if s.done:
        return True
    c = s.casualty
    s.crew_timer_s += dt
    if s.crew_timer_s >= p.crew_period_s:
        s.crew_timer_s = 0.0
        h = p.depth_hold
        if c == CASUALTY_STERN_JAM_DIVE:
            end = _crash_stop(s, p.jam_dive, h, u, depth_rate, th, q, z)
        elif c == CASUALTY_STERN_JAM_RISE:
            end = _crash_stop(s, p.jam_rise, h, u, depth_rate, th, q, z)
        elif c == CASUALTY_STERN_JAM:           # direction not yet known: the common part
            _crash_stop(s, p.jam_dive, h, u, depth_rate, th, q, z)
            s.orders[CMD.sail_plane_cmd_rad] = 0.0
            s.orders[CMD.blow_fwd] = s.orders[CMD.blow_aft] = 0.0
            end = False
        elif c == CASUALTY_FLOODING:
            end = _emergency_rise(s, p.flooding, th, q, z)
        else:
            end = abs(u - p.surface_jam.speed_mps) < p.surface_jam.end_speed_margin_mps
        s.end_timer_s = s.end_timer_s + p.crew_period_s if end else 0.0
        if s.end_timer_s >= p.end_persist_s:
            s.done = True
    if (c == CASUALTY_SAIL_JAM_DIVE or c == CASUALTY_SAIL_JAM_RISE or c == CASUALTY_SAIL_JAM
            or c == CASUALTY_RUDDER_JAM):
        return s.done
    for i in range(8):
        cmd[i] = s.orders[i]
    if s.orders[CMD.blow_fwd] > 0.0:
        s.blown_fwd = True
    if s.orders[CMD.blow_aft] > 0.0:
        s.blown_aft = True
    return s.done


@kernel
def _reblow(blown: bool, active: bool, water_frac: float, p) -> bool:
    if not blown or not water_frac == water_frac:
        return False
    if active:
        return water_frac > p.dry_below_frac
    return water_frac > p.reblow_above_frac


@kernel
def hold(s, p, cmd, mbt_fwd_frac: float, mbt_aft_frac: float) -> None:
    """The held safe state after a procedure: shaft at ``hold_rpm``, surfaces at zero, vents
    shut, the groups the procedure blew kept dry (module docstring)."""
    for i in range(8):
        cmd[i] = 0.0
    cmd[CMD.rpm_cmd] = p.hold_rpm
    s.reblow_fwd = _reblow(s.blown_fwd, s.reblow_fwd, mbt_fwd_frac, p)
    s.reblow_aft = _reblow(s.blown_aft, s.reblow_aft, mbt_aft_frac, p)
    cmd[CMD.blow_fwd] = 1.0 if s.reblow_fwd else 0.0
    cmd[CMD.blow_aft] = 1.0 if s.reblow_aft else 0.0
