"""Sensor frame validation: reject implausible values, hold the last good ones, count every fault.

Each tick the firmware hands the latest sensor frame (a float64 vector in a fixed field order),
the frame's own timestamp and the tick time. For a new frame each field is checked in turn:

* ``NONFINITE``   NaN or ±inf;
* ``OUT_OF_RANGE`` outside the field's physical range ``[min, max]``;
* ``JUMP``        changed from the last good value by more than ``noise + max_rate·Δt`` (Δt since
  that value; angles with a ``wrap`` period compared modulo it), so a single corrupt frame is
  rejected while a genuine change is accepted once time has allowed for it;

and the field's held value is updated only when it passes. Then, every tick:

* ``STALE``       per field: no good value for longer than ``timeout``;
* ``FRAME_STALE`` no frame with every field good for longer than ``timeout`` (never yet counts);
* ``TIME_REGRESSION`` the frame's timestamp went backwards (or is not finite): the frame is
  ignored;
* ``MALFORMED``   the frame has the wrong number of entries: it is ignored.

A repeated timestamp is an old frame, not a fault. The ranges are data (``sensor_limits.toml``
beside this module, each with its source), not literals in code. ``validate`` returns the OR of
all bits, keeps per-field bits in ``field_status`` and the held values in ``held`` (NaN until a
field's first good value), counts rejections per field and reason in ``field_counts`` and stale
events (rising edges) and frame totals in ``frame_counts``. It never raises and allocates
nothing: one compiled kernel over arrays made in ``__init__``. The frame time and the tick time
must be on the same clock (in lockstep both are the plant's ``time_usec``).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np

SENSOR_LIMITS_PATH = Path(__file__).with_name("sensor_limits.toml")

NONFINITE = 1
OUT_OF_RANGE = 2
JUMP = 4
STALE = 8
FRAME_STALE = 16
TIME_REGRESSION = 32
MALFORMED = 64
REASONS = ("nonfinite", "out_of_range", "jump", "stale")  # columns of field_counts
FRAME_COUNTS = ("frames", "valid_frames", "rejected_frames", "stale_events", "time_regressions",
                "malformed")


@dataclass(frozen=True)
class FieldLimits:
    """Plausibility limits of one field (see ``sensor_limits.toml``)."""

    name: str
    unit: str
    min: float
    max: float
    max_rate: float
    noise: float
    wrap: float
    source: str


@dataclass(frozen=True)
class SensorLimits:
    """The sensor limit table: the staleness timeout and each field's limits."""

    timeout: float
    fields: dict[str, FieldLimits]
    path: str


def load_sensor_limits(path: str | Path | None = None) -> SensorLimits:
    """Read and check a sensor limit table (default: the one shipped with the firmware)."""
    path = SENSOR_LIMITS_PATH if path is None else Path(path)
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    try:
        timeout = float(doc["frame"]["timeout"])
        entries = doc["fields"]
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: needs [frame] timeout and [fields.*] tables ({exc})") from exc
    if not timeout > 0.0:
        raise ValueError(f"{path}: frame.timeout must be positive")
    fields = {}
    for name, e in entries.items():
        unknown = set(e) - {"unit", "min", "max", "max_rate", "noise", "wrap", "source"}
        if unknown:
            raise ValueError(f"{path}: fields.{name}: unknown key(s) {sorted(unknown)}")
        try:
            fl = FieldLimits(name, str(e.get("unit", "")), float(e["min"]), float(e["max"]),
                             float(e["max_rate"]), float(e["noise"]), float(e.get("wrap", 0.0)),
                             str(e["source"]))
        except KeyError as exc:
            raise ValueError(f"{path}: fields.{name}: missing {exc}") from exc
        if not (fl.min < fl.max and fl.max_rate > 0.0 and fl.noise >= 0.0 and fl.wrap >= 0.0):
            raise ValueError(f"{path}: fields.{name}: need min < max, max_rate > 0, "
                             "noise ≥ 0, wrap ≥ 0")
        fields[name] = fl
    return SensorLimits(timeout, fields, str(path))


N_REASONS = len(REASONS)
N_CLOCK = 5  # last frame time, last valid frame time, seen a frame, seen a valid frame, stale latch


