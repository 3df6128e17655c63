"""Casualty detectors: small units with ``update()``, a ``detected`` flag and their own parameters.

* :func:`jam_update` — one per control surface: the surface's position feedback against a model of
  its servo (first-order lag with rate and position limits, as the plant's servos). Feedback that
  departs from the model by more than ``threshold_rad`` for ``persist_s``, or by more than
  ``fast_threshold_rad`` for ``fast_persist_s`` (a runaway is seen sooner the further it goes;
  this timer runs on through ticks without a current feedback, so a runaway under way when the
  feedback is lost is found in the gap if the gap outlasts the timer's rest; a gap longer than
  ``step_gap_max_s`` that ends sooner restarts the model and the timer),
  while held beyond ``min_angle_rad``, is a jam: a casualty (``detected``) — sooner, after
  ``lead_persist_s`` without a break, when the feedback lies beyond the model, away from zero
  (the surface deflected more than commanded, which a servo that follows its model — the
  vehicle's servo — never is, and the side that drives the boat harder than its loops
  expect): a runaway in the direction the command is already going leads its model only until
  the command catches up with the jammed angle; so is the fast
  disagreement anywhere but between the model and zero (a runaway from one side to the other is
  found as it passes the middle, not once it is 10° beyond); and so is, beyond ``min_angle_rad``, a
  surface whose feedback has not moved (within ``settle_band_rad``) while its model moved
  ``freeze_travel_rad``: a jam near the command, whose disagreement hovers at the threshold (the
  disagreement timer is leaky for the same reason: it counts down, not to zero). Once the feedback
  has stopped moving (within ``settle_band_rad`` for ``settle_s``) the jam is ``settled`` and its
  ``direction`` (+1 dive / −1 rise) is the sign of the angle it stopped at: a runaway may pass the
  middle on its way to the other side. A surface at zero against its command is what the plant does
  with stale commands (actuator frames lost), not a jam: it stays between the model and zero, inside
  ``min_angle_rad``.
* :func:`jam_blind_update` — a stern or sail plane whose own feedback is out (a dropout, or a
  stuck value the validator no longer takes): the jam is seen through the boat's response. The
  heaviness observer carries the blind plane at its servo model, so a plane that ran away puts
  c·u²·(δ − δ_model) into the unexplained heave force (c the heave model's plane
  coefficient). The change of ΔŴ since the feedback went blind, beyond ``heaviness_t`` for
  ``persist_s``, with the plane it implies no further than ``min_angle_rad`` past its stops, is
  a jam when it lightens the boat (no hole does) with the implied plane beyond
  ``min_angle_rad``, or when it grows faster than any hole floods (the flood rule's
  ``rate_max_tps_per_sqrt_m``) with the implied plane beyond ``name_angle_rad``; its direction
  is the implied angle's sign.
* :func:`flood_update` — the heaviness observer (:mod:`subeps.firmware_py.heave`) reads more
  than ``heaviness_t`` and growing by more than ``rate_tps`` for ``persist_s``, deeper than
  ``min_depth_m``, once the observer has settled. A disagreeing control surface suspends it
  (``suspended``): a jam's dive or climb is not flooding, and the jam detector answers first.
  A surface disagrees for this rule once its disagreement has built up (:func:`jam_disagrees`):
  a plane-feedback bias sitting at the jam threshold flickers across it with the noise, and
  each flicker suspended the rule afresh, for as long as the bias lasted; and only until it has
  lasted ``disagree_max_s`` without a jam being found.
* :func:`sinking_update` — the backstop: sinking faster than ``sink_rate_mps`` more than
  ``depth_error_m`` below the reference with the bow at or above ``min_pitch_rad`` although the
  depth loop asks for full bow-up, for ``persist_s`` (not under a pitch order, not in the grace
  period after a restart). The bow condition tells a heavy boat from one still carried down by
  a bow-down pull-out: that one sinks because it points down, a heavy one sinks level.
"""

from __future__ import annotations

import math

from subeps.firmware_py.arith import clip
from subeps.firmware_py.record import F, Record, kernel

