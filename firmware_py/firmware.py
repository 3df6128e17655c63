"""The fixed-rate firmware tick: sensors → validate → navigation → autopilot ⇄ EPS → casualty
detectors → recovery → commands.

:class:`Firmware` is the front end: it loads the vehicle's data files into one parameter record
and keeps one state record (:data:`PARAMS`, :data:`STATE`, composed of the blocks' records), and
``tick(now_s, sensor, frame_time_s)`` runs :func:`tick`, one compiled period over them. Time is
an input (the same clock as the frames' ``time_usec``; in lockstep the plant's); there is no
wall-clock read, no I/O and no allocation inside, and nothing raises out of it. Same inputs →
same outputs, bit for bit.

Order of a tick (DESIGN.md "The firmware loop"):

1. validate the sensor vector (NaN, range, jumps, staleness; held last-good values);
2. navigation: depth rate and heave velocity estimated from depth, attitude, log speed and the
   INS/DVL velocity (:mod:`subeps.firmware_py.nav`);
3. the operator's orders (depth, speed, heading, or a pitch order that replaces the depth loop);
   EPS on the speed and depth orders (limits from the SOE table at the present speed);
4. depth stage → pitch command; EPS on the pitch command; attitude, heading and speed stages;
5. casualty detectors (a jam per control surface, flooding from the heaviness observer, the
   sinking backstop); a detection starts the recovery the SOE assumed, which takes the
   actuators until its end, then the boat is held safe until the operator acknowledges;
6. failsafe: with stale sensors the planes go to zero and the shaft to slow ahead (a running
   recovery goes on). The jam detectors go on (the plane feedback has its own link), and so do
   the navigation and the heaviness observer while the log and the rate gyros are live (the
   depth carried on the INS/DVL, the attitude on the gyros): a casualty in the gap is found
   and answered in it, and a restart after it keeps their estimates.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from subeps.firmware_py import (
    autopilot,
    detectors,
    eps,
    eps_data,
    heave,
    nav,
    override,
    recovery,
    timing,
    validate,
)
from subeps.firmware_py.arith import finite
from subeps.firmware_py.heave import TERM as HEAVE_TERM
from subeps.firmware_py.record import F, ParameterError, Record, fill, kernel
from subeps.firmware_py.signals import (
    CASUALTY_FLOODING,
    CASUALTY_NONE,
    CASUALTY_RUDDER_JAM,
    CASUALTY_SAIL_JAM,
    CASUALTY_SAIL_JAM_DIVE,
    CASUALTY_SAIL_JAM_RISE,
    CASUALTY_STERN_JAM,
    CASUALTY_STERN_JAM_DIVE,
    CASUALTY_STERN_JAM_RISE,
    CMD,
    COMMAND,
    EPS_STATUS,
    FS_ACTUATOR_DISAGREE,
    FS_EPS_OVERRIDDEN,
    FS_FLOODING_DETECTED,
    FS_INTERNAL_ERROR,
    FS_JAM_DETECTED,
    FS_SENSOR_INVALID,
    FS_SENSOR_STALE,
    KNOT_MPS,
    MODE_FAILSAFE,
    MODE_HOLD,
    MODE_NORMAL,
    MODE_RECOVERY,
    N_COMMAND,
    N_ORDER,
    ORD,
    ORDER,
    OVERRIDE_ENGAGED,
    SENSOR,
    SNS,
    Casualty,
    MavResult,
    Mode,
)

DATA_DIR = Path(__file__).with_name("data")

PARAMS = Record("firmware_params", (
    F("dt_s", "s", "tick period", lo=1e-4),
    F("eps_enabled", "", "the EPS limits the orders", "?"),
    F("safe_rpm", "rpm", "shaft order of the stale-sensor safe state"),
    F("log_hold_s", "s", "in the safe state the estimators go on on the log's last value for "
      "up to this long", lo=0.0),
    F("validator", dtype=validate.PARAMS),
    F("nav", dtype=nav.PARAMS),
    F("autopilot", dtype=autopilot.PARAMS),
    F("eps", dtype=eps.PARAMS),
    F("heave", dtype=heave.PARAMS),
    F("stern_jam", dtype=detectors.JAM_PARAMS),
    F("sail_jam", dtype=detectors.JAM_PARAMS),
    F("rudder_jam", dtype=detectors.JAM_PARAMS),
    F("blind_jam", dtype=detectors.BLIND_PARAMS),
    F("flood", dtype=detectors.FLOOD_PARAMS),
    F("sinking", dtype=detectors.SINK_PARAMS),
    F("recovery", dtype=recovery.PARAMS),
))

STATE = Record("firmware_state", (
    F("validator", dtype=validate.STATE),
    F("nav", dtype=nav.STATE),
    F("autopilot", dtype=autopilot.STATE),
    F("eps", dtype=eps.STATE),
    F("heave", dtype=heave.STATE),
    F("stern_jam", dtype=detectors.JAM_STATE),
    F("sail_jam", dtype=detectors.JAM_STATE),
    F("rudder_jam", dtype=detectors.JAM_STATE),
    F("flood", dtype=detectors.FLOOD_STATE),
    F("sinking", dtype=detectors.SINK_STATE),
    F("recovery", dtype=recovery.STATE),
    F("orders", "", "the operator's orders (signals.ORDER layout; NaN: none)",
      shape=(N_ORDER,), init=math.nan),
    F("cmd", "", "the commands of the last tick (signals.COMMAND layout)", shape=(N_COMMAND,)),
    F("mode", "", "signals.Mode", "i8"),
    F("casualty", "", "signals.Casualty being answered (or last answered)", "i8"),
    F("failsafe", "", "signals.Failsafe bits", "i8"),
    F("stern_ok", "", "the stern planes are in use", "?", init=1),
    F("sail_ok", "", "the sail planes are in use", "?", init=1),
    F("rudder_ok", "", "the rudder is in use", "?", init=1),
    F("hold_depth_m", "m", "depth held by a surface-jam recovery", init=math.nan),
    F("detected_s", "s", "when the casualty was detected", init=math.nan),
    F("started", "", "the control loop runs (reset after a failsafe)", "?"),
    F("since_start_s", "s", "time since the control loop (re)started"),
    F("pitch_dr_rad", "rad", "the pitch carried on the pitch rate while the sensors are stale "
      "(the last good pitch otherwise)", init=math.nan),
    F("estimators_live", "", "the navigation and the heaviness observer have run on every tick "
      "since the control loop last started (in the stale-sensor state too, while their own "
      "sensors were live): a restart keeps them", "?"),
    F("stale_s", "s", "length of the present (or the last) stale-sensor state"),
    F("log_back_s", "s", "time since the log was last usable (the flood rule waits while the "
      "estimators run on its held value)", init=1e9),
    F("ticks", "", "ticks run", "i8"),
    F("failsafe_ticks", "", "ticks in the stale-sensor safe state", "i8"),
    F("failsafe_entries", "", "entries into the stale-sensor safe state", "i8"),
    F("internal_errors", "", "ticks whose commands were not finite", "i8"),
    F("acks", "", "casualty acknowledgements taken", "i8"),
    F("probe", dtype=timing.PROBE),
))


LOG = Record("firmware_log", (
    F("t_s", "s", "tick time"),
    F("mode", "", "signals.Mode", "i8"),
    F("casualty", "", "signals.Casualty", "i8"),
    F("failsafe", "", "signals.Failsafe bits", "i8"),
    *(F("order_" + sig.name, sig.unit, sig.doc) for sig in ORDER.signals),
    *(F(sig.name, sig.unit, sig.doc) for sig in COMMAND.signals),
    F("depth_est_m", "m", "navigation depth estimate"),
    F("depth_rate_est_mps", "m/s", "navigation depth-rate estimate"),
    F("heave_est_mps", "m/s", "navigation heave-velocity estimate"),
    F("heaviness_t", "t", "heaviness observer ΔŴ"),
    F("heaviness_rate_tps", "t/s", "its rate"),
    F("depth_stage_pitch_cmd_rad", "rad", "the depth stage's pitch command"),
    F("pitch_cmd_rad", "rad", "pitch command flown (after a pitch order and the EPS)"),
    F("depth_ref_m", "m", "prefiltered depth reference"),
    F("speed_ref_mps", "m/s", "speed reference"),
    *(F("eps_" + sig.name, sig.unit, sig.doc, sig.dtype) for sig in EPS_STATUS.signals),
), "The firmware's own log: one row per tick (the firmware process's firmware.csv header).")


@kernel
def log_row(S, row, t_s: float) -> None:
    """Copy this tick's outputs into the log row ``row`` (a LOG record view)."""
    s = S[0]
    row.t_s = t_s
    row.mode = s.mode
    row.casualty = s.casualty
    row.failsafe = s.failsafe
    o, c = s.orders, s.cmd
    row.order_depth_m = o[ORD.depth_m]
    row.order_speed_mps = o[ORD.speed_mps]
    row.order_heading_rad = o[ORD.heading_rad]
    row.order_pitch_rad = o[ORD.pitch_rad]
    row.stern_plane_cmd_rad = c[CMD.stern_plane_cmd_rad]
    row.sail_plane_cmd_rad = c[CMD.sail_plane_cmd_rad]
    row.rudder_cmd_rad = c[CMD.rudder_cmd_rad]
    row.rpm_cmd = c[CMD.rpm_cmd]
    row.blow_fwd = c[CMD.blow_fwd]
    row.blow_aft = c[CMD.blow_aft]
    row.vent_fwd = c[CMD.vent_fwd]
    row.vent_aft = c[CMD.vent_aft]
    row.depth_est_m = s.nav.z_m
    row.depth_rate_est_mps = s.nav.depth_rate_mps
    row.heave_est_mps = s.nav.w_mps
    row.heaviness_t = s.heave.heaviness_t
    row.heaviness_rate_tps = s.heave.heaviness_rate_tps
    row.depth_stage_pitch_cmd_rad = s.autopilot.pitch_cmd_rad
    row.pitch_cmd_rad = s.autopilot.pitch_flown_rad
    row.depth_ref_m = s.autopilot.depth_ref_m
    row.speed_ref_mps = s.autopilot.speed_ref_mps
    e = s.eps.status
    row.eps_active_limits = e.active_limits
    row.eps_speed_margin_mps = e.speed_margin_mps
    row.eps_depth_margin_m = e.depth_margin_m
    row.eps_pitch_margin_rad = e.pitch_margin_rad
    row.eps_trim_speed_mps = e.trim_speed_mps
    row.eps_trim_depth_m = e.trim_depth_m
    row.eps_trim_pitch_rad = e.trim_pitch_rad
    row.eps_speed_requested_mps = e.speed_requested_mps
    row.eps_depth_requested_m = e.depth_requested_m
    row.eps_pitch_requested_rad = e.pitch_requested_rad
    row.eps_speed_limited_mps = e.speed_limited_mps
    row.eps_depth_limited_m = e.depth_limited_m
    row.eps_pitch_limited_rad = e.pitch_limited_rad
    row.eps_converged = e.converged
    row.eps_iterations = e.iterations
    row.eps_soe_table_id = e.soe_table_id
    row.eps_soe_boundary = e.soe_boundary
    row.eps_soe_samples = e.soe_samples
    row.eps_speed_hi_mps = e.speed_hi_mps
    row.eps_speed_lo_mps = e.speed_lo_mps
    row.eps_depth_hi_m = e.depth_hi_m
    row.eps_depth_lo_m = e.depth_lo_m
    row.eps_pitch_hi_rad = e.pitch_hi_rad
    row.eps_pitch_lo_rad = e.pitch_lo_rad
    row.eps_z_max_m = e.z_max_m
    row.eps_z_min_m = e.z_min_m
    row.eps_interventions = e.interventions


