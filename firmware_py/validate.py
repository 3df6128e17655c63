"""Sensor frame validation: reject implausible values, hold the last good ones, count every fault.

Each tick the firmware hands the latest sensor vector (``signals.SENSOR`` order), the frame's
own timestamp and the tick time. For a new frame each field is checked in turn:

* ``NONFINITE``    NaN or ±inf (a cleared validity bit reads NaN);
* ``OUT_OF_RANGE`` outside the field's physical range ``[min, max]``;
* ``JUMP``         changed from the last good value by more than ``noise + max_rate·Δt`` (Δt since
  that value; angles with a ``wrap`` period compared modulo it), so one corrupt frame is
  rejected while a genuine change is accepted once time has allowed for it;
* ``STUCK``        exactly the same value as the frame before, frame after frame, for longer
  than the field's ``stuck_s``: a live sensor's noise never repeats itself for long (a frozen
  converter, a stuck transmitter), so the value is not taken, and the field goes stale;

and the field's held value is updated only when it passes. Then, every tick:

* ``STALE``        per field: no good value for longer than the timeout;
* ``FRAME_STALE``  no frame with every *required* field good for longer than the timeout;
* ``TIME_REGRESSION`` the frame's timestamp went backwards (or is not finite): frame ignored;
* ``MALFORMED``    the vector has the wrong number of entries: ignored.

A repeated timestamp is an old frame, not a fault. Required fields (depth, attitude, rates,
log speed) make the status that starts the stale-sensor failsafe; an optional field (plane
feedback, shaft, ballast gauges, INS/DVL velocity) only marks itself, and its users fall back.
Limits are data (``sensor_limits.toml``, each with its source). Counts per field and reason,
and frame totals, are kept in the state record. Compiled; never raises, never allocates.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from subeps.firmware_py.record import F, ParameterError, Record, kernel
from subeps.firmware_py.signals import N_SENSOR, SENSOR

SENSOR_LIMITS_PATH = Path(__file__).with_name("sensor_limits.toml")

NONFINITE = 1
OUT_OF_RANGE = 2
JUMP = 4
STALE = 8
FRAME_STALE = 16
TIME_REGRESSION = 32
MALFORMED = 64
STUCK = 128
REASONS = ("nonfinite", "out_of_range", "jump", "stale", "stuck")
"""Columns of ``field_counts``."""
FRAME_COUNTS = ("frames", "valid_frames", "rejected_frames", "stale_events", "time_regressions",
                "malformed")
"""Entries of ``frame_counts``."""

PARAMS = Record("validator_params", (
    F("timeout_s", "s", "staleness timeout", lo=1e-3),
    F("lo", "", "lower plausible value per field", shape=(N_SENSOR,)),
    F("hi", "", "upper plausible value per field", shape=(N_SENSOR,)),
    F("max_rate", "/s", "fastest true change per field", shape=(N_SENSOR,)),
    F("noise", "", "noise band per field", shape=(N_SENSOR,)),
    F("wrap", "", "period of an angle field (0: none)", shape=(N_SENSOR,)),
    F("stuck_s", "s", "a value repeated exactly for longer than this is stuck (0: no check)",
      shape=(N_SENSOR,)),
    F("required", "", "a stale field is the stale-sensor failsafe (0/1)", "u1",
      shape=(N_SENSOR,)),
))

STATE = Record("validator_state", (
    F("held", "", "last good value per field (NaN before the first)", shape=(N_SENSOR,),
      init=math.nan),
    F("held_time", "s", "frame time of the held value", shape=(N_SENSOR,), init=-math.inf),
    F("good", "", "the field has had a good value (0/1)", "u1", shape=(N_SENSOR,)),
    F("last_raw", "", "the field's value in the previous frame", shape=(N_SENSOR,),
      init=math.nan),
    F("raw_since", "s", "frame time since which the value has not changed", shape=(N_SENSOR,),
      init=math.inf),
    F("field_status", "", "reason bits per field", "i8", shape=(N_SENSOR,)),
    F("field_counts", "", "rejections per field and reason", "i8",
      shape=(N_SENSOR, len(REASONS))),
    F("frame_counts", "", "frame totals (FRAME_COUNTS)", "i8", shape=(len(FRAME_COUNTS),)),
    F("last_frame_s", "s", "time of the newest frame", init=-math.inf),
    F("last_valid_s", "s", "time of the newest frame with every required field good",
      init=-math.inf),
    F("seen_frame", "", "a frame has arrived", "?"),
    F("seen_valid", "", "a valid frame has arrived", "?"),
    F("stale_latch", "", "FRAME_STALE is being counted", "?"),
    F("status", "", "OR of the required fields' bits and the frame bits", "i8"),
    F("optional_status", "", "OR of the optional fields' bits", "i8"),
))


def load_params(p, path: str | Path | None = None) -> None:
    """Fill the validator's parameter record view ``p`` from a sensor limit table."""
    path = SENSOR_LIMITS_PATH if path is None else Path(path)
    doc = tomllib.loads(Path(path).read_text())
    try:
        timeout = float(doc["frame"]["timeout"])
        entries = doc["fields"]
    except (KeyError, TypeError, ValueError) as exc:
        raise ParameterError(f"{path}: needs [frame] timeout and [fields.*] ({exc})") from exc
    if not timeout > 0.0:
        raise ParameterError(f"{path}: frame.timeout must be positive")
    unknown = sorted(set(entries) - set(SENSOR.names))
    missing = sorted(set(SENSOR.names) - set(entries))
    if unknown or missing:
        raise ParameterError(f"{path}: fields: unknown {unknown}, missing {missing} "
                             f"(the sensor vector is {', '.join(SENSOR.names)})")
    p["timeout_s"] = timeout
    keys = {"unit", "min", "max", "max_rate", "noise", "wrap", "required", "stuck_s", "source"}
    for i, name in enumerate(SENSOR.names):
        e = entries[name]
        bad = sorted(set(e) - keys)
        if bad:
            raise ParameterError(f"{path}: fields.{name}: unknown key(s) {bad}")
        try:
            lo, hi, rate, noise = (float(e[k]) for k in ("min", "max", "max_rate", "noise"))
            wrap, req, _ = float(e.get("wrap", 0.0)), bool(e["required"]), str(e["source"])
            stuck = float(e.get("stuck_s", 0.0))
        except KeyError as exc:
            raise ParameterError(f"{path}: fields.{name}: missing {exc}") from exc
        if e.get("unit", SENSOR.unit(name)) != SENSOR.unit(name):
            raise ParameterError(f"{path}: fields.{name}.unit: {e['unit']!r}, the sensor "
                                 f"vector's unit is {SENSOR.unit(name)!r}")
        if not (lo < hi and rate > 0.0 and noise >= 0.0 and wrap >= 0.0 and stuck >= 0.0):
            raise ParameterError(f"{path}: fields.{name}: need min < max, max_rate > 0, "
                                 "noise ≥ 0, wrap ≥ 0, stuck_s ≥ 0")
        p["lo"][i], p["hi"][i], p["max_rate"][i], p["noise"][i] = lo, hi, rate, noise
        p["wrap"][i], p["required"][i], p["stuck_s"][i] = wrap, req, stuck


