"""One firmware between its links: ICD conversion, stamped orders, telemetry, events, logs.

Each concern is its own small class, composed by :class:`FirmwareNode`:

* :class:`FirmwareIO` — ICD messages ⇄ the firmware's vectors, by field name;
* :class:`OrderQueue` — operator orders, each applied at the first tick at or after the
  simulated time it is stamped with (``apply_at_s``; unstamped: at once). A ground station
  that stamps its orders makes a lockstep run deterministic whatever its own wall-clock speed;
  the firmware knows nothing of a scenario;
* :class:`Telemetry` — what goes to the ground station at which tick (HEARTBEAT 1 Hz,
  ATTITUDE + VFR_HUD and the EPS status 10 Hz, ballast 1 Hz);
* :class:`EventLog` — the firmware's transitions (mode, casualty, failsafe, EPS override) and
  the orders and acknowledgements it took, each also a STATUSTEXT;
* :class:`FirmwareLog` — the firmware's log record of every tick (``firmware_log.bin``,
  :data:`subeps.firmware_py.firmware.LOG`) and ``firmware_summary.json``, written as the run
  goes (flushed once per simulated second); ``firmware.csv`` from the records at the end;
* timing (optional, a :class:`~subeps.firmware_py.timing.Monitor`): after each tick the
  probe's stage times are counted against the budget (``timing`` in the summary, overrun
  counts in its ``counters``); a tick over its share of the period sends a ``slow tick``
  STATUSTEXT, at most one per :data:`SLOW_TICK_WARN_EVERY_S` (as ArduPilot rate-limits its
  slow-loop messages).
"""

from __future__ import annotations

import json
import math
import os
from collections import deque
from pathlib import Path

import numpy as np

from subeps.firmware_py.firmware import LOG, Firmware, log_row
from subeps.firmware_py.signals import (
    COMMAND,
    CONTROL_MODE,
    EPS_STATUS,
    SENSOR,
    Casualty,
    ControlMode,
    MavResult,
    Mode,
    OverrideState,
    Severity,
    failsafe_names,
)
from subeps.firmware_py.timing import STAGES, TICK, Monitor
from subeps.hil.icd.messages import (
    ActuatorFrame,
    BallastStatus,
    CommandAck,
    EpsStatus,
    Heartbeat,
    OperatorOrder,
    SensorFrame,
    StatusText,
    VehicleTelemetry,
    normalise_validity,
)
from subeps.hil.records import LOG as LOG_NAME
from subeps.hil.records import RecordWriter, jsonable, read_records, write_csv

MAV_TYPE_SUBMARINE = 12
FLUSH_EVERY_S = 1.0
SLOW_TICK_WARN_EVERY_S = 5.0
"""At most one slow-tick STATUSTEXT per this much of the run's time (the rest are counted)."""


