"""The firmware process: :class:`~subeps.firmware_py.firmware.Firmware` between a HIL link and a
ground-station (GCS) port, configured like a firmware on a boat — vehicle, rate, EPS on or off,
links — and knowing no scenario.

Per sensor frame k (outside the tick) the orders due are applied (:class:`OrderQueue`: each
order applies from the simulated time it is stamped with), the firmware ticks at
``now = time_usec`` (the plant's clock in lockstep) and ``ActuatorFrame`` k goes back (seq and
time echoed). The GCS side is MAVLink over UDP (:mod:`subeps.hil.firmware_node`): HEARTBEAT
(MAV_TYPE_SUBMARINE) every simulated second, ATTITUDE + VFR_HUD and SUBEPS_EPS_STATUS at
10 Hz, SUBEPS_BALLAST_STATUS at 1 Hz, STATUSTEXT on every transition, COMMAND_LONG orders in
(acknowledged with COMMAND_ACK once queued). A ground station such as MAVProxy can fly it:
unstamped orders apply at once. With ``--gcs-signing-key`` the GCS link signs what it sends and
accepts only validly signed frames (rejects counted by reason); only then is an EPS override
request authenticated.

Real time (``--realtime``): the firmware ticks on its own clock, a fixed period paced with
``time.monotonic()`` (sleep, then a short spin), phase-locked to the first sensor frame; each
tick takes the newest frame, or the last one again, so a link loss makes the sensors stale and
the firmware enters its failsafe. ``tick_jitter_us`` goes into ``firmware_summary.json``.

Timing (``--budget``): the probe is on and every tick is counted against the vehicle's timing
budget (:mod:`subeps.firmware_py.timing`; per-stage and whole-tick overruns, p50 / p99 / max per
stage, in ``firmware_summary.json`` under ``timing``; a ``slow tick`` STATUSTEXT when the tick
exceeds its share of the period, rate-limited). Default ``auto``: on in real-time runs with
``firmware_py/data/budget_<vehicle>.toml`` (a rate that file has no budget for is said on
stderr and runs uncounted), off in lockstep; ``off``; or a budget file (refused if malformed).

Lockstep, plant silent: the plant waits ``--reply-timeout`` (2 s) per missing actuator frame, so
silence up to that long is a lost frame; after :func:`lockstep_idle_s` of silence the plant is
taken as lost and the firmware ticks on its own clock from the last frame's time (stale sensors
→ the safe state after 0.5 s); a returning frame is ticked at max(its time, the own clock) and
lockstep resumes; after :data:`LOST_RUN_S` more wall seconds of silence the process exits (rc 3).
Frames with seq ≤ the last are duplicates or late reorders: skipped and counted.

The process runs until SIGTERM / SIGINT (rc 0), ``--steps`` ticks, or a lost plant (rc 3).
Logs (``--out``): ``firmware_log.bin`` + ``firmware.csv`` (the firmware's log record per tick),
``firmware_summary.json`` (rewritten atomically each simulated second), ``firmware.tlog``
(everything on MAVLink, stamped with simulated time) or ``firmware_can.log``.

Run: ``python -m subeps.hil.firmware_process --vehicle suboff70 --rate 20 --eps on
--link mavlink [--gcs-port P | --gcs-peer HOST:PORT] --out DIR``; prints
``READY hil=<port> gcs=<port> EPS on``.
"""

from __future__ import annotations

import argparse
import gc
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from subeps.firmware_py.signals import ControlMode
from subeps.hil.firmware_node import MAV_TYPE_SUBMARINE, FirmwareLog, FirmwareNode
from subeps.hil.icd.messages import Heartbeat, SensorFrame
from subeps.hil.links.tlog import TlogWriter
from subeps.hil.plant_process import REPLY_TIMEOUT_S

FIRST_FRAME_WAIT_S = 30.0
LOST_RUN_S = 5.0        # lockstep: wall seconds of own-clock (safe state) ticking before exit
RT_PHASE = 0.1          # real time: ticks run this fraction of a period after frame arrival
RT_SPIN_S = 0.0005      # real time: sleep until this long before a tick, then spin
RT_IDLE_S = 30.0        # real time: wall seconds without any frame before the process exits


class SimClockTlog(TlogWriter):
    """A .tlog whose records are stamped with the simulated time in ``now_usec``."""

    now_usec = 0

    def write(self, frame: bytes, time_usec: int | None = None) -> None:
        super().write(frame, self.now_usec if time_usec is None else time_usec)