# ------------------------------------------------------------------------------ the tick
@kernel
def _gauge_depth(s, h) -> float:
    """The depth gauge less the steps the navigation has carried into its offset."""
    return h[SNS.depth_m] - s.nav.depth_offset_m


@kernel
def _restart(s, p, h) -> None:
    """(Re)start the control loop from the live state (bumpless)."""
    vs = s.validator
    z, u = _gauge_depth(s, h), h[SNS.speed_mps]
    autopilot.reset(s.autopilot, p.autopilot, z, u)
    if not s.estimators_live:               # a gap in their inputs: start them afresh
        nav.reset(s.nav, p.nav, h[SNS.depth_m], h[SNS.q_radps])
        if s.stale_s <= p.heave.resume_gap_max_s:    # the flood rule's timer resumes too
            heave.suspend(s.heave)
        else:
            heave.reset(s.heave)
            s.flood.timer_s = 0.0
    s.estimators_live = True
    s.sinking.timer_s = 0.0
    # a surface whose feedback is out restarts where its servo model is, not at a held
    # feedback seconds old: after a link loss inside a stern-plane dropout the model jumped
    # to the 15-17° held value while the plane had been driven towards zero, and the
    # heaviness observer read the difference as 8.9 t of flooding (review of 606edb7)
    _restart_jam(s.stern_jam, h[SNS.stern_plane_rad], validate.current(vs, SNS.stern_plane_rad))
    _restart_jam(s.sail_jam, h[SNS.sail_plane_rad], validate.current(vs, SNS.sail_plane_rad))
    _restart_jam(s.rudder_jam, h[SNS.rudder_rad], validate.current(vs, SNS.rudder_rad))
    s.since_start_s = 0.0
    o = s.orders
    if not finite(o[ORD.depth_m]):
        o[ORD.depth_m] = z
    if not finite(o[ORD.speed_mps]):
        o[ORD.speed_mps] = u
    if not finite(o[ORD.heading_rad]):
        o[ORD.heading_rad] = h[SNS.yaw_rad]
    s.started = True


