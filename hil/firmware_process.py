"""The firmware process: :class:`firmware_py.firmware.Firmware` between a HIL link and a GCS port.

Per sensor frame k (outside the tick) the frame becomes the sensor and feedback vectors, pending
operator orders go to ``set_orders``, the firmware ticks at ``now = time_usec`` (the plant's
clock in lockstep) and ``ActuatorFrame`` k goes back (seq and time echoed). The GCS side is
MAVLink over UDP: HEARTBEAT (MAV_TYPE_SUBMARINE) every simulated second, ATTITUDE + VFR_HUD
telemetry at 10 Hz (its ``time_boot_ms`` is simulated time, which is how the ground station
knows the plant's clock), SUBEPS_EPS_STATUS when the EPS runs, STATUSTEXT on mode and failsafe
changes, COMMAND_LONG orders in (acknowledged with COMMAND_ACK).

Real time (``lockstep = false``): the firmware ticks on its own clock, a fixed period paced
with ``time.monotonic()`` (sleep, then a short spin), phase-locked to the arrival of the first
sensor frame; each tick takes the newest frame that has arrived, or the last one again if none
did, so a link loss makes the sensors stale (the tick's validator sees ``frame_time`` stop while
``now`` advances) and the firmware enters its failsafe. Each tick's start is compared with its
ideal time; ``tick_jitter_us`` (p50 / p99 / max) goes into ``firmware_summary.json``. Ballast
status (SUBEPS_BALLAST_STATUS: MBT water, HP air, valve commands) goes to the GCS at 1 Hz.

GCS signing: with ``gcs_signing_key`` in the scenario the GCS link signs what it sends and
accepts only validly signed frames; rejects are counted in ``gcs_rejected`` by reason.

Lockstep order gate: given the scenario, the firmware holds at the tick an order is due until
the GCS has sent it (bounded by :data:`ORDER_WAIT_S`), so a run is deterministic whatever the
wall-clock speed of the ground station. Everything sent and received on MAVLink is written to
``firmware.tlog`` stamped with simulated time; on CAN the HIL frames go to ``firmware_can.log``.

Logs as the run goes: ``firmware.csv`` gets one row per tick and is flushed once per simulated
second (:data:`FLUSH_EVERY_S`), and ``firmware_summary.json`` is rewritten at the same cadence
(temp file + ``os.replace``, so a reader never sees a torn file): a ``kill -9`` loses at most
the last simulated second, and memory does not grow with the run.

Sensor frames out of order: lockstep ``serve`` ticks each seq once; a frame with seq <= the last
one (a duplicate or a late reordered frame) is skipped and counted (``duplicate_frames``). Real
time ticks on the newest frame; older or repeated frames are counted (``reordered_frames``,
``duplicate_frames``).

Plant silent (killed, or the sensor link down). Real time: the firmware keeps ticking on its own
clock with the last frame, so its validator sees the sensors go stale and it commands the safe
state (planes 0, slow ahead) ≈ 0.5 s after the last frame; it goes on ticking (and resumes when
frames return) until its clock reaches the run's end + :data:`RT_END_GRACE_S`, bounded by
:data:`RT_OVERALL_GRACE_S` of wall time past the run's length. Lockstep: the plant waits
``--reply-timeout`` (the plant's ``REPLY_TIMEOUT_S`` = 2 s by default) per missing actuator
frame, so silence up to that long is a lost frame; after :func:`lockstep_idle_s` = max(2.5 ×
reply timeout, 1 s) of silence (5 s for the stock 2 s; 1 s for the 50 ms reliability runs) the
plant is taken as lost and the firmware ticks on its own clock at the scenario rate from the
last frame's time (stale sensors → the safe state after 0.5 s, sent to the HIL peer with the
last answered seq, so a live lockstep plant ignores it); a returning frame is ticked at
max(its time, the firmware's clock) and lockstep resumes; after :data:`LOST_RUN_S` more wall
seconds of silence the process exits (rc 3).

Run: ``python -m subeps.hil.firmware_process --scenario FILE --link mavlink|can [--channel ...]
[--gcs-port P | --gcs-peer HOST:PORT] --out DIR``; prints ``READY hil=<port> gcs=<port>``.
"""

