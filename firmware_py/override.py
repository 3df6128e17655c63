"""The operator's EPS override: a deliberate, authenticated, timed and logged procedure.

The EPS's SOE-derived command limits (deep and shallow boundary with margins, speed limit at
depth, ±20° operational pitch) are *soft*: the commanding officer may need to go beyond them,
e.g. deeper than the envelope to evade a threat, and takes responsibility for it. The *hard*
limits (depth orders to the test depth less the loop's overshoot, ±30° emergency pitch, the speed
range) hold always, and a pitch order is guarded against the depth limit in force. The procedure
(README "EPS override procedure"):

1. ENGAGE on the **signed** operator link (MAVLink 2 signing; a request that is not
   authenticated is DENIED and counted);
2. the first ENGAGE only **arms** (result IN_PROGRESS); a second ENGAGE between
   ``confirm_min_s`` and ``confirm_window_s`` later **engages** the override (ACCEPTED): a
   single stray or replayed packet cannot switch the limits off;
3. the override lasts ``duration_s`` and then **expires** by itself (ENGAGE while engaged
   renews it); RELEASE ends it at once;
4. every request and transition is an event the firmware process logs (firmware_summary.json
   events, a STATUSTEXT to the operator, the CommandAck result) and counts here; while the
   override is engaged the EPS status carries the OVERRIDE bit.

A casualty recovery overrides the limits anyway; the override never touches it. The state is a
record (:data:`STATE`, states :class:`~signals.OverrideState`): :func:`tick` (expiry of an
engaged override or of an unused arm) is a kernel of the firmware tick; :func:`request` is
Python and runs outside the tick, where orders are taken, reading and writing the record.
"""

from __future__ import annotations

import math

from subeps.firmware_py.record import F, ParameterError, Record, kernel
from subeps.firmware_py.signals import (
    OVERRIDE_ARMED,
    OVERRIDE_ENGAGED,
    OVERRIDE_IDLE,
    EpsOverride,
    MavResult,
    OverrideState,
)

STATE_NAMES = tuple(s.name.lower() for s in OverrideState)
"""Names of the :class:`~signals.OverrideState` values in events, logs and counters."""

ACCEPTED, TEMPORARILY_REJECTED, DENIED, IN_PROGRESS = (
    int(r) for r in (MavResult.ACCEPTED, MavResult.TEMPORARILY_REJECTED, MavResult.DENIED,
                     MavResult.IN_PROGRESS))

PARAMS = Record("override_params", (
    F("confirm_min_s", "s", "a confirm sooner than this after the arm is not deliberate",
      lo=0.0),
    F("confirm_window_s", "s", "a confirm later than this after the arm arms afresh", lo=0.0),
    F("duration_s", "s", "the override expires this long after engaging or renewal",
      lo=1e-300),
), "Timing of the override procedure.")

STATE = Record("override_state", (
    F("state", "", "OverrideState", "i8", init=OVERRIDE_IDLE),
    F("armed_at", "s", "time of the arm", init=math.nan),
    F("until", "s", "expiry of the engaged override", init=math.nan),
    F("requests", "", "requests received", "i8"),
    F("denied", "", "requests denied (unsigned or unknown)", "i8"),
    F("engagements", "", "", "i8"),
    F("renewals", "", "", "i8"),
    F("releases", "", "", "i8"),
    F("expiries", "", "engaged overrides that ran out", "i8"),
    F("lapsed", "", "arms that were not confirmed in time", "i8"),
), "State and counters of the override procedure.")

COUNTERS = ("requests", "denied", "engagements", "renewals", "releases", "expiries", "lapsed")


@kernel
def tick(s, p, now_s: float) -> None:
    """Expire an engaged override or a lapsed arm (inside the firmware tick)."""
    if s.state == OVERRIDE_ENGAGED and not now_s < s.until:
        s.state = OVERRIDE_IDLE
        s.until = math.nan
        s.expiries += 1
    elif s.state == OVERRIDE_ARMED and not now_s - s.armed_at <= p.confirm_window_s:
        s.state = OVERRIDE_IDLE
        s.armed_at = math.nan
        s.lapsed += 1


def request(s, p, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
    """Handle one operator request (``kind`` an :class:`~signals.EpsOverride`) on the record
    views ``s``/``p``; returns (MAV_RESULT, event text for the log). Outside the tick."""
    s["requests"] += 1
    if kind == EpsOverride.UNCHANGED:
        return ACCEPTED, ""
    if kind not in (EpsOverride.ENGAGE, EpsOverride.RELEASE) or not math.isfinite(now_s):
        s["denied"] += 1
        return DENIED, f"EPS override request {kind!r} unknown: denied"
    if not authenticated:
        s["denied"] += 1
        return DENIED, "EPS override denied: the request was not on the signed operator link"
    _tick_on(s, p, now_s)
    state = int(s["state"])
    if kind == EpsOverride.RELEASE:
        s["state"], s["armed_at"], s["until"] = OVERRIDE_IDLE, math.nan, math.nan
        if state == OVERRIDE_IDLE:
            return ACCEPTED, "EPS override release: was not engaged"
        s["releases"] += 1
        return ACCEPTED, f"EPS override released ({STATE_NAMES[state]}): EPS limits restored"
    if state == OVERRIDE_ENGAGED:
        s["until"] = now_s + float(p["duration_s"])
        s["renewals"] += 1
        return ACCEPTED, f"EPS override renewed until t={float(s['until']):.1f}s"
    if state == OVERRIDE_ARMED:
        age = now_s - float(s["armed_at"])
        if age < float(p["confirm_min_s"]):
            return TEMPORARILY_REJECTED, (f"EPS override confirm too soon ({age:.1f} s < "
                                          f"{float(p['confirm_min_s']):g} s): still armed")
        s["state"], s["until"] = OVERRIDE_ENGAGED, now_s + float(p["duration_s"])
        s["engagements"] += 1
        return ACCEPTED, (f"EPS override ENGAGED until t={float(s['until']):.1f}s: only hard "
                          "limits hold")
    s["state"], s["armed_at"] = OVERRIDE_ARMED, now_s
    return IN_PROGRESS, (f"EPS override armed: confirm with ENGAGE within "
                         f"{float(p['confirm_min_s']):g}-{float(p['confirm_window_s']):g} s")


def counters(s) -> dict:
    """The state's name and the counters (reports; allocates)."""
    return {"state": STATE_NAMES[int(s["state"])], **{k: int(s[k]) for k in COUNTERS}}


def check(p, file: str = "override") -> None:
    """Refuse timings that make the procedure meaningless (naming ``file``)."""
    if not (0.0 <= p["confirm_min_s"] < p["confirm_window_s"]) or not p["duration_s"] > 0.0:
        raise ParameterError(f"{file}: override: need 0 ≤ confirm_min_s < confirm_window_s and "
                         "duration_s > 0")


def _tick_on(s, p, now_s: float) -> None:
    """:func:`tick` on record views held by Python (the view's fields are written in place)."""
    state = int(s["state"])
    if state == OVERRIDE_ENGAGED and not now_s < float(s["until"]):
        s["state"], s["until"] = OVERRIDE_IDLE, math.nan
        s["expiries"] += 1
    elif state == OVERRIDE_ARMED and not now_s - float(s["armed_at"]) <= float(
            p["confirm_window_s"]):
        s["state"], s["armed_at"] = OVERRIDE_IDLE, math.nan
        s["lapsed"] += 1