JAM_PARAMS = Record("jam_detector_params", (
    F("servo_tau_s", "s", "servo lag of the surface", lo=1e-3),
    F("servo_rate_radps", "rad/s", "servo rate limit", lo=1e-4),
    F("servo_max_rad", "rad", "servo position limit", lo=0.0),
    F("threshold_rad", "rad", "feedback − model beyond which the surface disagrees", lo=0.0),
    F("persist_s", "s", "disagreement lasting this long is a jam", lo=0.0),
    F("lead_persist_s", "s", "... or this long without a break with the feedback beyond the "
      "model, away from zero: the surface deflected more than commanded, which a servo that "
      "follows its model never is", lo=0.0),
    F("fast_threshold_rad", "rad", "a larger disagreement ...", lo=0.0),
    F("fast_persist_s", "s", "... lasting this long is a jam too", lo=0.0),
    F("min_angle_rad", "rad", "a jam held beyond this angle is a casualty", lo=0.0),
    F("settle_band_rad", "rad", "a jammed surface staying within this band ...", lo=0.0),
    F("settle_s", "s", "... for this long has stopped: its direction is named (the sign of "
      "the angle, beyond name_angle_rad)", lo=0.0),
    F("name_angle_rad", "rad", "a found jam stopped beyond this angle (less the feedback's "
      "offset) is named by its sign: above the feedback biases, so that a working plane "
      "stopped at zero is not named by its bias", lo=0.0),
    F("freeze_travel_rad", "rad", "the model moving this far while the feedback stays within "
      "settle_band_rad is a jam", lo=0.0),
    F("step_rad", "rad", "the disagreement changing by more between fresh feedback samples is "
      "a feedback step (a bias setting in or ending): carried into the feedback's offset",
      lo=0.0),
    F("step_gap_max_s", "s", "... compared across a gap in the feedback of up to this long (a "
      "sample the validator held back); after a longer one the model restarts", lo=0.0),
))

JAM_STATE = Record("jam_detector_state", (
    F("model_rad", "rad", "servo model position"),
    F("timer_s", "s", "time the feedback has disagreed"),
    F("fast_timer_s", "s", "time it has disagreed by more than the fast threshold (running on "
      "through blind ticks: the feedback lost in a runaway does not undo it)"),
    F("fast_outward", "", "at the last fresh sample the fast disagreement was held beyond "
      "min_angle_rad or not between the model and zero", "?"),
    F("lead_timer_s", "s", "time the feedback has disagreed beyond the model, away from zero, "
      "without a break (fresh samples only)"),
    F("disagree", "", "feedback and model disagree this tick", "?"),
    F("detected", "", "jammed beyond min_angle_rad: a casualty", "?"),
    F("settled", "", "the jammed surface has stopped: its direction is known", "?"),
    F("anchor_rad", "rad", "where the jammed surface was when it last moved", init=math.nan),
    F("still_s", "s", "time the jammed surface has not moved"),
    F("direction", "", "+1 jammed to dive, −1 to rise", "i8"),
    F("angle_rad", "rad", "feedback (less its offset) where the found jam stopped, once named"),
    F("answered", "", "its recovery has been started (not started again)", "?"),
    F("freeze_anchor_rad", "rad", "feedback when it last moved (the frozen rule)",
      init=math.nan),
    F("freeze_model_rad", "rad", "the model then"),
    F("blind", "", "the last tick had no current feedback", "?"),
    F("blind_s", "s", "how long the feedback has not been current"),
    F("offset_rad", "rad", "feedback steps carried over: the surface is the feedback less it"),
    F("err_last_rad", "rad", "feedback less offset less model at the last fresh sample (NaN: "
      "none)", init=math.nan),
    F("steps", "", "feedback steps carried into the offset", "i8"),
    F("blind_ref_t", "t", "the heaviness estimate when the feedback went blind and the "
      "response rule began to judge (NaN: it does not)", init=math.nan),
    F("blind_timer_s", "s", "time the response rule has held"),
    F("blind_angle_rad", "rad", "the plane angle the heaviness change implies (response rule)"),
    F("blind_found", "", "found by the response rule, its feedback out", "?"),
))

BLIND_PARAMS = Record("blind_jam_params", (
    F("heaviness_t", "t", "the heaviness estimate changed by more than this since the plane's "
      "feedback went blind ...", lo=0.0),
    F("persist_s", "s", "... for this long, the plane it implies beyond min_angle_rad, is a jam "
      "(lighter: no hole lightens; heavier: only faster than any hole floods)", lo=0.0),
))