@kernel
def _restart_jam(j, feedback_rad: float, current: bool) -> None:
    """Restart a jam detector at the surface's feedback, or at its servo model without one."""
    detectors.jam_reset(j, feedback_rad if current else j.model_rad + j.offset_rad)


@kernel
def _safe_state(s, p) -> None:
    """Sensors lost: planes and rudder to zero, shaft to slow ahead, no blow; a running
    recovery keeps the actuators (it acts on the last good values)."""
    c = s.cmd
    for i in range(N_COMMAND):
        c[i] = 0.0
    c[CMD.rpm_cmd] = p.safe_rpm
    if s.mode == MODE_NORMAL:
        s.mode = MODE_FAILSAFE


@kernel
def _detect(s, p, now_s: float) -> None:
    """Start the recovery of a newly detected casualty (a jam first: it explains the rest)."""
    c = CASUALTY_NONE
    if s.stern_jam.detected and not s.stern_jam.answered:
        c = CASUALTY_STERN_JAM
        s.stern_ok = False
        s.stern_jam.answered = True
    elif s.sail_jam.detected and not s.sail_jam.answered:
        c = CASUALTY_SAIL_JAM
        s.sail_ok = False
        s.sail_jam.answered = True
    elif s.rudder_jam.detected and not s.rudder_jam.answered:
        c = CASUALTY_RUDDER_JAM
        s.rudder_ok = False
        s.rudder_jam.answered = True
    elif ((s.flood.detected and not s.flood.answered)
          or (s.sinking.detected and not s.sinking.answered)):
        c = CASUALTY_FLOODING
        s.flood.answered = s.sinking.answered = True
    if c != CASUALTY_NONE:
        s.mode = MODE_RECOVERY
        s.casualty = c
        s.detected_s = now_s
        s.hold_depth_m = _gauge_depth(s, s.validator.held)
        recovery.start(s.recovery, c, now_s)


@kernel
def _attitude_current(vs) -> bool:
    """The INS attitude (pitch and roll) is a measurement of this tick."""
    return validate.current(vs, SNS.pitch_rad) and validate.current(vs, SNS.roll_rad)


@kernel
def _navigate(s, p, dt: float, h) -> None:
    """The navigation estimate of this tick (:mod:`subeps.firmware_py.nav`)."""
    vs = s.validator
    nav.update(s.nav, p.nav, dt, h[SNS.depth_m], validate.usable(vs, SNS.depth_m),
               h[SNS.pitch_rad], h[SNS.roll_rad], h[SNS.speed_mps],
               h[SNS.q_radps] if validate.usable(vs, SNS.q_radps) else math.nan,
               h[SNS.r_radps] if validate.usable(vs, SNS.r_radps) else math.nan,
               h[SNS.v_mps] if validate.usable(vs, SNS.v_mps) else math.nan,
               h[SNS.w_mps], validate.usable(vs, SNS.w_mps),
               h[SNS.p_radps] if validate.usable(vs, SNS.p_radps) else math.nan,
               _attitude_current(vs), validate.current(vs, SNS.depth_m),
               h[SNS.yaw_rad] if validate.current(vs, SNS.yaw_rad) else math.nan)