from __future__ import annotations

import argparse
import csv
import gc
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from subeps.hil.icd.messages import (
    ActuatorFrame,
    BallastStatus,
    CommandAck,
    ControlMode,
    EpsLimit,
    EpsStatus,
    Failsafe,
    Heartbeat,
    OperatorOrder,
    SensorFrame,
    Severity,
    StatusText,
    VehicleTelemetry,
    normalise_validity,
)
from subeps.hil.links.base import Link
from subeps.hil.links.tlog import TlogWriter
from subeps.hil.plant_process import FLUSH_EVERY_S, REPLY_TIMEOUT_S, percentiles_us
from subeps.hil.scenario import EPS_OVERRIDE_REQUESTS, Order, Scenario, load_scenario

ORDER_WAIT_S = 5.0
FIRST_FRAME_WAIT_S = 30.0
LOST_RUN_S = 5.0        # lockstep: wall seconds of own-clock (safe state) ticking before exit
RT_END_GRACE_S = 1.0    # real time: keep ticking this long past the run's end for the last frame
RT_OVERALL_GRACE_S = 30.0   # real time: wall bound past the run's length
RT_PHASE = 0.1          # real time: ticks run this fraction of a period after frame arrival
RT_SPIN_S = 0.0005      # real time: sleep until this long before a tick, then spin
MAV_TYPE_SUBMARINE = 12
MAV_CMD_SUBEPS_SET_ORDER_NAME = "MAV_CMD_SUBEPS_SET_ORDER"
MODE_NAMES = {0: "NORMAL", 1: "FAILSAFE", 2: "JAM_RECOVERY", 3: "FLOOD_RECOVERY"}
_CONTROL_MODE = {0: ControlMode.AUTOPILOT, 1: ControlMode.SAFE, 2: ControlMode.RECOVERY,
                 3: ControlMode.RECOVERY}
_EPS_BITS = ((1, EpsLimit.DEPTH_HI), (2, EpsLimit.DEPTH_LO), (4, EpsLimit.PITCH_HI),
             (8, EpsLimit.PITCH_LO), (16, EpsLimit.SPEED_HI), (32, EpsLimit.SPEED_LO),
             (64, EpsLimit.OVERRIDE))


class SimClockTlog(TlogWriter):
    """A .tlog whose records are stamped with the simulated time in ``now_usec``."""

    now_usec = 0

    def write(self, frame: bytes, time_usec: int | None = None) -> None:
        super().write(frame, self.now_usec if time_usec is None else time_usec)


def build_eps_or_reason(sc: Scenario):
    """(eps, note): the EPS if the scenario asks for it and it can be built, else None + why."""
    if not sc.eps:
        return None, "EPS off"
    try:
        from subeps.firmware_py.eps import build_eps

        return build_eps(sc.vehicle, sc.dt), "EPS on"
    except (ImportError, OSError, KeyError, ValueError) as e:
        return None, f"EPS not available ({type(e).__name__}: {e})"