FLOOD_PARAMS = Record("flood_detector_params", (
    F("heaviness_t", "t", "heavier than this ...", lo=0.0),
    F("rate_tps", "t/s", "... and growing faster than this ...", lo=0.0),
    F("persist_s", "s", "... for this long is flooding", lo=0.0),
    F("settle_s", "s", "not judged this long after the observer (re)starts", lo=0.0),
    F("min_depth_m", "m", "not judged shallower (surface effects)", lo=0.0),
    F("suspend_s", "s", "not judged this long after a control surface disagreed", lo=0.0),
    F("disagree_min_s", "s", "a surface disagrees for the flood rule once its jam detector's "
      "leaky timer holds this long (a feedback bias at the threshold flickers across it)",
      lo=0.0),
    F("disagree_max_s", "s", "... and until it has held this long: a disagreement lasting "
      "longer without a jam found is no jam casualty (held inside min_angle_rad, or a feedback "
      "offset), and the rule judges again", lo=0.0),
    F("rate_max_tps_per_sqrt_m", "t/(s·√m)", "the heaviness growing faster than this times "
      "√depth is no flood (more than any hole of the SOE spec lets in): the rule is suspended as "
      "for a disagreeing surface", lo=0.0),
))

FLOOD_STATE = Record("flood_detector_state", (
    F("timer_s", "s", "time the heaviness rule has held"),
    F("since_disagree_s", "s", "time since a control surface last disagreed", init=1e9),
    F("suspended", "", "suspended by a disagreeing surface or a growth no hole could make",
      "?"),
    F("detected", "", "flooding", "?"),
    F("answered", "", "its recovery has been started (not started again)", "?"),
))

SINK_PARAMS = Record("sinking_backstop_params", (
    F("sink_rate_mps", "m/s", "sinking faster than this ...", lo=0.0),
    F("depth_error_m", "m", "... this far below the depth reference ...", lo=0.0),
    F("full_rise_share", "1", "... with the planes or the pitch command at this share of "
      "full rise ...", lo=0.0, hi=1.0),
    F("min_pitch_rad", "rad", "... with the bow at or above this angle ...", lo=-1.6, hi=1.6),
    F("persist_s", "s", "... for this long is flooding", lo=0.0),
    F("grace_s", "s", "not judged this long after the control loop (re)starts", lo=0.0),
))

SINK_STATE = Record("sinking_backstop_state", (
    F("timer_s", "s", "time the rule has held"),
    F("detected", "", "flooding (backstop)", "?"),
    F("answered", "", "its recovery has been started (not started again)", "?"),
))


@kernel
def flood_rearm(f, k) -> None:
    """After the operator has acknowledged a flooding recovery: the flood detector and the
    backstop judge afresh (a new detection needs new growth of the heaviness)."""
    f.detected = f.answered = False
    f.timer_s = 0.0
    k.detected = k.answered = False
    k.timer_s = 0.0


@kernel
def jam_reset(s, feedback_rad: float) -> None:
    """Restart the servo model where the surface is (the feedback less its offset, which a
    sensor's bias outlasts)."""
    fb = feedback_rad - s.offset_rad
    s.model_rad = fb if abs(fb) < 10.0 else 0.0
    s.err_last_rad = math.nan
    s.timer_s = 0.0
    s.fast_timer_s = 0.0
    s.fast_outward = False
    s.lead_timer_s = 0.0
    s.disagree = False
    s.freeze_anchor_rad = math.nan


