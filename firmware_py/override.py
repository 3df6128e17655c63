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

A casualty recovery overrides the limits anyway; the override never touches it.
:meth:`tick` runs inside the firmware tick (scalar compares, no allocation); :meth:`request`
runs outside it, where orders are taken.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

OFF, ARMED, ENGAGED = 0, 1, 2
STATE_NAMES = ("off", "armed", "engaged")

# Operator requests (values of the ICD's SUBEPS_EPS_OVERRIDE).
REQ_UNCHANGED, REQ_ENGAGE, REQ_RELEASE = 0, 1, 2

# Results (MAV_RESULT codes, sent back in the CommandAck).
ACCEPTED, TEMPORARILY_REJECTED, DENIED, IN_PROGRESS = 0, 1, 2, 5


@dataclass(frozen=True)
class OverrideConfig:
    """Timing of the procedure [s] (``override_*`` keys of ``eps_<vehicle>.toml``)."""

    confirm_min_s: float
    confirm_window_s: float
    duration_s: float

    def __post_init__(self):
        if not 0.0 <= self.confirm_min_s < self.confirm_window_s or not self.duration_s > 0:
            raise ValueError("override: need 0 ≤ confirm_min_s < confirm_window_s and "
                             "duration_s > 0")


class OverrideProcedure:
    """State machine OFF → ARMED → ENGAGED (see the module docstring)."""

    def __init__(self, cfg: OverrideConfig):
        self.cfg = cfg
        self.state = OFF
        self.armed_at = math.nan
        self.until = math.nan
        self.requests = 0
        self.denied = 0
        self.engagements = 0
        self.renewals = 0
        self.releases = 0
        self.expiries = 0
        self.lapsed = 0

    @property
    def engaged(self) -> bool:
        return self.state == ENGAGED

    def request(self, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
        """Handle one operator request; returns (MAV_RESULT, event text for the log)."""
        self.requests += 1
        if kind == REQ_UNCHANGED:
            return ACCEPTED, ""
        if kind not in (REQ_ENGAGE, REQ_RELEASE) or not math.isfinite(now_s):
            self.denied += 1
            return DENIED, f"EPS override request {kind!r} unknown: denied"
        if not authenticated:
            self.denied += 1
            return DENIED, "EPS override denied: the request was not on the signed operator link"
        self.tick(now_s)
        c = self.cfg
        if kind == REQ_RELEASE:
            was = self.state
            self.state, self.armed_at, self.until = OFF, math.nan, math.nan
            if was == OFF:
                return ACCEPTED, "EPS override release: was not engaged"
            self.releases += 1
            return ACCEPTED, f"EPS override released ({STATE_NAMES[was]}): EPS limits restored"
        if self.state == ENGAGED:
            self.until = now_s + c.duration_s
            self.renewals += 1
            return ACCEPTED, f"EPS override renewed until t={self.until:.1f}s"
        if self.state == ARMED:
            age = now_s - self.armed_at
            if age < c.confirm_min_s:
                return TEMPORARILY_REJECTED, (f"EPS override confirm too soon ({age:.1f} s < "
                                              f"{c.confirm_min_s:g} s): still armed")
            self.state, self.until = ENGAGED, now_s + c.duration_s
            self.engagements += 1
            return ACCEPTED, (f"EPS override ENGAGED until t={self.until:.1f}s: only hard "
                              "limits hold")
        self.state, self.armed_at = ARMED, now_s
        return IN_PROGRESS, (f"EPS override armed: confirm with ENGAGE within "
                             f"{c.confirm_min_s:g}-{c.confirm_window_s:g} s")

    def tick(self, now_s: float) -> None:
        """Expire an engaged override or a lapsed arm (inside the firmware tick)."""
        if self.state == ENGAGED and not now_s < self.until:
            self.state, self.until = OFF, math.nan
            self.expiries += 1
        elif self.state == ARMED and not now_s - self.armed_at <= self.cfg.confirm_window_s:
            self.state, self.armed_at = OFF, math.nan
            self.lapsed += 1

    def counters(self) -> dict:
        return {"state": STATE_NAMES[self.state], "requests": self.requests,
                "denied": self.denied, "engagements": self.engagements,
                "renewals": self.renewals, "releases": self.releases,
                "expiries": self.expiries, "lapsed": self.lapsed}