class FirmwareNode:
    """One firmware with its links; :meth:`on_sensor` handles one frame (no exceptions out)."""

    def __init__(self, sc: Scenario, hil: Link, gcs: Link | None = None,
                 tlog: SimClockTlog | None = None, gate_orders: bool = True) -> None:
        from subeps.firmware_py.firmware import Firmware
        from subeps.firmware_py.io import COMMAND_FIELDS, SENSOR_FIELDS

        self.sc = sc
        self.hil, self.gcs, self.tlog = hil, gcs, tlog
        eps, self.eps_note = build_eps_or_reason(sc)
        self.fw = Firmware(sc.vehicle, sc.rate_hz, eps=eps)
        self.cmd_fields = COMMAND_FIELDS
        self.sensor = np.full(len(SENSOR_FIELDS), np.nan)
        self.feedback = np.full(3, np.nan)
        self.gate = gate_orders and sc.lockstep
        self.orders_due = list(sc.orders)       # the schedule (gate / direct application)
        self.orders_received = 0
        self.order_timeouts = 0
        self.events: list[dict] = []
        self.rows: list[tuple] = []         # only without open logs (in-process, unit tests)
        self.last_row: tuple | None = None   # the row of the last tick (hil.loop records it)
        self.n_rows = 0
        self._out: Path | None = None
        self._log = None
        self._csv = None
        self._flush_every = max(1, int(round(FLUSH_EVERY_S * sc.rate_hz)))
        self.duplicate_frames = 0
        self.reordered_frames = 0
        self.lost_ticks = 0                  # lockstep: own-clock ticks with the plant silent
        self.errors = 0
        self.last_seq = -1
        self._mode = self.fw.mode
        self._fs = 0
        self.min_hp_air_bar = math.inf
        self.tick_jitter_s = np.empty(0)      # real time: tick start − ideal, per tick
        self.overruns = 0
        self._tx_seq = 0
        self._tick_no = 0
        self._now = 0.0
        self._override = 0
        self._override_ends = 0
        self._hb_every = max(1, int(round(sc.rate_hz)))
        self._tm_every = max(1, int(round(sc.rate_hz / 10)))

    # ---- conversions (outside the tick) ---------------------------------------------------
    def to_vectors(self, f: SensorFrame) -> None:
        f = normalise_validity(f)        # a cleared validity bit reads NaN (inproc too)
        s = self.sensor
        th, ph, u = f.pitch_rad, f.roll_rad, f.speed_mps
        s[0] = f.depth_m
        s[1] = (-u * math.sin(th) + f.v_mps * math.cos(th) * math.sin(ph)
                + f.w_mps * math.cos(th) * math.cos(ph))
        s[2], s[3], s[4], s[5] = th, f.q_radps, ph, f.p_radps
        s[6], s[7], s[8], s[9] = f.yaw_rad, f.r_radps, u, f.shaft_rpm
        self.feedback[:] = (f.stern_plane_rad, f.sail_plane_rad, f.rudder_rad)

    def failsafe_flags(self) -> int:
        from subeps.firmware_py import io

        fs, bits = self.fw.failsafe, 0
        if fs & io.FS_SENSOR_INVALID:
            bits |= Failsafe.SENSOR_INVALID
        if fs & io.FS_SENSOR_STALE:
            bits |= Failsafe.SENSOR_STALE
        if fs & io.FS_ACTUATOR_DISAGREE:
            bits |= Failsafe.ACTUATOR_DISAGREE
        if self.fw.mode == io.MODE_JAM_RECOVERY:
            bits |= Failsafe.JAM_DETECTED
        if self.fw.mode == io.MODE_FLOOD_RECOVERY:
            bits |= Failsafe.FLOODING_DETECTED
        return int(bits)

    # ---- GCS side ---------------------------------------------------------------------------
    def send_gcs(self, msg) -> None:
        if self.gcs is not None:
            try:
                self.gcs.send(msg)
            except Exception:  # noqa: BLE001 - the GCS link never stops the loop
                self.errors += 1

    def apply_order(self, o: OperatorOrder | Order, authenticated: bool = False) -> int:
        """Take an order; returns its MAV_RESULT. An EPS override request in it goes through
        the firmware's override procedure (firmware_py/override.py) with ``authenticated``
        telling whether it came over the signed operator link (or the local scenario
        schedule); the outcome is logged as an event and sent to the operator."""
        self.fw.set_orders(o.depth_m, o.speed_kn, o.heading_deg, o.pitch_deg)
        kind = _override_kind(o.eps_override)
        if kind == 0:
            return 0
        result, text = self.fw.request_override(kind, self._now, authenticated)
        self.events.append({"t_s": self._now, "eps_override": text, "result": result,
                            "authenticated": bool(authenticated)})
        self.send_gcs(StatusText(int(Severity.CRITICAL if result == 0 else Severity.WARNING),
                                 f"{text} t={self._now:.2f}s"))
        return result

    def poll_gcs(self, timeout_s: float = 0.0) -> bool:
        """Take GCS messages; True if an order arrived."""
        if self.gcs is None:
            return False
        got = False
        msg = self.gcs.recv(timeout_s)
        while msg is not None:
            if isinstance(msg, OperatorOrder):
                result = self.apply_order(msg, authenticated=self.sc.signing_key_path is not None)
                self.orders_received += 1
                self.send_gcs(CommandAck(command=_set_order_cmd(), result=result))
                got = True
            msg = self.gcs.recv(0.0)
        return got

    def telemetry(self, f: SensorFrame) -> None:
        self.send_gcs(VehicleTelemetry(f.time_usec, self.sensor[0], self.sensor[1],
                                       self.sensor[4], self.sensor[2], self.sensor[6],
                                       self.sensor[5], self.sensor[3], self.sensor[7],
                                       self.sensor[8]))
        eps = self.fw.eps
        if eps is not None:
            st = dict(zip(_eps_fields(), eps.status.tolist(), strict=True))
            active = sum(int(b) for bit, b in _EPS_BITS if int(st["active_bits"]) & bit)
            self.send_gcs(EpsStatus(
                seq=f.seq, time_usec=f.time_usec, active_limits=active,
                speed_margin_mps=st["speed_margin_mps"], depth_margin_m=st["depth_margin_m"],
                pitch_margin_rad=st["pitch_margin_rad"], trim_speed_mps=st["speed_trim_mps"],
                trim_depth_m=st["depth_trim_m"], trim_pitch_rad=st["pitch_trim_rad"],
                speed_requested_mps=st["speed_order_mps"], depth_requested_m=st["depth_order_m"],
                pitch_requested_rad=st["pitch_order_rad"],
                speed_limited_mps=st["speed_cmd_mps"], depth_limited_m=st["depth_cmd_m"],
                pitch_limited_rad=st["pitch_cmd_rad"], converged=int(st["converged_bits"]) & 7,
                iterations=int(st["iterations"])))

    # ---- one frame ---------------------------------------------------------------------------
    def on_sensor(self, f: SensorFrame, now_s: float | None = None,
                  tick: int | None = None, seq: int | None = None) -> None:
        """Handle sensor frame k: orders, tick, actuator frame, telemetry. Never raises.

        Lockstep: the tick is at the frame's time. Real time: at ``now_s`` (same clock) with
        ``tick`` its index, the frame being the newest one received (perhaps an old one).
        """
        try:
            t = f.time_usec * 1e-6 if now_s is None else now_s
            self._now = t
            self._tick_no = f.seq if tick is None else tick
            if self.tlog is not None:
                self.tlog.now_usec = int(round(t * 1e6))
            due = sum(1 for o in self.orders_due if o.t_s <= t + 1e-9)
            if self.gcs is None:
                while self.orders_received < due:       # in-process: straight from schedule
                    self.apply_order(self.orders_due[self.orders_received],
                                     authenticated=True)        # the local scenario schedule
                    self.orders_received += 1
            else:
                self.poll_gcs(0.0)
                if self.gate and self.orders_received < due:
                    self.to_vectors(f)
                    self.telemetry(f)                    # tells the GCS the time
                    deadline = time.monotonic() + ORDER_WAIT_S
                    while self.orders_received < due and time.monotonic() < deadline:
                        self.poll_gcs(0.05)
                    if self.orders_received < due:
                        self.order_timeouts += 1
                        self.orders_received = due       # do not wait again for them
            self.to_vectors(f)
            fw = self.fw
            fw.tick(t, self.sensor, f.time_usec * 1e-6, self.feedback)
            c = fw.cmd
            if seq is None:
                seq = f.seq if tick is None else self._tx_seq    # real time: our own sequence
            self._tx_seq += 1
            self.hil.send(ActuatorFrame(
                seq, f.time_usec, *[float(v) for v in c],
                control_mode=int(_CONTROL_MODE.get(fw.mode, ControlMode.SAFE)),
                failsafe_flags=self.failsafe_flags(), lockstep=self.sc.lockstep))
            self.after_tick(f, t)
        except Exception as e:  # noqa: BLE001 - nothing escapes the control loop
            self.errors += 1
            if self.errors <= 3:
                print(f"firmware loop error: {type(e).__name__}: {e}", file=sys.stderr)
        self.last_seq = f.seq

    def after_tick(self, f: SensorFrame, t: float) -> None:
        fw = self.fw
        if fw.mode != self._mode:
            self.events.append({"t_s": t, "mode": MODE_NAMES.get(fw.mode, str(fw.mode))})
            self.send_gcs(StatusText(int(Severity.CRITICAL if fw.mode >= 2 else
                                         Severity.WARNING),
                                     f"MODE {MODE_NAMES.get(fw.mode)} t={t:.2f}s"))
            self._mode = fw.mode
        if fw.failsafe != self._fs:
            from subeps.firmware_py.io import FAILSAFE_NAMES

            names = [n for b, n in FAILSAFE_NAMES.items() if fw.failsafe & b]
            self.events.append({"t_s": t, "failsafe": names})
            self.send_gcs(StatusText(int(Severity.WARNING),
                                     f"FAILSAFE {','.join(names) or 'clear'} t={t:.2f}s"))
            self._fs = fw.failsafe
        ov = fw.eps.override if fw.eps is not None else None
        if ov is not None and ov.state != self._override:
            from subeps.firmware_py.override import STATE_NAMES

            if ov.state == 0 and ov.expiries + ov.lapsed > self._override_ends:
                why = "expired" if self._override == 2 else "arm lapsed"
                self.events.append({"t_s": t, "eps_override": f"EPS override {why}"})
                self.send_gcs(StatusText(int(Severity.WARNING),
                                         f"EPS override {why} t={t:.2f}s"))
            self.events.append({"t_s": t, "eps_override_state": STATE_NAMES[ov.state]})
            self._override = ov.state
            self._override_ends = ov.expiries + ov.lapsed
        n = self._tick_no
        if f.hp_air_bar < self.min_hp_air_bar:
            self.min_hp_air_bar = f.hp_air_bar
        if n % self._hb_every == 0:
            self.send_gcs(Heartbeat(MAV_TYPE_SUBMARINE,
                                    int(_CONTROL_MODE.get(fw.mode, ControlMode.SAFE)), 4))
            c = fw.cmd
            self.send_gcs(BallastStatus(int(round(t * 1e6)), f.mbt_fwd_water_frac,
                                        f.mbt_aft_water_frac, f.hp_air_bar, float(c[4]),
                                        float(c[5]), float(c[6]), float(c[7]), f.flood_alarm))
        if n % self._tm_every == 0:
            self.telemetry(f)
        eps = fw.eps
        st = eps.status.tolist() if eps is not None else [math.nan] * len(_eps_fields())
        row = (t, fw.mode, fw.failsafe, *fw.orders.tolist(), *fw.cmd.tolist(), *st)
        self.last_row = row
        self.n_rows += 1
        if self._csv is None:
            self.rows.append(row)
            return
        self._csv.writerow(_fmt_row(row))
        if self.n_rows % self._flush_every == 0:
            self._log.flush()
            self.write_summary()

    # ---- reports ------------------------------------------------------------------------------
    def summary(self) -> dict:
        fw = self.fw
        eps = fw.eps
        return {"eps": self.eps_note, "ticks": fw.ticks, "counters": _jsonable(fw.counters()),
                "eps_interventions": eps.interventions() if eps is not None else 0,
                "events": self.events, "orders_received": self.orders_received,
                "order_timeouts": self.order_timeouts, "loop_errors": self.errors,
                "min_hp_air_bar": (self.min_hp_air_bar if math.isfinite(self.min_hp_air_bar)
                                   else None),
                "realtime": not self.sc.lockstep,
                "tick_jitter_us": _jsonable(percentiles_us(self.tick_jitter_s)),
                "tick_overruns": self.overruns,
                "duplicate_frames": self.duplicate_frames,
                "reordered_frames": self.reordered_frames, "lost_ticks": self.lost_ticks,
                "hil_rejected": dict(self.hil.stats.rejected),
                "gcs_rejected": dict(self.gcs.stats.rejected) if self.gcs else {},
                "gcs_signing": self.sc.signing_key_path is not None}

    def csv_head(self) -> tuple[str, ...]:
        return ("t_s", "mode", "failsafe", "order_depth_m", "order_speed_mps",
                "order_heading_rad", "order_pitch_rad", *self.cmd_fields,
                *(f"eps_{n}" for n in _eps_fields()))

    def open_logs(self, out: Path) -> None:
        """Write ``firmware.csv`` and ``firmware_summary.json`` into ``out`` as the run goes."""
        out.mkdir(parents=True, exist_ok=True)
        self._out = out
        self._log = open(out / "firmware.csv", "w", newline="")  # noqa: SIM115 - see write
        self._csv = csv.writer(self._log)
        self._csv.writerow(self.csv_head())
        self._log.flush()
        self.write_summary()

    def write_summary(self) -> None:
        """Atomically replace ``firmware_summary.json`` (temp file + os.replace)."""
        if self._out is None:
            return
        path = self._out / "firmware_summary.json"
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.summary(), indent=2) + "\n")
        os.replace(tmp, path)

    def write(self, out: Path) -> None:
        """End of run: close the live logs (or write the in-memory ones) and the summary."""
        if self._log is not None:
            self._log.close()
            self._log = self._csv = None
            self.write_summary()
            return
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "firmware.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(self.csv_head())
            for r in self.rows:
                w.writerow(_fmt_row(r))
        self._out = out
        self.write_summary()