@kernel
def validate(s, p, frame, t_frame: float, now: float) -> int:
    """Check the latest frame at tick time ``now``; returns (and keeps) the status bits."""
    n = N_SENSOR
    fc = s.frame_counts
    fresh = False
    status = 0
    if frame.shape[0] != n:
        status |= MALFORMED
        fc[5] += 1
    elif not (t_frame == t_frame and abs(t_frame) < math.inf) or t_frame < s.last_frame_s:
        status |= TIME_REGRESSION
        fc[4] += 1
    elif t_frame > s.last_frame_s or not s.seen_frame:
        fresh = True
        s.last_frame_s = t_frame
        s.seen_frame = True
    if fresh:
        fc[0] += 1
        all_good = True
        for i in range(n):
            v = frame[i]
            bits = 0
            reason = 0
            if v != s.last_raw[i]:
                s.last_raw[i] = v
                s.raw_since[i] = t_frame
            if not (v == v and abs(v) < math.inf):
                bits = NONFINITE
            elif v < p.lo[i] or v > p.hi[i]:
                bits = OUT_OF_RANGE
                reason = 1
            elif s.good[i] != 0:
                d = v - s.held[i]
                w = p.wrap[i]
                if w > 0.0:
                    d -= w * math.floor(d / w + 0.5)
                if abs(d) > p.noise[i] + p.max_rate[i] * (t_frame - s.held_time[i]):
                    bits = JUMP
                    reason = 2
            if bits == 0 and p.stuck_s[i] > 0.0 and t_frame - s.raw_since[i] > p.stuck_s[i]:
                bits = STUCK
                reason = 4
            if bits == 0:
                s.held[i] = v
                s.held_time[i] = t_frame
                s.good[i] = 1
            else:
                if p.required[i] != 0:
                    all_good = False
                s.field_counts[i, reason] += 1
            s.field_status[i] = (s.field_status[i] & STALE) | bits
        if all_good:
            fc[1] += 1
            s.last_valid_s = t_frame
            s.seen_valid = True
        else:
            fc[2] += 1
    clock_ok = now == now and abs(now) < math.inf
    optional = 0
    for i in range(n):
        if s.good[i] == 0 or not clock_ok or now - s.held_time[i] > p.timeout_s:
            if s.field_status[i] & STALE == 0:
                s.field_counts[i, 3] += 1
            s.field_status[i] |= STALE
        else:
            s.field_status[i] &= ~STALE
        if p.required[i] != 0:
            status |= s.field_status[i]
        else:
            optional |= s.field_status[i]
    if not s.seen_valid or not clock_ok or now - s.last_valid_s > p.timeout_s:
        if not s.stale_latch:
            fc[3] += 1
        s.stale_latch = True
        status |= FRAME_STALE
    else:
        s.stale_latch = False
    s.status = status
    s.optional_status = optional
    return status


@kernel
def usable(s, i: int) -> bool:
    """Field ``i`` holds a good value that is not stale."""
    return s.good[i] != 0 and s.field_status[i] & STALE == 0


@kernel
def current(s, i: int) -> bool:
    """Field ``i`` was taken from the latest frame: a measurement of now, not a held value
    (a detector comparing it with a model must not compare a held one)."""
    return s.good[i] != 0 and s.field_status[i] == 0 and s.held_time[i] == s.last_frame_s


def counts(s) -> dict[str, dict[str, int]]:
    """Counters by field and reason, plus the frame totals (reports; allocates)."""
    fc = np.asarray(s["field_counts"])
    out = {f: {r: int(fc[i, k]) for k, r in enumerate(REASONS)}
           for i, f in enumerate(SENSOR.names)}
    out["frame"] = {r: int(v) for r, v in zip(FRAME_COUNTS, np.asarray(s["frame_counts"]),
                                              strict=True)}
    return out