class FirmwareIO:
    """One firmware's ICD conversions (no I/O of its own)."""

    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.sensor = np.full(len(SENSOR.signals), math.nan)
        self._names = SENSOR.names

    def sensor_vector(self, f: SensorFrame) -> np.ndarray:
        """The firmware's sensor vector of a frame (a cleared validity bit reads NaN)."""
        f = normalise_validity(f)
        s = self.sensor
        for i, n in enumerate(self._names):
            s[i] = getattr(f, n)
        return s

    def control_mode(self) -> int:
        return int(CONTROL_MODE.get(Mode(self.fw.mode), ControlMode.SAFE))

    def actuator_frame(self, seq: int, time_usec: int, lockstep: bool) -> ActuatorFrame:
        c = self.fw.cmd
        return ActuatorFrame(seq, time_usec, *[float(c[i]) for i in range(len(COMMAND.signals))],
                             control_mode=self.control_mode(),
                             failsafe_flags=self.fw.failsafe & 0xFF, lockstep=lockstep)

    def tick(self, f: SensorFrame, now_s: float, lockstep: bool = True,
             seq: int | None = None) -> ActuatorFrame:
        """Tick the firmware on frame ``f`` at ``now_s``; the actuator frame that answers it."""
        self.fw.tick(now_s, self.sensor_vector(f), f.time_usec * 1e-6)
        return self.actuator_frame(f.seq if seq is None else seq, f.time_usec, lockstep)

    def eps_status(self, seq: int, time_usec: int) -> EpsStatus | None:
        st = self.fw.eps_status
        if st is None:
            return None
        return EpsStatus(seq, time_usec, **{n: (int(st[n]) if EPS_STATUS[n].dtype == "i8"
                                                else float(st[n]))
                                            for n in EPS_STATUS.wire_names})

    def telemetry(self, time_usec: int) -> VehicleTelemetry:
        """Navigation display from the firmware's own estimates and held sensor values."""
        s = self.fw.s
        h = s["validator"]["held"]
        nav = s["nav"]
        names = self._names
        return VehicleTelemetry(time_usec, float(nav["z_m"]), float(nav["depth_rate_mps"]),
                                *(float(h[names.index(n)]) for n in (
                                    "roll_rad", "pitch_rad", "yaw_rad", "p_radps", "q_radps",
                                    "r_radps", "speed_mps")))


class OrderQueue:
    """Operator orders waiting for the tick they are stamped for (``apply_at_s``)."""

    def __init__(self) -> None:
        self._q: deque[OperatorOrder] = deque()
        self.received = 0
        self.applied = 0

    def put(self, o: OperatorOrder) -> None:
        """Queue an order (stamped orders in time order; an unstamped one applies at once)."""
        self.received += 1
        t = o.apply_at_s if math.isfinite(o.apply_at_s) else -math.inf
        i = len(self._q)
        while i > 0 and _stamp(self._q[i - 1]) > t:
            i -= 1
        self._q.insert(i, o)

    def due(self, now_s: float):
        """The orders due at tick time ``now_s``, in order: stamped at or before it, within the
        stamp's resolution on the wire (:func:`stamp_tolerance_s`)."""
        while self._q and _stamp(self._q[0]) <= now_s + stamp_tolerance_s(_stamp(self._q[0])):
            self.applied += 1
            yield self._q.popleft()

    def __len__(self) -> int:
        return len(self._q)


def _stamp(o: OperatorOrder) -> float:
    return o.apply_at_s if math.isfinite(o.apply_at_s) else -math.inf


def stamp_tolerance_s(stamp: float) -> float:
    """How far after a tick an order's stamp may lie and still be for that tick: one float32
    step at the stamp (MAVLink carries it in a float32 command parameter, so a stamp of 2.2 s
    arrives as 2.2000000477 s: 2e-7 s at 2 s, 7.6e-6 s at 100 s, 0.5 ms at 2 h), and at least
    the plant's 1e-9 s (``hil.plant.TIME_TOL_S``)."""
    if not math.isfinite(stamp):
        return 1e-9
    return max(1e-9, float(np.spacing(np.float32(abs(stamp)))))


class Telemetry:
    """Which ground-station messages go out at tick ``n`` of a ``rate_hz`` loop."""

    def __init__(self, rate_hz: float) -> None:
        self.every_1hz = max(1, int(round(rate_hz)))
        self.every_10hz = max(1, int(round(rate_hz / 10)))

    def messages(self, n: int, io: FirmwareIO, f: SensorFrame, t_s: float) -> list:
        out: list = []
        fw = io.fw
        if n % self.every_1hz == 0:
            out.append(Heartbeat(MAV_TYPE_SUBMARINE, io.control_mode(), 4))
            c = fw.cmd
            names = COMMAND.names
            out.append(BallastStatus(int(round(t_s * 1e6)), f.mbt_fwd_water_frac,
                                     f.mbt_aft_water_frac, f.hp_air_bar,
                                     *(float(c[names.index(v)]) for v in (
                                         "blow_fwd", "blow_aft", "vent_fwd", "vent_aft")),
                                     f.flood_alarm))
        if n % self.every_10hz == 0:
            out.append(io.telemetry(f.time_usec))
            st = io.eps_status(f.seq, f.time_usec)
            if st is not None:
                out.append(st)
        return out