def _override_kind(value) -> int:
    """The SUBEPS_EPS_OVERRIDE value of an order (ICD int, or a scenario's "engage"/"release")."""
    if isinstance(value, str):
        return EPS_OVERRIDE_REQUESTS.get(value, -1)
    return int(value)


def _fmt_row(row) -> list:
    return [f"{v:.6g}" if isinstance(v, float) else v for v in row]


def _eps_fields() -> tuple[str, ...]:
    try:
        from subeps.firmware_py.eps import STATUS_FIELDS
    except ImportError:
        return ()
    return STATUS_FIELDS


def _set_order_cmd() -> int:
    from subeps.hil.icd.generated import subeps_dialect as mav

    return int(getattr(mav, MAV_CMD_SUBEPS_SET_ORDER_NAME))


def _jsonable(d):
    if isinstance(d, dict):
        return {k: _jsonable(v) for k, v in d.items()}
    if isinstance(d, float) and not math.isfinite(d):
        return None
    return d


def warm_up(sc: Scenario) -> None:
    """Tick a throwaway firmware once so JIT compilation happens before the plant starts."""
    from subeps.firmware_py.firmware import Firmware

    fw = Firmware(sc.vehicle, sc.rate_hz)
    sensor = np.array([sc.depth_m, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sc.speed_kn * 0.514444,
                       60.0])
    for k in range(2):
        fw.tick(k * sc.dt, sensor, k * sc.dt, np.zeros(3))


