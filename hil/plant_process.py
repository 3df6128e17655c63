"""The plant process: the boat of :mod:`subeps.hil.plant` on a link, lockstep or real time.

Each step k the plant measures and sends ``SensorFrame(seq=k, time_usec=k·dt)``, and in
**lockstep** waits for ``ActuatorFrame`` k (older frames are discarded) before integrating one
RK4 step of dt = 1/rate_hz. In **real time** it paces steps with ``time.monotonic()`` and uses
the newest actuator frame that has arrived. Faults, stale-command hold and link losses are the
:class:`~subeps.hil.plant.Plant`'s (in lockstep a lost link still stamps frames, with every
validity bit cleared, and discards the replies; in real time nothing is sent).

Logs as the run goes: the truth of every step (every state and applied input) goes to the
record file ``plant_truth.bin`` (:mod:`subeps.hil.records`, flushed once per simulated second,
:data:`FLUSH_EVERY_S`); a ``kill -9`` loses at most the last second and memory does not grow
with the run. ``plant.csv`` is written from it at the end, for people and other tools.

Timing (``plant_stats.json``): in lockstep ``rtt_us`` is the round trip measured here, from
sending SensorFrame k until ActuatorFrame k arrives (p50 / p99 / max over the run).

Stdout: ``END steps=N`` once the last step is done (the ground station stops the firmware
then), ``DONE {counters}`` once the logs are written.

Run: ``python -m subeps.hil.plant_process --scenario FILE --link mavlink --port P`` (the
firmware's HIL port) or ``--link can --channel 127.0.0.1:PORT`` (a :class:`LoopbackHub`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from subeps.hil.icd.messages import ActuatorFrame
from subeps.hil.links.base import Link
from subeps.hil.plant import Plant
from subeps.hil.records import TRUTH, RecordWriter, read_records, write_csv
from subeps.hil.scenario import Scenario, load_scenario

REPLY_TIMEOUT_S = 2.0      # lockstep: wait per actuator frame (the firmware's idle timeout agrees)
FLUSH_EVERY_S = 1.0        # simulated seconds between log flushes


class PlantLog:
    """The plant's truth, row by row, to ``plant_truth.bin``; ``plant.csv`` from it at close."""

    def __init__(self, out: Path, plant: Plant) -> None:
        self.out = out
        self.records = RecordWriter(out / f"{TRUTH}.bin", plant.truth_row(0, False).dtype)
        self.every = max(1, int(round(FLUSH_EVERY_S * plant.sc.rate_hz)))

    def write(self, row: np.ndarray) -> None:
        self.records.append(row)
        if self.records.rows % self.every == 0:
            self.records.flush()

    def close(self) -> None:
        self.records.close()
        write_csv(self.out / "plant.csv", read_records(self.records.path))


def wait_for(link: Link, k: int, timeout_s: float) -> ActuatorFrame | None:
    """The actuator frame with seq k, discarding older ones; None after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        msg = link.recv(max(deadline - time.monotonic(), 0.0))
        if msg is None:
            return None
        if isinstance(msg, ActuatorFrame) and msg.seq == k:
            return msg


def newest(link: Link) -> ActuatorFrame | None:
    got = None
    for msg in link.drain():
        if isinstance(msg, ActuatorFrame):
            got = msg
    return got


def percentiles_us(seconds: np.ndarray) -> dict:
    """p50 / p99 / max in µs of the finite entries (NaN for none) and their count."""
    v = seconds[np.isfinite(seconds)] * 1e6
    if v.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max()), "n": int(v.size)}


def run_plant(sc: Scenario, link: Link, out: Path | None = None,
              reply_timeout_s: float = REPLY_TIMEOUT_S,
              on_end: Callable[[int], None] | None = None) -> dict:
    """Fly the scenario against a firmware on ``link``; returns the plant's counters.

    ``on_end(steps)`` is called as soon as the last step is done, before the logs are closed
    (writing ``plant.csv`` of a long run takes seconds, during which a firmware waiting for
    frames would take the plant as lost).
    """
    plant = Plant(sc)
    log = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        log = PlantLog(out, plant)
    rtt = np.full(sc.steps, np.nan)
    perf = time.perf_counter
    start = time.monotonic()
    error = ""
    steps = 0
    try:
        for k in range(sc.steps):
            t = plant.time_s(k)
            plant.apply_faults(t)
            frame = plant.sensor_frame(k)
            if sc.lockstep:
                t0 = perf()
                link.send(frame)
                act = wait_for(link, k, reply_timeout_s)
                if act is not None:
                    rtt[k] = perf() - t0
            else:
                if not plant.link_lost(t):          # a real link loss: nothing goes out
                    link.send(frame)
                time.sleep(max(start + (k + 1) * plant.dt - time.monotonic(), 0.0))
                act = newest(link)
            stale = plant.command(k, act)
            if log is not None:
                log.write(plant.truth_row(k, stale))
            steps += 1
            plant.step()
    except Exception as e:  # noqa: BLE001 - report, do not die silently
        error = f"{type(e).__name__}: {e}"
    finally:
        if on_end is not None:
            on_end(steps)
        if log is not None:
            log.close()
    wall = time.monotonic() - start
    stats = {"steps": steps, "stale_steps": plant.stale_steps,
             "lost_frames": plant.lost_frames, "wall_s": wall,
             "realtime_factor": (steps * plant.dt / wall) if wall > 0 else math.inf,
             "rtt_us": percentiles_us(rtt),
             "tx": link.stats.tx, "rx": link.stats.rx,
             "rejected": dict(link.stats.rejected), "error": error}
    if out is not None:
        (out / "plant_stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    return stats


def open_link(args: argparse.Namespace, link: str) -> Link:
    """The plant's end of ``link`` (the scenario's, unless ``--link`` overrides it)."""
    if link == "mavlink":
        from subeps.hil.links.mavlink_udp import MavlinkUdpLink

        return MavlinkUdpLink(peer=("127.0.0.1", args.port), system_id=2, component_id=1,
                              pin_peer=True)
    from subeps.hil.links.can_bus import LOOPBACK_INTERFACE, CanLink

    return CanLink.open(args.interface or LOOPBACK_INTERFACE, args.channel)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="scenario TOML (path or bundled name)")
    p.add_argument("--link", choices=("mavlink", "can"), default=None,
                   help="the HIL link (default: the scenario's)")
    p.add_argument("--port", type=int, default=14560, help="firmware HIL UDP port (mavlink)")
    p.add_argument("--interface", default="", help="python-can interface (can)")
    p.add_argument("--channel", default="", help="CAN channel, e.g. 127.0.0.1:PORT")
    p.add_argument("--out", default=None, help="folder for plant.csv / plant_stats.json")
    p.add_argument("--realtime", action="store_true", help="pace with the wall clock")
    p.add_argument("--reply-timeout", type=float, default=REPLY_TIMEOUT_S,
                   help="lockstep: seconds to wait for each actuator frame (default %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario).with_link(args.link)
    if args.realtime:
        from dataclasses import replace

        sc = replace(sc, lockstep=False)
    with open_link(args, sc.link) as link:
        stats = run_plant(sc, link, Path(args.out) if args.out else None, args.reply_timeout,
                          on_end=lambda steps: print(f"END steps={steps}", flush=True))
    print("DONE " + json.dumps(stats), flush=True)
    return 1 if stats["error"] else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m subeps.hil.plant_process", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return run_cli(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