class Stop:
    """Set by SIGTERM / SIGINT: the serve loops end at the next frame.

    After the first request a repeated SIGTERM is ignored: the process is already closing its
    logs, and Python restores the default disposition of its own handlers while it shuts down,
    so a second SIGTERM then would kill it mid-exit (rc -15) instead of letting it finish.
    """

    requested = False

    @classmethod
    def install(cls) -> None:
        def handler(signum, frame):
            cls.requested = True
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)


def lockstep_idle_s(reply_timeout_s: float = REPLY_TIMEOUT_S) -> float:
    """Lockstep silence after which the plant is taken as lost: well over one plant reply
    timeout (one lost frame either way is exactly that long a gap), at least 1 s."""
    return max(2.5 * reply_timeout_s, 1.0)


def serve(node: FirmwareNode, max_steps: int | None = None, idle_heartbeat: bool = False,
          reply_timeout_s: float = REPLY_TIMEOUT_S, tlog: SimClockTlog | None = None) -> int:
    """Answer sensor frames in lockstep until stopped; with the plant silent, fail safe."""
    hil, dt = node.hil, node.fw.dt
    idle_s = lockstep_idle_s(reply_timeout_s)
    started = False
    last_rx = time.monotonic()
    last_hb = 0.0
    last: SensorFrame | None = None
    lost_since = math.nan        # wall time the own-clock ticking began
    lost_now = -math.inf         # the firmware's own clock while (and after) the plant is lost
    lost_i = 0
    ticks = 0
    while not Stop.requested and (max_steps is None or ticks < max_steps):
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
            if tlog is not None:
                tlog.now_usec = msg.time_usec
            ticks += 1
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
            if tlog is not None:
                tlog.now_usec = int(round(lost_now * 1e6))
            node.on_sensor(last, now_s=lost_now, tick=last.seq + lost_i, seq=last.seq)
    return 0


def serve_realtime(node: FirmwareNode, max_steps: int | None = None,
                   tlog: SimClockTlog | None = None) -> int:
    """Tick at the firmware's rate on this process's clock until stopped.

    The schedule is absolute (tick i at ``t_first + (i + RT_PHASE)·dt``); a tick that starts
    more than a period late counts an overrun and the schedule skips to the current slot.
    Without frames it keeps ticking on the last one (stale sensors → the safe state); after
    :data:`RT_IDLE_S` of wall time without any frame it returns 3.
    """
    hil, dt = node.hil, node.fw.dt
    mono = time.monotonic
    deadline = mono() + FIRST_FRAME_WAIT_S
    frame = None
    while frame is None:
        if Stop.requested:
            return 0
        msg = hil.recv(0.2)
        if isinstance(msg, SensorFrame):
            frame = msg
        elif mono() > deadline:
            return 3
        else:
            node.poll_gcs(0.0)
    t_first = mono()
    clock0 = frame.time_usec * 1e-6          # the plant's clock at t_first
    last_rx = t_first
    jitter = np.full(200_000, np.nan)
    i = 0
    while not Stop.requested and (max_steps is None or i < max_steps):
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
                last_rx = begin
                if msg.seq > frame.seq:
                    frame = msg
                elif msg.seq == frame.seq:
                    node.duplicate_frames += 1
                else:
                    node.reordered_frames += 1
        now_s = clock0 + (begin - t_first)
        if tlog is not None:
            tlog.now_usec = int(round(now_s * 1e6))
        node.tick_jitter_s = jitter[: min(i + 1, jitter.size)]
        node.on_sensor(frame, now_s=now_s, tick=i)
        i += 1
        late = mono() - (t_first + (i + RT_PHASE) * dt)
        if late > dt:
            node.overruns += 1
            i += int(late / dt)
        if begin - last_rx > RT_IDLE_S:
            return 3
    node.tick_jitter_s = jitter[: min(i, jitter.size)]
    return 0