class EventLog:
    """The firmware's transitions and the operator's requests, as events and STATUSTEXTs."""

    def __init__(self, fw: Firmware) -> None:
        self.fw = fw
        self.events: list[dict] = []
        self._mode, self._casualty, self._fs = fw.mode, fw.casualty, fw.failsafe
        self._override = self._override_state()

    def _override_state(self) -> int:
        return int(self.fw.s["eps"]["override"]["state"]) if self.fw.eps_enabled else 0

    def add(self, t_s: float, severity: Severity, text: str, **fields) -> StatusText:
        self.events.append({"t_s": t_s, **fields})
        return StatusText(int(severity), f"{text} t={t_s:.2f}s")

    def after_tick(self, t_s: float) -> list[StatusText]:
        fw, out = self.fw, []
        if fw.casualty != self._casualty:
            self._casualty = fw.casualty
            name = Casualty(fw.casualty).name
            out.append(self.add(t_s, Severity.CRITICAL, f"CASUALTY {name}", casualty=name))
        if fw.mode != self._mode:
            self._mode = fw.mode
            name = Mode(fw.mode).name
            sev = Severity.CRITICAL if fw.mode in (Mode.RECOVERY, Mode.HOLD) else \
                Severity.WARNING
            out.append(self.add(t_s, sev, f"MODE {name}", mode=name))
        if fw.failsafe != self._fs:
            self._fs = fw.failsafe
            names = failsafe_names(fw.failsafe)
            out.append(self.add(t_s, Severity.WARNING, f"FAILSAFE {','.join(names) or 'clear'}",
                                failsafe=names))
        ov = self._override_state()
        if ov != self._override:
            self._override = ov
            name = OverrideState(ov).name.lower()
            out.append(self.add(t_s, Severity.WARNING, f"EPS override {name}",
                                eps_override_state=name))
        return out


class FirmwareLog:
    """``firmware_log.bin`` (LOG records, one per tick), ``firmware_summary.json``; and
    ``firmware.csv`` from the records at close."""

    def __init__(self, out: Path, rate_hz: float) -> None:
        out.mkdir(parents=True, exist_ok=True)
        self.out = out
        self.row = LOG.new()
        self.records = RecordWriter(out / f"{LOG_NAME}.bin", LOG.dtype)
        self.every = max(1, int(round(FLUSH_EVERY_S * rate_hz)))

    def write(self, fw: Firmware, t_s: float) -> bool:
        """Log the tick; True when the file was just flushed (once per simulated second)."""
        log_row(fw.state, self.row[0], t_s)
        self.records.append(self.row)
        if self.records.rows % self.every == 0:
            self.records.flush()
            return True
        return False

    def summary(self, summary: dict) -> None:
        """Atomically replace ``firmware_summary.json`` (temp file + os.replace)."""
        path = self.out / "firmware_summary.json"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(jsonable(summary), indent=2) + "\n")
        os.replace(tmp, path)

    def close(self) -> None:
        self.records.close()
        write_csv(self.out / "firmware.csv", read_records(self.records.path))