def lockstep_idle_s(reply_timeout_s: float = REPLY_TIMEOUT_S) -> float:
    """Lockstep silence after which the plant is taken as lost: well over one plant reply
    timeout (one lost frame either way is exactly that long a gap), at least 1 s."""
    return max(2.5 * reply_timeout_s, 1.0)


def serve(node: FirmwareNode, steps: int, idle_heartbeat: bool = False,
          reply_timeout_s: float = REPLY_TIMEOUT_S) -> int:
    """Answer sensor frames until step ``steps - 1``; with the plant silent, fail safe.

    Each seq is ticked once (a frame with seq <= the last is a duplicate or a late reorder:
    skipped and counted). After :func:`lockstep_idle_s` of silence the firmware ticks on its own
    clock with the last frame (stale → safe state) for :data:`LOST_RUN_S`, then returns 3.
    """
    hil, dt = node.hil, node.sc.dt
    idle_s = lockstep_idle_s(reply_timeout_s)
    started = False
    last_rx = time.monotonic()
    last_hb = 0.0
    last: SensorFrame | None = None
    lost_since = math.nan        # wall time the own-clock ticking began
    lost_now = -math.inf         # the firmware's own clock while (and after) the plant is lost
    lost_i = 0
    while node.last_seq < steps - 1:
        timeout = 0.2
        if not math.isnan(lost_since):
            timeout = max(lost_since + (lost_i + 1) * dt - time.monotonic(), 0.0)
        msg = hil.recv(timeout)
        now = time.monotonic()
        if isinstance(msg, SensorFrame):
            if msg.seq <= node.last_seq:
                node.duplicate_frames += 1
                continue
            started, last_rx, last = True, now, msg
            if math.isnan(lost_since) and lost_now == -math.inf:
                node.on_sensor(msg)
            else:                     # back after a loss: tick at max(frame time, own clock)
                lost_since = math.nan
                t = msg.time_usec * 1e-6
                node.on_sensor(msg, now_s=max(t, lost_now), tick=msg.seq, seq=msg.seq)
                if t >= lost_now:
                    lost_now = -math.inf
            continue
        if not started:
            node.poll_gcs(0.0)
            if idle_heartbeat and now - last_hb >= 1.0:
                node.send_gcs(Heartbeat(MAV_TYPE_SUBMARINE, int(ControlMode.SAFE), 3))
                last_hb = now
            if now - last_rx > FIRST_FRAME_WAIT_S:
                return 3
            continue
        if now - last_rx <= idle_s:
            continue
        if math.isnan(lost_since):            # the plant is lost: own clock from here
            lost_since, lost_i = now, 0
            lost_now = max(lost_now, last.time_usec * 1e-6)
        if now - last_rx > idle_s + LOST_RUN_S:
            return 3
        if now >= lost_since + (lost_i + 1) * dt:
            lost_i += 1
            lost_now += dt
            node.lost_ticks += 1
            gate, node.gate = node.gate, False    # no order gate without the plant
            node.on_sensor(last, now_s=lost_now, tick=last.seq + lost_i, seq=last.seq)
            node.gate = gate
    return 0


