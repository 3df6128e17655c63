"""Interoperability: MAVProxy (a real ground station) detects the firmware's HEARTBEAT, sends it a
standard command that the firmware takes as an unstamped order (applied at once, i.e. at the
first tick), and records the firmware's telemetry in its own ``mav.tlog``."""

from __future__ import annotations

import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from subeps.hil.sil import read_line, read_run

ROOT = Path(__file__).resolve().parents[2]
MAVPROXY = shutil.which("mavproxy.py")
SCENARIO = """\
vehicle = "suboff70"
duration_s = 3.0
link = "mavlink"
seed = 7
[initial]
depth_m = 100.0
speed_kn = 10.0
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Output:
    """The lines a child prints, read on a thread (MAVProxy's console never blocks the test)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, args=(proc.stdout,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self.lines.put(line)

    def wait_for(self, *needles: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                break
            self.seen.append(line)
            if all(n in line for n in needles):
                return line
        raise AssertionError(f"{needles!r} not seen; output: {''.join(self.seen)[-2000:]}")


def stop(proc: subprocess.Popen, kill: bool = False) -> None:
    if proc.poll() is None:
        proc.kill() if kill else proc.terminate()
    proc.wait(timeout=15)
    for stream in (proc.stdin, proc.stdout):
        if stream:
            stream.close()


@pytest.mark.reliability(area="Interoperability",
                         row="MAVProxy as the ground station",
                         expected="detects the firmware (a submarine), its DO_CHANGE_ALTITUDE is "
                                  "acknowledged and applied at the first tick, its mav.tlog holds "
                                  "the telemetry")
@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (pip install MAVProxy)")
def test_mavproxy_detects_and_flies_the_firmware(tmp_path) -> None:
    from pymavlink import mavutil

    port = free_udp_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    gcs = subprocess.Popen([MAVPROXY, f"--master=udpin:127.0.0.1:{port}"], cwd=tmp_path,
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, env=env)
    fw = subprocess.Popen(
        [sys.executable, "-m", "subeps.hil.firmware_process", "--vehicle", "suboff70",
         "--eps", "off", "--gcs-peer", f"127.0.0.1:{port}", "--idle-heartbeat", "--out",
         str(tmp_path / "fw")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    plant = None
    try:
        ready = read_line(fw, "READY", 30.0)
        hil_port = int(dict(kv.split("=", 1) for kv in ready.split()[1:3])["hil"])
        console = Output(gcs)
        assert "1:1" in console.wait_for("Detected vehicle", timeout_s=30.0)
        gcs.stdin.write("set flushlogs 1\n")     # its mav.tlog survives the kill at the end
        # a standard command, no stamp: depth 115 m is altitude −115 m
        gcs.stdin.write("long DO_CHANGE_ALTITUDE -115 0\n")
        gcs.stdin.flush()
        console.wait_for("COMMAND_ACK", "result : 0", timeout_s=10.0)     # MAV_RESULT_ACCEPTED
        (tmp_path / "sc.toml").write_text(SCENARIO)
        plant = subprocess.run(
            [sys.executable, "-m", "subeps.hil.plant_process", "--scenario",
             str(tmp_path / "sc.toml"), "--port", str(hil_port), "--out", str(tmp_path / "fw")],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
        assert plant.returncode == 0, plant.stderr
        stop(fw)
        assert fw.returncode == 0
        time.sleep(0.5)                          # MAVProxy has logged the last telemetry
    finally:
        stop(fw, kill=True)
        stop(gcs, kill=True)
    _, log = read_run(tmp_path / "fw")
    assert len(log) == 60
    assert np.all(log["order_depth_m"] == 115.0)            # queued before, applied at tick 0
    summary = (tmp_path / "fw" / "firmware_summary.json").read_text()
    assert '"orders_received": 1' in summary and '"orders_applied": 1' in summary
    # MAVProxy's own log holds the firmware's heartbeat (a submarine) and telemetry
    conn = mavutil.mavlink_connection(str(tmp_path / "mav.tlog"))
    types: dict[str, int] = {}
    submarine = False
    while (m := conn.recv_match()) is not None:
        if m.get_srcSystem() == 1:
            types[m.get_type()] = types.get(m.get_type(), 0) + 1
            submarine |= m.get_type() == "HEARTBEAT" and m.type == 12
    conn.close()
    assert submarine, types
    assert types.get("ATTITUDE", 0) >= 25 and types.get("VFR_HUD", 0) >= 25, types