class FirmwareNode:
    """One firmware with its links: :meth:`on_sensor` handles one frame (never raises)."""

    def __init__(self, fw: Firmware, hil, gcs=None, log: FirmwareLog | None = None,
                 *, lockstep: bool = True, gcs_authenticated: bool = False,
                 eps_note: str = "", timing: Monitor | None = None) -> None:
        self.fw = fw
        self.io = FirmwareIO(fw)
        self.orders = OrderQueue()
        self.telemetry = Telemetry(fw.rate_hz)
        self.events = EventLog(fw)
        self.log = log
        self.hil, self.gcs = hil, gcs
        self.lockstep = lockstep
        self.gcs_authenticated = gcs_authenticated
        self.eps_note = eps_note
        self._announced = False
        self.errors = 0
        self.last_seq = -1
        self.duplicate_frames = 0
        self.reordered_frames = 0
        self.lost_ticks = 0
        self.tick_jitter_s = np.empty(0)
        self.overruns = 0
        self.min_hp_air_bar = math.inf
        self.timing = timing
        self.slow_tick_warnings = 0
        self.slow_tick_warnings_suppressed = 0
        self._slow_warned_s = -math.inf
        self._tx_seq = 0
        self._now = 0.0

    # ---- ground station --------------------------------------------------------------------
    def send_gcs(self, msg) -> None:
        if self.gcs is not None:
            try:
                self.gcs.send(msg)
            except Exception:  # noqa: BLE001 - the GCS link never stops the loop
                self.errors += 1

    def poll_gcs(self, timeout_s: float = 0.0) -> int:
        """Queue the orders that arrived; acknowledge each (ACCEPTED: queued)."""
        if self.gcs is None:
            return 0
        got = 0
        msg = self.gcs.recv(timeout_s)
        while msg is not None:
            if isinstance(msg, OperatorOrder):
                self.orders.put(msg)
                self.send_gcs(CommandAck(command=_set_order_cmd(), result=int(MavResult.ACCEPTED)))
                got += 1
            msg = self.gcs.recv(0.0)
        return got

    def apply(self, o: OperatorOrder, t: float) -> None:
        """Apply one order at tick time ``t``: the orders, an EPS override request (through
        the firmware's procedure, authenticated when the GCS link is signed), a casualty
        acknowledgement; each result is an event and a STATUSTEXT."""
        fw = self.fw
        fw.set_orders(o.depth_m, o.speed_kn, o.heading_deg, o.pitch_deg)
        given = {k: v for k, v in (("depth_m", o.depth_m), ("speed_kn", o.speed_kn),
                                   ("heading_deg", o.heading_deg),
                                   ("pitch_deg", o.pitch_deg)) if math.isfinite(v)}
        if given:
            self.events.events.append({"t_s": t, "order": given})
        if o.eps_override:
            result, text = fw.request_override(int(o.eps_override), t, self.gcs_authenticated)
            self.send_gcs(self.events.add(
                t, Severity.CRITICAL if result == 0 else Severity.WARNING, text,
                eps_override=text, result=result, authenticated=self.gcs_authenticated))
            self.send_gcs(CommandAck(command=_set_order_cmd(), result=result))
        if o.acknowledge:
            ok, text = fw.acknowledge(t)
            self.send_gcs(self.events.add(t, Severity.NOTICE if ok else Severity.WARNING, text,
                                          acknowledge=text, accepted=ok))

    # ---- one frame ---------------------------------------------------------------------------
    def on_sensor(self, f: SensorFrame, now_s: float | None = None,
                  tick: int | None = None, seq: int | None = None) -> None:
        """Handle sensor frame k: due orders, tick, actuator frame, telemetry, log.

        Lockstep: the tick is at the frame's time. Real time: at ``now_s`` (same clock) with
        ``tick`` its index, the frame being the newest one received (perhaps an old one).
        """
        try:
            t = f.time_usec * 1e-6 if now_s is None else now_s
            self._now = t
            self.poll_gcs(0.0)
            for o in self.orders.due(t):
                self.apply(o, t)
            if seq is None:
                seq = f.seq if tick is None else self._tx_seq    # real time: own sequence
            self._tx_seq += 1
            self.hil.send(self.io.tick(f, t, self.lockstep, seq))
            if not self._announced and self.eps_note:
                self._announced = True            # the operator learns which SOE protects
                self.send_gcs(StatusText(int(Severity.INFO), self.eps_note))
            self._after_tick(f, t, f.seq if tick is None else tick)
        except Exception as e:  # noqa: BLE001 - nothing escapes the control loop
            self.errors += 1
            if self.errors <= 3:
                import sys

                print(f"firmware loop error: {type(e).__name__}: {e}", file=sys.stderr)
        self.last_seq = f.seq

    def _after_tick(self, f: SensorFrame, t: float, n: int) -> None:
        if self.timing is not None and self.timing.account() & (1 << TICK):
            self._slow_tick(t)
        for msg in self.events.after_tick(t):
            self.send_gcs(msg)
        if f.hp_air_bar < self.min_hp_air_bar:
            self.min_hp_air_bar = f.hp_air_bar
        for msg in self.telemetry.messages(n, self.io, f, t):
            self.send_gcs(msg)
        if self.log is not None and self.log.write(self.fw, t):
            self.log.summary(self.summary())

    def _slow_tick(self, t: float) -> None:
        """The tick overran its share of the period: a STATUSTEXT, rate-limited."""
        if t - self._slow_warned_s < SLOW_TICK_WARN_EVERY_S:
            self.slow_tick_warnings_suppressed += 1
            return
        self._slow_warned_s = t
        self.slow_tick_warnings += 1
        tm = self.timing
        p, cpu = tm.probe, tm.cpu
        worst = int(np.argmax(np.asarray(p["cycles"]) / np.maximum(tm.rec[0]["budget"][:TICK],
                                                                      1)))
        self.send_gcs(self.events.add(
            t, Severity.WARNING, f"slow tick {p['total'] / cpu:.0f} us > "
            f"{tm.budget.tick_us:.0f} us ({STAGES[worst]} {p['cycles'][worst] / cpu:.0f} us), "
            f"{tm.tick_overruns} overruns", slow_tick_us=float(p["total"]) / cpu,
            slowest_stage=STAGES[worst], tick_overruns=tm.tick_overruns))

    # ---- reports ------------------------------------------------------------------------------
    def summary(self) -> dict:
        fw = self.fw
        st = fw.eps_status
        counters = fw.counters()
        timing = None
        if self.timing is not None:
            timing = self.timing.report()
            timing["slow_tick_warnings"] = self.slow_tick_warnings
            timing["slow_tick_warnings_suppressed"] = self.slow_tick_warnings_suppressed
            counters["timing_overruns"] = {k: v["overruns"] for k, v in
                                           timing["stages"].items()}
        return {"eps": self.eps_note, "ticks": fw.ticks, "counters": counters,
                "eps_interventions": int(st["interventions"]) if st is not None else 0,
                "events": self.events.events, "orders_received": self.orders.received,
                "orders_applied": self.orders.applied, "loop_errors": self.errors,
                "min_hp_air_bar": (self.min_hp_air_bar if math.isfinite(self.min_hp_air_bar)
                                   else None),
                "realtime": not self.lockstep,
                "tick_jitter_us": _percentiles_us(self.tick_jitter_s),
                "tick_overruns": self.overruns,
                "duplicate_frames": self.duplicate_frames,
                "reordered_frames": self.reordered_frames, "lost_ticks": self.lost_ticks,
                "hil_rejected": dict(self.hil.stats.rejected),
                "gcs_rejected": dict(self.gcs.stats.rejected) if self.gcs else {},
                "gcs_signing": self.gcs_authenticated, "timing": timing}

    def close(self) -> None:
        if self.log is not None:
            self.log.summary(self.summary())
            self.log.close()


def _percentiles_us(seconds: np.ndarray) -> dict:
    v = seconds[np.isfinite(seconds)] * 1e6
    if v.size == 0:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max()), "n": int(v.size)}


def _set_order_cmd() -> int:
    from subeps.hil.icd.generated import subeps_dialect as mav

    return int(mav.MAV_CMD_SUBEPS_SET_ORDER)