@kernel
def _own_sensors_live(s, p) -> bool:
    """What the navigation and the heaviness observer cannot do without is current this tick:
    the log (or its last value, for ``log_hold_s``: the speed changes little in seconds) and
    the rate gyros, or the INS attitude and heading to take the rates from (once the derived
    rates have run ``ins_rate_warm_s``: with the gyros out for 9 s 6 s after a hole opened, the
    observer stopped and restarted cold, and the flood was found 11 s late, seed 31 run 2217).
    The depth gauge the navigation carries on the INS/DVL, the attitude on the gyros."""
    vs = s.validator
    log = (validate.current(vs, SNS.speed_mps)
           or vs.last_frame_s - vs.held_time[SNS.speed_mps] <= p.log_hold_s)
    gyros = validate.current(vs, SNS.q_radps) and validate.current(vs, SNS.r_radps)
    ins = (_attitude_current(vs) and validate.current(vs, SNS.yaw_rad)
           and s.nav.ins_rate_s >= p.nav.ins_rate_warm_s)
    roll = validate.current(vs, SNS.p_radps) or _attitude_current(vs)
    return log and roll and (gyros or ins)


@kernel
def _heaviness(s, p, dt: float, h, z: float) -> None:
    """The heaviness observer and the flood rule of this tick (after the jam detectors)."""
    vs, hv = s.validator, s.heave
    v_dvl = s.nav.v_mps if finite(s.nav.v_mps) else 0.0
    # a plane whose feedback is out is where its servo model is, not at the held feedback (held
    # 5.6° off the moving plane at 17 kn it read as 9 t: a false flood alarm, seed 16 run 5691)
    stern = (h[SNS.stern_plane_rad] - s.stern_jam.offset_rad
             if validate.current(vs, SNS.stern_plane_rad) else s.stern_jam.model_rad)
    sail = (h[SNS.sail_plane_rad] - s.sail_jam.offset_rad
            if validate.current(vs, SNS.sail_plane_rad) else s.sail_jam.model_rad)
    attitude = _attitude_current(vs)
    th = h[SNS.pitch_rad] if attitude else s.nav.theta_rad
    phi = h[SNS.roll_rad] if attitude else s.nav.phi_b_rad
    heave.update(hv, p.heave, dt, h[SNS.speed_mps], s.nav.w_mps, th, phi, s.nav.q_hull_radps,
                 stern, sail, v_dvl, s.nav.r_hull_radps,
                 s.nav.p_hull_radps if finite(s.nav.p_hull_radps) else 0.0, s.nav.w_switched,
                 (s.nav.w_from_dvl and not validate.current(vs, SNS.w_mps))   # a held frame
                 or (not s.nav.w_from_dvl and s.nav.dvl_lost_s < p.heave.coast_s),
                 s.nav.bias_mps if s.nav.w_from_dvl else 0.0,
                 s.nav.q_radps if s.nav.rates_from_ins or s.nav.hull_rates_from_ins else math.nan)
    unexplained = hv.inconsistent or (s.nav.attitude_inconsistent
                                      and not s.nav.hull_rates_from_ins)
    # coasting (no w to correct on) holds the rule's timer, as a warm resume's settle does; it
    # suspended the rule for 5 s after the gap, and a flood whose timer was running when a
    # 1.35 s link loss came was found 1.5 s late (seed 29 run 6571)
    settling = (hv.coasting or hv.since_resume_s < p.heave.resume_settle_s
                or s.log_back_s < p.heave.resume_settle_s)
    _blind_jams(s, p, dt, h, z, not (unexplained or settling))
    dmin, dmax = p.flood.disagree_min_s, p.flood.disagree_max_s
    jam_like = (detectors.jam_disagrees(s.stern_jam, dmin, dmax)
                or detectors.jam_disagrees(s.sail_jam, dmin, dmax)
                or detectors.jam_disagrees(s.rudder_jam, dmin, dmax))
    detectors.flood_update(s.flood, p.flood, dt, hv.heaviness_t, hv.heaviness_rate_tps,
                           hv.age_s, z, jam_like or unexplained, settling)


@kernel
def _blind_jams(s, p, dt: float, h, z: float, measuring: bool) -> None:
    """The response rule for a stern or sail plane whose feedback is out (after the heaviness
    observer and the jam detectors, whose ``blind`` says so): judged while the observer is
    settled and ``measuring`` (what holds or suspends the flood rule does not hold), the other
    plane's feedback current, and no casualty answered (a recovery blows and drives the planes
    itself)."""
    hv, ph = s.heave, p.heave
    u = h[SNS.speed_mps]
    judged = (measuring and hv.started and hv.age_s > p.flood.settle_s
              and z > p.flood.min_depth_m and finite(u)
              and (s.mode == MODE_NORMAL or s.mode == MODE_FAILSAFE))
    too_fast = detectors.flood_too_fast(p.flood, hv.heaviness_rate_tps, z)
    per = u * u * ph.tonnes_per_mps2
    detectors.jam_blind_update(s.stern_jam, p.stern_jam, p.blind_jam, dt, hv.heaviness_t,
                               ph.c[HEAVE_TERM.uu_stern] * per, too_fast,
                               judged and not s.sail_jam.blind)
    detectors.jam_blind_update(s.sail_jam, p.sail_jam, p.blind_jam, dt, hv.heaviness_t,
                               ph.c[HEAVE_TERM.uu_sail] * per, too_fast,
                               judged and not s.stern_jam.blind)


@kernel
def _jam_detectors(s, p, dt: float, h) -> None:
    """The surfaces' feedback against the commands sent last tick (before this tick's)."""
    last, vs = s.cmd, s.validator
    detectors.jam_update(s.stern_jam, p.stern_jam, dt, last[CMD.stern_plane_cmd_rad],
                         h[SNS.stern_plane_rad], validate.current(vs, SNS.stern_plane_rad))
    detectors.jam_update(s.sail_jam, p.sail_jam, dt, last[CMD.sail_plane_cmd_rad],
                         h[SNS.sail_plane_rad], validate.current(vs, SNS.sail_plane_rad))
    detectors.jam_update(s.rudder_jam, p.rudder_jam, dt, last[CMD.rudder_cmd_rad],
                         h[SNS.rudder_rad], validate.current(vs, SNS.rudder_rad))


