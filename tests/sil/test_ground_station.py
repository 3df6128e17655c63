"""The firmware process flown by a ground station that does not stamp its orders (as any GCS but
ours): an unstamped order applies at once, i.e. at the tick that receives it — mid-run, in
lockstep, between the telemetry the GCS saw before its acknowledgement and the telemetry after.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from subeps.hil.icd.messages import CommandAck, Heartbeat, OperatorOrder, VehicleTelemetry
from subeps.hil.links.mavlink_udp import MavlinkUdpLink
from subeps.hil.scenario import load_scenario
from subeps.hil.sil import firmware_args, read_line, read_run

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = """\
vehicle = "suboff70"
duration_s = 8.0
link = "mavlink"
seed = 3
[initial]
depth_m = 100.0
speed_kn = 10.0
"""
SEND_AT_S = 3.0          # the GCS sends once it has seen telemetry of this simulated time


def spawn(module: str, args: list[str], err: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=open(err, "w"),  # noqa: SIM115
                            text=True)


@pytest.mark.reliability(area="Interoperability",
                         row="a ground station that does not stamp: an order mid-run (lockstep)",
                         expected="applied at the tick that receives it (between the telemetry "
                                  "before and after its acknowledgement)")
def test_unstamped_order_mid_run_applies_at_the_tick_that_receives_it(tmp_path) -> None:
    p = tmp_path / "sc.toml"
    p.write_text(SCENARIO)
    sc = load_scenario(p)
    out = tmp_path / "run"
    fw = spawn("subeps.hil.firmware_process", [*firmware_args(sc), "--out", str(out)],
               tmp_path / "fw.err")
    plant = gcs = None
    heard: list[tuple[str, float]] = []        # ("tm", t) telemetry, ("ack", nan) in order
    try:
        kv = dict(x.split("=", 1) for x in read_line(fw, "READY", 60.0).split()[1:3])
        gcs = MavlinkUdpLink(peer=("127.0.0.1", int(kv["gcs"])), system_id=255,
                             component_id=190, target=(1, 1))
        gcs.send(Heartbeat(mav_type=6))
        plant = spawn("subeps.hil.plant_process", ["--scenario", str(p), "--port", kv["hil"],
                                                   "--out", str(out)], tmp_path / "plant.err")
        sent = False
        deadline = time.monotonic() + 60.0
        while plant.poll() is None and time.monotonic() < deadline:
            msg = gcs.recv(0.01)
            if isinstance(msg, VehicleTelemetry):
                heard.append(("tm", msg.time_usec * 1e-6))
                if not sent and heard[-1][1] >= SEND_AT_S:
                    gcs.send(OperatorOrder(depth_m=112.0))     # apply_at_s NaN: at once
                    sent = True
            elif isinstance(msg, CommandAck):
                heard.append(("ack", math.nan))
        assert plant.poll() == 0 and sent
        fw.terminate()
        assert fw.wait(timeout=15) == 0
    finally:
        for proc in (plant, fw):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(timeout=5)
        if gcs is not None:
            gcs.close()
    _, log = read_run(out)
    assert len(log) == sc.steps
    applied = np.flatnonzero(log["order_depth_m"] == 112.0)
    t_a = float(log["t_s"][applied[0]])
    assert applied[-1] == sc.steps - 1 and len(applied) == sc.steps - applied[0]
    assert not np.any(log["order_depth_m"][:applied[0]] == 112.0)
    # the tick that took the order acknowledged it before its own telemetry went out
    i = [k for k, _ in heard].index("ack")
    before = [t for k, t in heard[:i] if k == "tm"]
    after = [t for k, t in heard[i + 1:] if k == "tm"]
    assert before[-1] >= SEND_AT_S
    assert before[-1] < t_a <= after[0], (before[-3:], t_a, after[:3])
    fs = json.loads((out / "firmware_summary.json").read_text())
    assert fs["orders_received"] == fs["orders_applied"] == 1
    assert [e for e in fs["events"] if "order" in e] == [{"t_s": pytest.approx(t_a),
                                                          "order": {"depth_m": 112.0}}]


@pytest.mark.reliability(area="Interoperability",
                         row="COMMAND_ACK of a standard command (DO_CHANGE_ALTITUDE)",
                         expected="names that command, so a standard GCS can match it")
@pytest.mark.xfail(reason="COMMAND_ACK echoes MAV_CMD_SUBEPS_SET_ORDER whatever command was "
                   "received (hil/firmware_node.py FirmwareNode.poll_gcs; OperatorOrder does "
                   "not carry the command id)", strict=True)
def test_the_acknowledgement_names_the_command_it_answers() -> None:
    """A standard GCS matches a COMMAND_ACK to its COMMAND_LONG by the command id (MAVProxy
    prints 'Got COMMAND_ACK: DO_CHANGE_ALTITUDE: ACCEPTED' only then)."""
    import socket

    from pymavlink.dialects.v20 import common

    from subeps.firmware_py.firmware import Firmware
    from subeps.hil.firmware_node import FirmwareNode
    from subeps.hil.links.inproc import inproc_pair

    raw = common.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = raw.command_long_encode(1, 1, common.MAV_CMD_DO_CHANGE_ALTITUDE, 0,
                                    -120.0, 0, 0, 0, 0, 0, 0).pack(raw)
    with MavlinkUdpLink(system_id=1, component_id=1, target=(255, 190)) as fw_gcs, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        gcs.bind(("127.0.0.1", 0))
        gcs.settimeout(1.0)
        node = FirmwareNode(Firmware(eps=False), inproc_pair()[0], fw_gcs)
        gcs.sendto(frame, fw_gcs.address)
        assert node.poll_gcs(1.0) == 1 and node.orders.received == 1
        acks = [m for m in raw.parse_buffer(gcs.recv(4096)) or [] if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].result == 0
        assert acks[0].command == common.MAV_CMD_DO_CHANGE_ALTITUDE