def serve_realtime(node: FirmwareNode, steps: int) -> int:
    """Tick at the scenario rate on this process's clock until the plant's last frame is in.

    The schedule is absolute (tick i at ``t_first + (i + RT_PHASE)·dt``); a tick that starts
    more than a period late counts an overrun and the schedule skips to the current slot.
    Without frames it keeps ticking on the last one (stale sensors → the safe state) until its
    clock passes the run's end + :data:`RT_END_GRACE_S` (then returns 3), wall-bounded.
    """
    hil, dt = node.hil, node.sc.dt
    mono = time.monotonic
    deadline = mono() + FIRST_FRAME_WAIT_S
    frame = None
    while frame is None:
        msg = hil.recv(0.2)
        if isinstance(msg, SensorFrame):
            frame = msg
        elif mono() > deadline:
            return 3
        else:
            node.poll_gcs(0.0)
    t_first = mono()
    clock0 = frame.time_usec * 1e-6          # the plant's clock at t_first
    end_s = steps * dt + RT_END_GRACE_S
    wall_end = t_first + steps * dt + RT_OVERALL_GRACE_S
    jitter = np.full(2 * steps + 200, np.nan)
    i = 0
    while node.last_seq < steps - 1:
        ideal = t_first + (i + RT_PHASE) * dt
        rem = ideal - mono()
        if rem > RT_SPIN_S:
            time.sleep(rem - RT_SPIN_S)
        while mono() < ideal:
            pass
        begin = mono()
        if i < jitter.size:
            jitter[i] = begin - ideal
        for msg in hil.drain():
            if isinstance(msg, SensorFrame):
                if msg.seq > frame.seq:
                    frame = msg
                elif msg.seq == frame.seq:
                    node.duplicate_frames += 1
                else:
                    node.reordered_frames += 1
        now_s = clock0 + (begin - t_first)
        node.tick_jitter_s = jitter[: min(i + 1, jitter.size)]
        node.on_sensor(frame, now_s=now_s, tick=i)
        i += 1
        late = mono() - (t_first + (i + RT_PHASE) * dt)
        if late > dt:
            node.overruns += 1
            i += int(late / dt)
        if now_s > end_s or mono() > wall_end:
            return 3
    node.tick_jitter_s = jitter[: min(i, jitter.size)]
    return 0