@kernel
def jam_update(s, p, dt: float, cmd_rad: float, feedback_rad: float, feedback_ok: bool) -> bool:
    """Advance the servo model on the command and compare the feedback (less the offset its
    steps have left, ``offset_rad``); returns ``detected``.

    ``feedback_ok``: the feedback is a measurement of this tick (not a held value). Without it
    nothing is compared, and the model restarts from the first feedback after the gap: in a
    link loss the commands of the gap may never have reached the servo (the plant holds the
    last one it got), so a model that followed them is no reference."""
    if feedback_ok and s.blind and s.blind_s > p.step_gap_max_s:
        jam_reset(s, feedback_rad)
    if feedback_ok:
        s.blind_ref_t = math.nan
        s.blind_timer_s = 0.0
    s.blind = not feedback_ok
    s.blind_s = 0.0 if feedback_ok else s.blind_s + dt
    target = clip(cmd_rad, -p.servo_max_rad, p.servo_max_rad)
    rate = (target - s.model_rad) / p.servo_tau_s
    rate = clip(rate, -p.servo_rate_radps, p.servo_rate_radps)
    if rate == rate:
        s.model_rad += rate * dt
    if feedback_ok:
        # a feedback bias is a step no servo makes (it moves at most 0.35° a tick with its
        # model): carried into the offset, so that the threshold need not sit above the
        # biases (at 3°, jams held near the command were found 5-12 s late: seeds 27-28)
        e = feedback_rad - s.offset_rad - s.model_rad
        if abs(e - s.err_last_rad) > p.step_rad:
            s.offset_rad += e - s.err_last_rad
            s.steps += 1
            e = s.err_last_rad
        s.err_last_rad = e
        feedback_rad -= s.offset_rad
    err = abs(feedback_rad - s.model_rad) if feedback_ok else 0.0
    s.disagree = err > p.threshold_rad
    s.timer_s = s.timer_s + dt if s.disagree else max(s.timer_s - dt, 0.0)   # leaky: a
    if feedback_ok and not abs(feedback_rad - s.freeze_anchor_rad) <= p.settle_band_rad:
        s.freeze_anchor_rad = feedback_rad          # disagreement hovering at the threshold
        s.freeze_model_rad = s.model_rad            # still adds up
    frozen = (feedback_ok
              and abs(s.model_rad - s.freeze_model_rad) >= p.freeze_travel_rad)
    centring = feedback_rad * s.model_rad >= 0.0 and abs(feedback_rad) < abs(s.model_rad)
    held_out = abs(feedback_rad) > p.min_angle_rad
    if feedback_ok:
        s.fast_timer_s = s.fast_timer_s + dt if err > p.fast_threshold_rad else 0.0
        s.fast_outward = held_out or not centring
    elif s.fast_timer_s > 0.0:
        # a runaway under way when the feedback is lost: a blind tick is no evidence against
        # it (a jam to dive ran 8° past its model at 7°/s when its feedback dropped out, and
        # was found 5 s late, once the feedback was back: seed 36 run 4557)
        s.fast_timer_s += dt
    # beyond the model, away from zero, without a break: a runaway ahead of its command stays
    # there (seed 36 run 4356: 1.4 s), a bias just under the threshold flickers across it
    s.lead_timer_s = (s.lead_timer_s + dt if feedback_ok and s.disagree and not centring
                      else 0.0)
    if not s.detected and (((s.timer_s >= p.persist_s or s.lead_timer_s >= p.lead_persist_s
                             or frozen) and held_out)
                           or (s.fast_timer_s >= p.fast_persist_s and s.fast_outward)):
        s.detected = True
    if s.detected and not s.settled and feedback_ok:
        if not abs(feedback_rad - s.anchor_rad) <= p.settle_band_rad:
            s.anchor_rad = feedback_rad
            s.still_s = 0.0
        else:
            s.still_s += dt
        # named by the sign of where it stopped, beyond name_angle_rad: at min_angle_rad a
        # jam to rise at 10.3° whose feedback bias ended in the runaway read 9.6° less its
        # offset, was never named, and its recovery kept the sail planes at zero (the common
        # part) until the boat broached (seed 45 run 2928)
        if s.still_s >= p.settle_s and abs(feedback_rad) > p.name_angle_rad:
            _name(s, feedback_rad)
    return s.detected


@kernel
def _name(s, angle_rad: float) -> None:
    """The found jam stopped at ``angle_rad``: its direction is the angle's sign."""
    s.settled = True
    s.angle_rad = angle_rad
    s.direction = 1 if angle_rad > 0.0 else -1