@kernel
def _name_jam(s) -> None:
    """A jam answered before its direction was known: named once the plane has stopped."""
    c = s.casualty
    if c == CASUALTY_STERN_JAM and s.stern_jam.settled:
        c = CASUALTY_STERN_JAM_DIVE if s.stern_jam.direction > 0 else CASUALTY_STERN_JAM_RISE
    elif c == CASUALTY_SAIL_JAM and s.sail_jam.settled:
        c = CASUALTY_SAIL_JAM_DIVE if s.sail_jam.direction > 0 else CASUALTY_SAIL_JAM_RISE
    else:
        return
    s.casualty = c
    recovery.name(s.recovery, c)


@kernel
def tick(S, P, sensor, frame_time_s: float, now_s: float) -> None:
    """One control period over the state ``S`` and parameters ``P`` (1-element records)."""
    s = S[0]
    p = P[0]
    dt = p.dt_s
    s.ticks += 1
    tp = s.probe
    timing.begin(tp)
    status = validate.validate(s.validator, p.validator, sensor, frame_time_s, now_s)
    h = s.validator.held
    z, th, psi = h[SNS.depth_m], h[SNS.pitch_rad], h[SNS.yaw_rad]
    r, u = h[SNS.r_radps], h[SNS.speed_mps]
    fs = 0
    if status & (validate.STALE | validate.FRAME_STALE) or not finite(z + th + u):
        fs |= FS_SENSOR_STALE
    elif status:
        fs |= FS_SENSOR_INVALID
    vs = s.validator
    s.log_back_s = s.log_back_s + dt if validate.usable(vs, SNS.speed_mps) else 0.0
    timing.mark(tp, timing.ST_VALIDATE)
    if fs & FS_SENSOR_STALE:
        if not s.failsafe & FS_SENSOR_STALE:
            s.failsafe_entries += 1
            s.stale_s = 0.0
        s.stale_s += dt
        s.failsafe_ticks += 1
        # the planes report on their own link: a jam in the safe state (a gyro out, say) is
        # found and answered now, not after the sensors are back (the stern planes jammed 24°
        # to dive for 5.7 s with the roll gyro out and were found 5.8 s late: seed 23 run 1991)
        _jam_detectors(s, p, dt, h)
        timing.mark(tp, timing.ST_DETECTORS)    # each part of this path timed in its stage
        _safe_state(s, p)
        timing.mark(tp, timing.ST_CASUALTY)
        # and while their own sensors are live (the depth gauge out, or the rate gyros with the
        # INS attitude and heading in) the
        # navigation and the heaviness observer go on: a flood is not lost in the gap and
        # its estimate not restarted after it (a depth-gauge dropout just after a hole
        # opened: found 19.6 s after the onset, 4.7 s late, seed 23 run 773)
        if s.estimators_live and _own_sensors_live(s, p):
            _navigate(s, p, dt, h)
            timing.mark(tp, timing.ST_NAVIGATION)
            _heaviness(s, p, dt, h, _gauge_depth(s, h)
                       if validate.usable(s.validator, SNS.depth_m) else s.nav.z_m)
            timing.mark(tp, timing.ST_DETECTORS)
        else:
            s.estimators_live = False
        if s.mode == MODE_FAILSAFE:
            _detect(s, p, now_s)
        if s.mode == MODE_RECOVERY:
            _name_jam(s)
            # the pitch sensor out: the pitch carried on the gyro (a pitch held for 9 s let an
            # aft-flood rise blow the bow up to 54°: seed 16 run 2931)
            vs = s.validator
            q = h[SNS.q_radps] if validate.usable(vs, SNS.q_radps) else s.nav.q_radps
            if validate.usable(vs, SNS.pitch_rad):
                s.pitch_dr_rad = th
            elif finite(q + s.pitch_dr_rad):
                s.pitch_dr_rad += q * dt
            recovery.update(s.recovery, p.recovery, dt, s.cmd,
                            s.pitch_dr_rad if finite(s.pitch_dr_rad) else th, q,
                            _gauge_depth(s, h),
                            s.nav.depth_rate_mps, u)
        elif s.mode == MODE_HOLD:
            recovery.hold(s.recovery, p.recovery, s.cmd, h[SNS.mbt_fwd_water_frac],
                          h[SNS.mbt_aft_water_frac])
        s.failsafe = fs
        s.started = False
        timing.mark(tp, timing.ST_CASUALTY)
        return
    if s.mode == MODE_FAILSAFE:             # sensors are back: resume from the live state
        s.mode = MODE_NORMAL
    s.pitch_dr_rad = th
    if not s.started:
        _restart(s, p, h)
    s.since_start_s += dt
    _navigate(s, p, dt, h)
    z = _gauge_depth(s, h)
    zd = s.nav.depth_rate_smooth_mps
    q = s.nav.q_radps
    th_f = s.nav.theta_rad                   # the loops fly the filtered pitch and depth
    z_f = s.nav.z_m
    timing.mark(tp, timing.ST_NAVIGATION)

    # ---- orders and the EPS
    o = s.orders
    depth_order = o[ORD.depth_m]
    speed_order = o[ORD.speed_mps]
    heading_order = o[ORD.heading_rad]
    pitch_order = o[ORD.pitch_rad]
    c = s.casualty
    surface_jam = s.mode == MODE_RECOVERY and (c == CASUALTY_SAIL_JAM_DIVE
                                               or c == CASUALTY_SAIL_JAM_RISE
                                               or c == CASUALTY_SAIL_JAM
                                               or c == CASUALTY_RUDDER_JAM)
    if surface_jam:
        depth_order = s.hold_depth_m
        speed_order = p.recovery.surface_jam.speed_mps
        pitch_order = math.nan
    ap = s.autopilot
    e = s.eps
    timing.mark(tp, timing.ST_ORDERS)
    if p.eps_enabled:
        eps.measure(e, p.eps, now_s, z, zd, th, q, u, dt)
        speed_order = eps.limit_speed(e, p.eps, speed_order, z, u, dt)
        depth_order = eps.limit_depth(e, p.eps, depth_order, z, u, dt)
    timing.mark(tp, timing.ST_EPS_SPEED_DEPTH)
    if finite(pitch_order):                 # the depth reference follows the boat meanwhile,
        autopilot.follow(ap, z_f, zd)        # so the depth loop takes over from where it is
    elif p.eps_enabled:
        lo, hi = eps.depth_limits_in_force(e, p.eps)
        autopilot.bound_reference(ap, lo, hi)
    pitch_cmd = autopilot.depth_stage(ap, p.autopilot, depth_order, z_f, zd, u)
    timing.mark(tp, timing.ST_DEPTH_STAGE)
    if finite(pitch_order):
        pitch_cmd = pitch_order
        if p.eps_enabled:
            pitch_cmd = eps.guard_pitch_order(e, p.eps, pitch_cmd, z, zd)
    if p.eps_enabled:
        pitch_cmd = eps.limit_pitch(e, p.eps, pitch_cmd, th, u, dt)
    timing.mark(tp, timing.ST_EPS_PITCH)
    autopilot.pitch_command_used(ap, p.autopilot, pitch_cmd, not finite(pitch_order))
    autopilot.attitude_stage(ap, p.autopilot, pitch_cmd, th_f, q, zd, u, s.stern_ok, s.sail_ok,
                             not finite(pitch_order))
    autopilot.heading_stage(ap, p.autopilot, heading_order, psi, r, u, s.rudder_ok)
    if p.eps_enabled:
        ap.rudder_cmd_rad = eps.guard_rudder(e, p.eps, ap.rudder_cmd_rad,
                                             p.autopilot.rudder_max_rad, z)
    autopilot.speed_stage(ap, p.autopilot, speed_order, u, r)
    timing.mark(tp, timing.ST_ATTITUDE)

    # ---- casualty detectors
    _jam_detectors(s, p, dt, h)
    disagree = s.stern_jam.disagree or s.sail_jam.disagree or s.rudder_jam.disagree
    if disagree:
        fs |= FS_ACTUATOR_DISAGREE
    _heaviness(s, p, dt, h, z)
    full_rise = (ap.stern_cmd_rad <= -p.sinking.full_rise_share * p.autopilot.stern_max_rad
                 or ap.pitch_cmd_rad >= p.sinking.full_rise_share
                 * p.autopilot.pitch_cmd_max_rad)
    detectors.sinking_update(s.sinking, p.sinking, dt, zd, z, ap.depth_ref_m, th, full_rise,
                             not finite(o[ORD.pitch_rad]), s.since_start_s)
    timing.mark(tp, timing.ST_DETECTORS)

    # ---- commands: the autopilot's, or the recovery's, or the held safe state
    cmd = s.cmd
    cmd[CMD.stern_plane_cmd_rad] = ap.stern_cmd_rad
    cmd[CMD.sail_plane_cmd_rad] = ap.sail_cmd_rad
    cmd[CMD.rudder_cmd_rad] = ap.rudder_cmd_rad
    cmd[CMD.rpm_cmd] = ap.rpm_cmd
    cmd[CMD.blow_fwd] = cmd[CMD.blow_aft] = cmd[CMD.vent_fwd] = cmd[CMD.vent_aft] = 0.0
    if s.mode == MODE_NORMAL:
        _detect(s, p, now_s)
    if s.mode == MODE_RECOVERY:
        _name_jam(s)
        if recovery.update(s.recovery, p.recovery, dt, cmd, th, q, z, zd, u):
            s.mode = MODE_HOLD
            s.recovery.ended_s = now_s
    if s.mode == MODE_HOLD:
        recovery.hold(s.recovery, p.recovery, cmd, h[SNS.mbt_fwd_water_frac],
                      h[SNS.mbt_aft_water_frac])
    if s.casualty != CASUALTY_NONE and s.mode != MODE_NORMAL:
        fs |= FS_FLOODING_DETECTED if s.casualty == CASUALTY_FLOODING else FS_JAM_DETECTED
    if p.eps_enabled and e.override.state == OVERRIDE_ENGAGED:
        fs |= FS_EPS_OVERRIDDEN
    timing.mark(tp, timing.ST_CASUALTY)
    ok = True
    for i in range(N_COMMAND):
        ok = ok and finite(cmd[i])
    if not ok:                               # never send a non-finite command
        s.internal_errors += 1
        fs |= FS_INTERNAL_ERROR
        _safe_state(s, p)
    s.failsafe = fs
    timing.mark(tp, timing.ST_OUTPUT)