def gcs_signing(key_path: str | Path | None):
    """The GCS link's MAVLink 2 signing (sign outgoing, require incoming), or None."""
    if not key_path:
        return None
    from subeps.hil.icd.mavlink_wire import SigningConfig

    return SigningConfig.from_key_file(key_path, sign_outgoing=True, require_signed=True)


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    return host or "127.0.0.1", int(port)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", default="suboff70", help="vehicle (its firmware data files)")
    p.add_argument("--rate", type=float, default=20.0, help="tick rate [Hz]")
    p.add_argument("--eps", choices=("on", "off"), default="on",
                   help="envelope protection (on: the firmware refuses to start without it)")
    p.add_argument("--soe", default=None,
                   help="SOE table the EPS loads (default: the vehicle's shipped table)")
    p.add_argument("--link", choices=("mavlink", "can"), default="mavlink")
    p.add_argument("--port", type=int, default=0, help="HIL UDP port to bind (mavlink)")
    p.add_argument("--interface", default="", help="python-can interface (can)")
    p.add_argument("--channel", default="", help="CAN channel, e.g. 127.0.0.1:PORT")
    p.add_argument("--gcs-port", type=int, default=0, help="GCS UDP port to bind")
    p.add_argument("--gcs-peer", default=None, help="send GCS traffic to HOST:PORT (MAVProxy)")
    p.add_argument("--gcs-signing-key", default=None,
                   help="key file: sign the GCS link and accept only signed frames")
    p.add_argument("--realtime", action="store_true", help="tick on this process's clock")
    p.add_argument("--steps", type=int, default=None, help="stop after this many ticks")
    p.add_argument("--idle-heartbeat", action="store_true",
                   help="send HEARTBEAT each wall second before the plant starts")
    p.add_argument("--out", default="runs/firmware", help="folder for logs and summaries")
    p.add_argument("--budget", default="auto",
                   help="timing budget: auto (the vehicle's, in real-time runs), off, or FILE")
    p.add_argument("--reply-timeout", type=float, default=REPLY_TIMEOUT_S,
                   help="the plant's lockstep reply timeout; sets the idle timeout "
                   "(default %(default)s)")


def timing_monitor(fw, budget: str, realtime: bool):
    """The overrun counting asked for by ``--budget`` (None: off); a malformed file raises."""
    from subeps.firmware_py.timing import BudgetError, Monitor, budget_path, load_budget

    if budget == "off" or (budget == "auto" and not realtime):
        return None
    if budget == "auto":
        try:
            b = load_budget(fw.vehicle, fw.rate_hz, budget_path(fw.vehicle))
        except BudgetError as e:
            print(f"firmware: no timing budget, overruns not counted: {e}", file=sys.stderr,
                  flush=True)
            return None
    else:
        b = load_budget(fw.vehicle, fw.rate_hz, budget)
    print(f"firmware: timing budget {b.file} at {b.rate_hz:g} Hz: tick {b.tick_us:g} us",
          file=sys.stderr, flush=True)
    return Monitor(b, fw.s["probe"])


def run_cli(args: argparse.Namespace) -> int:
    from subeps.firmware_py.firmware import Firmware
    from subeps.firmware_py.record import ParameterError
    from subeps.hil.links.mavlink_udp import MavlinkUdpLink

    try:
        fw = Firmware(args.vehicle, args.rate, eps=args.eps == "on",
                      **({"soe_path": Path(args.soe)} if args.soe else {}))
        monitor = timing_monitor(fw, getattr(args, "budget", "auto"), args.realtime)
    except (ParameterError, OSError, KeyError, ValueError) as e:
        print(f"firmware: cannot start: {e}", file=sys.stderr, flush=True)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tlog = SimClockTlog(out / "firmware.tlog")
    if args.link == "mavlink":
        hil = MavlinkUdpLink(bind=("127.0.0.1", args.port), system_id=1, component_id=1,
                             pin_peer=True, tlog=tlog)
        hil_port = hil.address[1]
    else:
        from subeps.hil.links.can_bus import LOOPBACK_INTERFACE, CanLink

        hil = CanLink.open(args.interface or LOOPBACK_INTERFACE, args.channel,
                           log=out / "firmware_can.log")
        hil_port = 0
    peer = _address(args.gcs_peer) if args.gcs_peer else None
    signing = gcs_signing(args.gcs_signing_key)
    gcs = MavlinkUdpLink(bind=("127.0.0.1", args.gcs_port), peer=peer, system_id=1,
                         component_id=1, target=(255, 190), signing=signing, tlog=tlog)
    note = fw.eps_note
    node = FirmwareNode(fw, hil, gcs, FirmwareLog(out, fw.rate_hz), lockstep=not args.realtime,
                        gcs_authenticated=signing is not None, eps_note=note, timing=monitor)
    # everything built so far lives for the whole run: move it out of the collector's sight so
    # collections stay short (the tick itself allocates nothing; the I/O around it does)
    gc.collect()
    gc.freeze()
    Stop.install()
    print(f"READY hil={hil_port} gcs={gcs.address[1]} {note}", flush=True)
    try:
        if args.realtime:
            rc = serve_realtime(node, args.steps, tlog)
        else:
            rc = serve(node, args.steps, args.idle_heartbeat, args.reply_timeout, tlog)
    except KeyboardInterrupt:
        rc = 0
    finally:
        node.close()
        hil.close()
        gcs.close()
        tlog.close()
    print(f"DONE rc={rc} ticks={fw.ticks}", flush=True)
    return rc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m subeps.hil.firmware_process", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return run_cli(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