@kernel
def jam_blind_update(s, p, bp, dt: float, heaviness_t: float, tonnes_per_rad: float,
                     too_fast: bool, judged: bool) -> bool:
    """The response rule for a plane whose feedback is out (after :func:`jam_update` and the
    heaviness observer this tick); returns ``detected``.

    ``tonnes_per_rad``: the heaviness a plane deflected 1 rad beyond its model reads as now
    (c·u²·(m − Z_ẇ)/g); ``too_fast``: ΔŴ grows faster than any hole floods at this depth;
    ``judged``: the observer is settled and measuring, no other plane is blind, no casualty is
    answered (otherwise the reference is taken afresh once it is)."""
    if not (s.blind and judged) or s.detected or not abs(tonnes_per_rad) > 0.0:
        s.blind_ref_t = math.nan
        s.blind_timer_s = 0.0
        return s.detected
    if s.blind_ref_t != s.blind_ref_t:
        s.blind_ref_t = heaviness_t
    dw = heaviness_t - s.blind_ref_t
    est = s.model_rad + dw / tonnes_per_rad
    s.blind_angle_rad = est
    # a stern plane jammed 17.7° to dive with its feedback stuck, read 10 t lighter and was found
    # only once the feedback was back, 5.85 s late (seed 52 run 7730); a sail plane jammed to
    # rise behind a dropout, 6.0 s (seed 51 run 8672)
    plane = abs(est) <= p.servo_max_rad + p.min_angle_rad      # a plane could be there
    lighter = dw < -bp.heaviness_t and abs(est) > p.min_angle_rad
    # heavier is what a flood does too: only faster than any hole (seed 34 run 70: a stern jam
    # to rise behind a dropout read 2.5 t/s at 34 m, 4.55 s late)
    heavier = dw > bp.heaviness_t and too_fast and abs(est) > p.name_angle_rad
    s.blind_timer_s = s.blind_timer_s + dt if plane and (lighter or heavier) else 0.0
    if s.blind_timer_s >= bp.persist_s:
        s.detected = True
        s.blind_found = True
        if abs(est) > p.name_angle_rad:
            _name(s, est)
    return s.detected


@kernel
def jam_disagrees(s, min_s: float, max_s: float) -> bool:
    """The surface disagrees with its servo model for the flood rule: the leaky disagreement
    timer holds ``min_s`` but not yet ``max_s``, or the fast threshold has been crossed for less
    than ``max_s``, or the jam is detected. A disagreement that has lasted ``max_s`` without a
    detection is held inside ``min_angle_rad`` (beyond it a jam is found after ``persist_s``)
    or is a feedback offset the model's restart after a gap took in: no jam casualty is
    coming."""
    return (s.detected or 0.0 < s.fast_timer_s < max_s
            or (s.disagree and min_s <= s.timer_s < max_s))


@kernel
def flood_too_fast(p, rate_tps: float, depth_m: float) -> bool:
    """The heaviness grows faster than any hole of the SOE spec floods at ``depth_m``."""
    return rate_tps > p.rate_max_tps_per_sqrt_m * math.sqrt(max(depth_m, 0.0))


@kernel
def flood_update(s, p, dt: float, heaviness_t: float, rate_tps: float, observer_age_s: float,
                 depth_m: float, surface_disagrees: bool, settling: bool = False) -> bool:
    """The heaviness rule; returns ``detected``. ``surface_disagrees``, or a heaviness growing
    faster than any hole of the SOE spec floods at this depth, suspends it for ``suspend_s``
    after; ``settling`` (the observer just resumed warm) holds it, its timer paused, while it
    lasts."""
    # the orifice law: inflow ∝ √depth. A stern plane that jammed to rise while its feedback
    # was out pushed down as the observer's servo model did not: 19 t at 2.5 t/s at 34 m, where
    # the SOE's hole brings 0.8 t/s, and the flood recovery blew the boat to a broach
    # (seed 34 run 70)
    too_fast = flood_too_fast(p, rate_tps, depth_m)
    s.since_disagree_s = (0.0 if surface_disagrees or too_fast
                          else s.since_disagree_s + dt)
    s.suspended = s.since_disagree_s < p.suspend_s
    heavy = (heaviness_t > p.heaviness_t and rate_tps > p.rate_tps
             and depth_m > p.min_depth_m and observer_age_s > p.settle_s
             and not s.suspended)
    if not settling:
        s.timer_s = s.timer_s + dt if heavy else 0.0
    if s.timer_s >= p.persist_s:
        s.detected = True
    return s.detected


@kernel
def sinking_update(s, p, dt: float, depth_rate_mps: float, depth_m: float, depth_ref_m: float,
                   pitch_rad: float, full_rise: bool, depth_loop_flies: bool,
                   since_start_s: float) -> bool:
    """The backstop rule; returns ``detected``."""
    sinking = (depth_rate_mps > p.sink_rate_mps and full_rise and depth_loop_flies
               and pitch_rad >= p.min_pitch_rad
               and depth_m > depth_ref_m + p.depth_error_m and since_start_s > p.grace_s)
    s.timer_s = s.timer_s + dt if sinking else 0.0
    if s.timer_s >= p.persist_s:
        s.detected = True
    return s.detected