def gcs_signing(sc: Scenario):
    """The GCS link's MAVLink 2 signing (sign outgoing, require incoming), or None."""
    path = sc.signing_key_path
    if path is None:
        return None
    from subeps.hil.icd.mavlink_wire import SigningConfig

    return SigningConfig.from_key_file(path, sign_outgoing=True, require_signed=True)


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host or "127.0.0.1", int(port)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="scenario TOML (path or bundled name)")
    p.add_argument("--link", choices=("mavlink", "can"), default=None)
    p.add_argument("--port", type=int, default=0, help="HIL UDP port to bind (mavlink)")
    p.add_argument("--interface", default="", help="python-can interface (can)")
    p.add_argument("--channel", default="", help="CAN channel, e.g. 127.0.0.1:PORT")
    p.add_argument("--gcs-port", type=int, default=0, help="GCS UDP port to bind")
    p.add_argument("--gcs-peer", default=None, help="send GCS traffic to HOST:PORT (MAVProxy)")
    p.add_argument("--no-gate", action="store_true", help="do not hold for scheduled orders")
    p.add_argument("--idle-heartbeat", action="store_true",
                   help="send HEARTBEAT each wall second before the plant starts")
    p.add_argument("--out", default="runs/firmware", help="folder for logs and summaries")
    p.add_argument("--reply-timeout", type=float, default=REPLY_TIMEOUT_S,
                   help="the plant's lockstep reply timeout; sets the idle timeout "
                   "(default %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    from subeps.hil.links.mavlink_udp import MavlinkUdpLink

    sc = load_scenario(args.scenario).with_link(args.link)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tlog = SimClockTlog(out / "firmware.tlog")
    if sc.link == "mavlink":
        hil: Link = MavlinkUdpLink(bind=("127.0.0.1", args.port), system_id=1, component_id=1,
                                   pin_peer=True,
                                   tlog=tlog)
        hil_port = hil.address[1]
    else:
        from subeps.hil.links.can_bus import LOOPBACK_INTERFACE, CanLink

        hil = CanLink.open(args.interface or LOOPBACK_INTERFACE, args.channel,
                           log=out / "firmware_can.log")
        hil_port = 0
    peer = _address(args.gcs_peer) if args.gcs_peer else None
    gcs = MavlinkUdpLink(bind=("127.0.0.1", args.gcs_port), peer=peer, system_id=1,
                         component_id=1, target=(255, 190), signing=gcs_signing(sc),
                         tlog=tlog)
    node = FirmwareNode(sc, hil, gcs, tlog, gate_orders=not args.no_gate)
    node.open_logs(out)
    warm_up(sc)
    # everything built so far lives for the whole run: move it out of the collector's sight so
    # collections stay short (the tick itself allocates nothing; the I/O around it does)
    gc.collect()
    gc.freeze()
    print(f"READY hil={hil_port} gcs={gcs.address[1]} {node.eps_note}", flush=True)
    try:
        if sc.lockstep:
            rc = serve(node, sc.steps, args.idle_heartbeat, args.reply_timeout)
        else:
            rc = serve_realtime(node, sc.steps)
    except KeyboardInterrupt:
        rc = 130
    finally:
        node.write(out)
        hil.close()
        gcs.close()
        tlog.close()
    print(f"DONE rc={rc} ticks={node.fw.ticks}", flush=True)
    return rc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m subeps.hil.firmware_process", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return run_cli(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