# ------------------------------------------------------------------------------ front end
def _table(raw: dict, key: str, file: str) -> dict:
    t = raw.get(key)
    if not isinstance(t, dict):
        raise ParameterError(f"{file}: missing table [{key}]")
    return {k: v for k, v in t.items() if k != "source"}


def load_params(vehicle: str = "suboff70", rate_hz: float = 20.0, *, eps_enabled: bool = True,
                soe_path: str | Path | None = None, data_dir: Path = DATA_DIR,
                soe_info: dict | None = None, flood_detection: bool = True,
                **eps_options) -> np.ndarray:
    """The firmware's parameter record for ``vehicle`` at ``rate_hz`` from its data files.

    With ``eps_enabled`` the EPS must load (its data, the SOE table, the networks): anything
    missing or malformed raises, so a firmware that was asked to protect never runs without.
    ``soe_info``, if given, receives the SOE table read (path, boundary, provenance).
    ``flood_detection=False`` (identification flights: ``tools/heave_model.py`` fits the model
    the observer needs) leaves the heaviness observer without a model and the flooding detector
    and sinking backstop off.
    """
    if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
        raise ParameterError(f"rate_hz must be a positive number, got {rate_hz}")
    P = PARAMS.new()
    p = P[0]
    dt = 1.0 / rate_hz
    p["dt_s"] = dt
    p["eps_enabled"] = eps_enabled
    validate.load_params(p["validator"])
    f = data_dir / f"nav_{vehicle}.toml"
    fill(nav.PARAMS, p["nav"], {k: v for k, v in _load(f).items() if k != "source"}, str(f))
    autopilot.load_params(p["autopilot"], vehicle, dt,
                          path=data_dir / f"autopilot_{vehicle}.toml")
    f = data_dir / f"casualty_{vehicle}.toml"
    raw = _load(f)
    known = {"source", "failsafe", "stern_jam", "sail_jam", "rudder_jam", "blind_jam",
             "heave_observer", "flood_detector", "sinking_backstop", "recovery"}
    if set(raw) - known:
        raise ParameterError(f"{f}: unknown keys {sorted(set(raw) - known)}")
    fill(Record("failsafe", (PARAMS.field("safe_rpm"), PARAMS.field("log_hold_s"))), p,
         _table(raw, "failsafe", str(f)),
         str(f), "failsafe.")
    for name in ("stern_jam", "sail_jam", "rudder_jam"):
        fill(detectors.JAM_PARAMS, p[name], _table(raw, name, str(f)), str(f), name + ".")
    fill(detectors.BLIND_PARAMS, p["blind_jam"], _table(raw, "blind_jam", str(f)), str(f),
         "blind_jam.")
    fill(detectors.FLOOD_PARAMS, p["flood"], _table(raw, "flood_detector", str(f)), str(f),
         "flood_detector.")
    fill(detectors.SINK_PARAMS, p["sinking"], _table(raw, "sinking_backstop", str(f)), str(f),
         "sinking_backstop.")
    hv = _table(raw, "heave_observer", str(f))
    keys = ("bandwidth_radps", "w_step_mps", "innovation_max_mps", "innovation_filter_s",
            "coast_s", "step_refine_s", "resume_max_mps", "resume_settle_s",
            "resume_gap_max_s", "step_gap_max_s", "bias_follow_s")
    guards = ("tilt_min_cos", "plane_max_rad")
    if set(hv) != {*keys, *guards}:
        raise ParameterError(f"{f}: [heave_observer] needs exactly {', '.join(keys + guards)}")
    fill(Record("heave_guards", tuple(heave.PARAMS.field(k) for k in guards)), p["heave"],
         {k: hv[k] for k in guards}, str(f), "heave_observer.")
    if flood_detection:
        heave.load_params(p["heave"], vehicle, *(float(hv[k]) for k in keys),
                          path=data_dir / f"heave_model_{vehicle}.json")
    else:
        p["heave"]["bandwidth_radps"] = float(hv["bandwidth_radps"])
        p["flood"]["persist_s"] = p["sinking"]["persist_s"] = math.inf
    rec = _table(raw, "recovery", str(f))
    kinds = (("jam_dive", recovery.CRASH_PARAMS), ("jam_rise", recovery.CRASH_PARAMS),
             ("flooding", recovery.RISE_PARAMS), ("surface_jam", recovery.SLOW_PARAMS),
             ("depth_hold", recovery.DEPTH_HOLD_PARAMS))
    subs = {k: rec.pop(k, None) for k, _ in kinds}
    fill(recovery.PARAMS, p["recovery"], rec, str(f), "recovery.", skip=tuple(subs))
    for k, rtype in kinds:
        if not isinstance(subs[k], dict):
            raise ParameterError(f"{f}: missing table [recovery.{k}]")
        fill(rtype, p["recovery"][k], {a: b for a, b in subs[k].items() if a != "source"},
             str(f), f"recovery.{k}.")
    if eps_enabled:
        soe = eps_data.load_params(p["eps"], vehicle, dt, soe_path=soe_path, **eps_options)
        if soe_info is not None:
            soe_info.update(soe)
    return P


