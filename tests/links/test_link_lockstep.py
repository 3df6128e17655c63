"""Two processes in lockstep: the plant (this process) sends sensor frame k and waits for
actuator frame k from a firmware stand-in (``lockstep_peer.py``) — 200 steps, no loss, in order.
"""

from __future__ import annotations

import importlib.util
import os
import selectors
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from icd_samples import sensor

from subeps.hil.icd.messages import ActuatorFrame
from subeps.hil.links.base import Link
from subeps.hil.links.can_bus import LOOPBACK_INTERFACE, CanLink
from subeps.hil.links.can_loopback import LoopbackHub
from subeps.hil.links.mavlink_udp import MavlinkUdpLink

PEER = Path(__file__).with_name("lockstep_peer.py")
ROOT = Path(__file__).resolve().parents[2]
STEPS = 200
_spec = importlib.util.spec_from_file_location("lockstep_peer", PEER)
assert _spec is not None and _spec.loader is not None
peer_module = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(peer_module)


def read_line(proc: subprocess.Popen[str], timeout_s: float) -> str:
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)  # type: ignore[arg-type]
        if not sel.select(timeout_s):
            raise TimeoutError("peer said nothing")
    return proc.stdout.readline().strip()  # type: ignore[union-attr]


@contextmanager
def peer(*args: str) -> Iterator[tuple[subprocess.Popen[str], str]]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, str(PEER), *args, "--count", str(STEPS)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        ready = read_line(proc, 20.0)
        assert ready.startswith("READY"), ready
        yield proc, ready
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=5)


def run_lockstep(plant: Link, proc: subprocess.Popen[str]) -> None:
    answered = []
    for k in range(STEPS):
        frame = sensor(k, depth_m=100.0 + k, pitch_rad=0.001 * (k % 50), speed_mps=4.0 + 0.01 * k)
        plant.send(frame)
        reply = plant.recv(2.0)
        assert isinstance(reply, ActuatorFrame), (k, reply, plant.stats)
        assert (reply.seq, reply.time_usec) == (k, frame.time_usec)
        want = peer_module.answer(frame)
        assert reply.rpm_cmd == pytest.approx(want.rpm_cmd, abs=0.1)
        assert reply.sail_plane_cmd_rad == pytest.approx(want.sail_plane_cmd_rad, abs=2e-4)
        answered.append(reply.seq)
    assert answered == list(range(STEPS))
    assert read_line(proc, 5.0) == "DONE rejected={}"
    assert proc.wait(timeout=5) == 0
    assert plant.stats.tx == STEPS and plant.stats.rx == STEPS
    assert not plant.stats.rejected


def test_lockstep_over_mavlink_udp() -> None:
    with peer("mavlink") as (proc, ready):
        port = int(ready.split()[1])
        with MavlinkUdpLink(peer=("127.0.0.1", port), system_id=2) as plant:
            run_lockstep(plant, proc)


def test_lockstep_over_can_loopback() -> None:
    with LoopbackHub() as hub:
        with peer("can", "--interface", LOOPBACK_INTERFACE, "--channel", hub.channel) as (
            proc,
            _,
        ):
            with CanLink.open(LOOPBACK_INTERFACE, hub.channel) as plant:
                run_lockstep(plant, proc)
        assert hub.frames_relayed == STEPS * (8 + 4)
