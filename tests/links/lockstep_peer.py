"""Firmware stand-in for the two-process lockstep tests: answers sensor frame k with actuator
frame k, its commands a fixed function of the frame, until step ``count - 1``.

Run: ``python tests/links/lockstep_peer.py mavlink --count N`` (prints ``READY <port>``) or
``python tests/links/lockstep_peer.py can --interface I --channel C --count N`` (``READY``).
Exits 0 after the last step, 2 if a frame is more than ``--timeout`` seconds late.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from subeps.hil.icd.messages import ActuatorFrame, SensorFrame  # noqa: E402
from subeps.hil.links.base import Link  # noqa: E402


def answer(frame: SensorFrame) -> ActuatorFrame:
    """Deterministic commands for a sensor frame (checked by the test on the plant side)."""
    return ActuatorFrame(
        seq=frame.seq,
        time_usec=frame.time_usec,
        stern_plane_cmd_rad=-0.5 * frame.pitch_rad,
        sail_plane_cmd_rad=0.001 * (frame.depth_m - 100.0),
        rudder_cmd_rad=-0.1 * frame.yaw_rad,
        rpm_cmd=10.0 * frame.speed_mps,
        blow_fwd=1.0 if frame.depth_m > 250.0 else 0.0,
    )


def serve(link: Link, count: int, timeout_s: float) -> int:
    while True:
        msg = link.recv(timeout_s)
        if msg is None:
            print(f"TIMEOUT stats={link.stats}", flush=True)
            return 2
        if isinstance(msg, SensorFrame):
            link.send(answer(msg))
            if msg.seq >= count - 1:
                print(f"DONE rejected={dict(link.stats.rejected)}", flush=True)
                return 0


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("backend", choices=["mavlink", "can"])
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--timeout", type=float, default=5.0)
    parser.add_argument("--interface", default="subeps_loopback")
    parser.add_argument("--channel", default="")
    args = parser.parse_args()
    if args.backend == "mavlink":
        from subeps.hil.links.mavlink_udp import MavlinkUdpLink

        link: Link = MavlinkUdpLink(system_id=1, component_id=1)
        print(f"READY {link.address[1]}", flush=True)
    else:
        from subeps.hil.links.can_bus import CanLink

        link = CanLink.open(args.interface, args.channel)
        print("READY", flush=True)
    with link:
        return serve(link, args.count, args.timeout)


if __name__ == "__main__":
    raise SystemExit(main())