def _load(f: Path) -> dict:
    try:
        return tomllib.loads(f.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ParameterError(f"{f}: {e}") from e


class Firmware:
    """Autopilot + EPS + casualty logic for one vehicle, ticking at ``rate_hz``.

    ``state`` and ``params`` are the records the compiled tick works on; after each tick
    ``cmd`` (signals.COMMAND layout), ``mode``, ``casualty``, ``failsafe`` and the EPS status
    (``eps_status``) hold its outputs. ``eps=True`` builds the EPS or raises.
    """

    def __init__(self, vehicle: str = "suboff70", rate_hz: float = 20.0, eps: bool = True,
                 **eps_options):
        self.vehicle = vehicle
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz
        self.eps_enabled = bool(eps)
        self.soe: dict = {}
        self.params = load_params(vehicle, rate_hz, eps_enabled=bool(eps), soe_info=self.soe,
                                  **eps_options)
        self.flood_detection = bool(eps_options.get("flood_detection", True))
        self.state = STATE.new()
        self.s = self.state[0]
        self.p = self.params[0]
        self.cmd = self.s["cmd"]
        self.orders = self.s["orders"]
        self.internal_exceptions = 0
        if self.eps_enabled:       # the status names its table from the start (as measure does)
            st, pe = self.s["eps"]["status"], self.p["eps"]
            for name in eps_data.SOE_PROVENANCE:
                st[name] = pe[name]
        self._warm_up()

    @property
    def soe_table_id(self) -> int:
        """The wire id of the SOE table the EPS limits to (the EPS status's ``soe_table_id``:
        the first 4 bytes of the table file's sha256, big-endian); 0 with the EPS off."""
        return int(self.soe["table_id"]) if self.eps_enabled else 0

    @property
    def eps_note(self) -> str:
        """What protects the boat, for status messages and logs: the SOE table the EPS limits
        to (boundary, file, its wire id as 8 hex digits, provenance), or that no EPS runs."""
        if not self.eps_enabled:
            return "EPS off"
        return (f"EPS on: {self.soe['boundary']} boundary of {Path(self.soe['path']).name} "
                f"(table id {self.soe_table_id:08x}); {self.soe['provenance'].summary()}")

    def _warm_up(self) -> None:
        """Compile (or load from the cache) on a scratch copy, so the first tick is fast."""
        scratch = self.state.copy()
        tick(scratch, self.params, SENSOR.new(0.0).view(np.float64), 0.0, 0.0)

    # ---- outside the tick ---------------------------------------------------------------
    def set_orders(self, depth_m: float = math.nan, speed_kn: float = math.nan,
                   heading_deg: float = math.nan, pitch_deg: float = math.nan) -> None:
        """Operator orders in operator units; NaN leaves an axis as it was. A pitch order
        replaces the depth loop until a depth order is given again."""
        o = self.orders
        if math.isfinite(depth_m):
            o[ORD.depth_m] = depth_m
            o[ORD.pitch_rad] = math.nan
        if math.isfinite(speed_kn):
            o[ORD.speed_mps] = speed_kn * KNOT_MPS
        if math.isfinite(heading_deg):
            o[ORD.heading_rad] = math.radians(heading_deg)
        if math.isfinite(pitch_deg):
            o[ORD.pitch_rad] = math.radians(pitch_deg)

    def request_override(self, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
        """An operator's EPS override request (outside the tick): (MAV_RESULT, log text)."""
        if not self.eps_enabled:
            return int(MavResult.UNSUPPORTED), "EPS override: no EPS running (unsupported)"
        return eps.override_request(self.s["eps"], self.p["eps"], kind, now_s, authenticated)

    def acknowledge(self, now_s: float) -> tuple[bool, str]:
        """The operator's acknowledgement of a ended recovery: control returns to the autopilot
        (orders: hold the present depth, speed and heading; a jammed surface stays out)."""
        s = self.s
        if int(s["mode"]) != MODE_HOLD:
            return False, f"acknowledge: nothing to acknowledge (mode {self.mode_name})"
        held = s["validator"]["held"]
        o = self.orders
        z = float(held[SNS.depth_m] - s["nav"]["depth_offset_m"])
        o[ORD.depth_m] = z
        o[ORD.speed_mps] = held[SNS.speed_mps]
        o[ORD.heading_rad] = held[SNS.yaw_rad]
        o[ORD.pitch_rad] = math.nan
        s["mode"] = MODE_NORMAL
        s["acks"] += 1
        if int(s["casualty"]) == CASUALTY_FLOODING:
            detectors.flood_rearm(s["flood"], s["sinking"])
        s["started"] = False                  # bumpless restart of the loops from the state
        return True, (f"acknowledged {Casualty(int(s['casualty'])).name} recovery at "
                      f"t={now_s:.2f}s: autopilot holding {z:.1f} m")

    # ---- the tick -------------------------------------------------------------------------
    def tick(self, now_s: float, sensor: np.ndarray, frame_time_s: float) -> None:
        """One control period on the sensor vector (signals.SENSOR layout). Never raises."""
        try:
            tick(self.state, self.params, sensor, frame_time_s, now_s)
        except Exception:  # noqa: BLE001 - a wrong input type must not stop the loop
            self.internal_exceptions += 1
            self.s["internal_errors"] += 1
            self.cmd[:] = 0.0
            self.cmd[CMD.rpm_cmd] = self.p["safe_rpm"]

    # ---- outputs ----------------------------------------------------------------------------
    @property
    def mode(self) -> int:
        return int(self.s["mode"])

    @property
    def mode_name(self) -> str:
        return Mode(self.mode).name

    @property
    def casualty(self) -> int:
        return int(self.s["casualty"])

    @property
    def failsafe(self) -> int:
        return int(self.s["failsafe"])

    @property
    def ticks(self) -> int:
        return int(self.s["ticks"])

    @property
    def eps_status(self):
        """The EPS status record view (signals.EPS_STATUS fields), or None with the EPS off."""
        return self.s["eps"]["status"] if self.eps_enabled else None

    def counters(self) -> dict:
        """Counters for reports (allocates; not for the tick)."""
        s = self.s
        hv = s["heave"]
        return {"ticks": int(s["ticks"]), "failsafe_ticks": int(s["failsafe_ticks"]),
                "failsafe_entries": int(s["failsafe_entries"]),
                "internal_errors": int(s["internal_errors"]),
                "casualty": Casualty(int(s["casualty"])).name,
                "detected_at_s": _f(s["detected_s"]),
                "recovery_ended_at_s": _f(s["recovery"]["ended_s"]),
                "acknowledgements": int(s["acks"]),
                "surfaces_in_use": {"stern_plane": bool(s["stern_ok"]),
                                    "sail_plane": bool(s["sail_ok"]),
                                    "rudder": bool(s["rudder_ok"])},
                "heaviness_t": float(hv["heaviness_t"]),
                "heaviness_rate_tps": float(hv["heaviness_rate_tps"]),
                "heaviness_rejected": int(hv["rejected"]),
                "heave_sensor_steps": int(hv["w_steps"]),
                "nav_skipped": int(s["nav"]["skipped"]),
                "gyro_steps": int(s["nav"]["gyro_steps"]),
                "sensor_steps": {k: int(s["nav"][f"{k}_steps"])
                                 for k in ("attitude", "depth", "dvl", "v")},
                "eps_override": (override.counters(s["eps"]["override"]) if self.eps_enabled
                                 else None),
                "validator": validate.counts(s["validator"])}


def _f(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None