@nb.njit(cache=True, nogil=True)
def _validate_kernel(frame, t_frame, now, timeout, f64, u16, i64):
    # One buffer per dtype (numba's call cost and its per-array bookkeeping grow with every
    # array argument); the views below are the validator's named arrays.
    n = (f64.shape[0] - N_CLOCK) // 7
    lo = f64[0:n]
    hi = f64[n:2 * n]
    max_rate = f64[2 * n:3 * n]
    noise = f64[3 * n:4 * n]
    wrap = f64[4 * n:5 * n]
    held = f64[5 * n:6 * n]
    held_time = f64[6 * n:7 * n]
    clock = f64[7 * n:7 * n + N_CLOCK]
    good = u16[0:n]
    field_status = u16[n:2 * n]
    frame_counts = i64[N_REASONS * n:]
    status = 0
    fresh = False
    if frame.shape[0] != n:
        status |= MALFORMED
        frame_counts[5] += 1
    elif not (t_frame == t_frame and abs(t_frame) < math.inf) or t_frame < clock[0]:
        status |= TIME_REGRESSION
        frame_counts[4] += 1
    elif t_frame > clock[0] or clock[2] == 0.0:
        fresh = True
        clock[0] = t_frame
        clock[2] = 1.0
    if fresh:
        frame_counts[0] += 1
        all_good = True
        for i in range(n):
            v = frame[i]
            bits = 0
            reason = 0
            if not (v == v and abs(v) < math.inf):
                bits = NONFINITE
                reason = 0
            elif v < lo[i] or v > hi[i]:
                bits = OUT_OF_RANGE
                reason = 1
            elif good[i]:
                d = v - held[i]
                if wrap[i] > 0.0:
                    d -= wrap[i] * math.floor(d / wrap[i] + 0.5)
                if abs(d) > noise[i] + max_rate[i] * (t_frame - held_time[i]):
                    bits = JUMP
                    reason = 2
            if bits == 0:
                held[i] = v
                held_time[i] = t_frame
                good[i] = 1
            else:
                all_good = False
                i64[N_REASONS * i + reason] += 1
            field_status[i] = (field_status[i] & STALE) | bits
        if all_good:
            frame_counts[1] += 1
            clock[1] = t_frame
            clock[3] = 1.0
        else:
            frame_counts[2] += 1
    clock_ok = now == now and abs(now) < math.inf
    for i in range(n):
        stale = good[i] == 0 or not clock_ok or now - held_time[i] > timeout
        if stale:
            if field_status[i] & STALE == 0:
                i64[N_REASONS * i + 3] += 1
            field_status[i] |= STALE
        else:
            field_status[i] &= ~STALE
        status |= field_status[i]
    if clock[3] == 0.0 or not clock_ok or now - clock[1] > timeout:
        if clock[4] == 0.0:
            frame_counts[3] += 1
        clock[4] = 1.0
        status |= FRAME_STALE
    else:
        clock[4] = 0.0
    return status


class SensorValidator:
    """Validator for frames whose entries are ``fields`` (names in the limit table), in order.

    ``validate(frame, frame_time, now)`` → status bitmask; see the module docstring.
    """

    def __init__(self, fields: Sequence[str], limits: SensorLimits | None = None):
        limits = load_sensor_limits() if limits is None else limits
        unknown = [f for f in fields if f not in limits.fields]
        if unknown:
            raise ValueError(f"validator: field(s) {unknown} not in {limits.path} "
                             f"(known: {', '.join(limits.fields)})")
        if not fields:
            raise ValueError("validator: no fields")
        self.fields = tuple(fields)
        self.timeout = float(limits.timeout)
        n = len(self.fields)
        self._f64 = np.zeros(7 * n + N_CLOCK)
        self._u16 = np.zeros(2 * n, dtype=np.uint16)
        self._i64 = np.zeros(N_REASONS * n + len(FRAME_COUNTS), dtype=np.int64)
        for row, key in enumerate(("min", "max", "max_rate", "noise", "wrap")):
            self._f64[row * n:(row + 1) * n] = [getattr(limits.fields[f], key)
                                                for f in self.fields]
        self.held = self._f64[5 * n:6 * n]
        self.held_time = self._f64[6 * n:7 * n]
        self._clock = self._f64[7 * n:]
        self.held[:] = np.nan
        self.held_time[:] = -np.inf
        self._clock[:2] = -np.inf
        self.field_status = self._u16[n:]
        self.field_counts = self._i64[:N_REASONS * n].reshape(n, N_REASONS)
        self.frame_counts = self._i64[N_REASONS * n:]
        self.status = 0
        # compile (or load from cache) on scratch copies, so the first tick runs fast
        _validate_kernel(np.zeros(n), 0.0, 0.0, self.timeout, self._f64.copy(),
                         self._u16.copy(), self._i64.copy())

    def index(self, name: str) -> int:
        """Position of field ``name`` in the frame (set-up time)."""
        return self.fields.index(name)

    def validate(self, frame: np.ndarray, frame_time: float, now: float) -> int:
        """Check the latest frame (float64, one entry per field) at tick time ``now``."""
        self.status = _validate_kernel(frame, frame_time, now, self.timeout, self._f64,
                                       self._u16, self._i64)
        return self.status

    def counts(self) -> dict[str, dict[str, int]]:
        """Counters by field and reason, plus the frame totals (allocates; for reports)."""
        out = {f: {r: int(self.field_counts[i, k]) for k, r in enumerate(REASONS)}
               for i, f in enumerate(self.fields)}
        out["frame"] = {r: int(self.frame_counts[k]) for k, r in enumerate(FRAME_COUNTS)}
        return out
