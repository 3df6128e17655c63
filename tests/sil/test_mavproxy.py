"""Interoperability: MAVProxy (a real ground station) detects the firmware's HEARTBEAT."""

from __future__ import annotations

import os
import selectors
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MAVPROXY = shutil.which("mavproxy.py")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_text(proc: subprocess.Popen, needle: str, timeout_s: float) -> str:
    seen = []
    deadline = time.monotonic() + timeout_s
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if not sel.select(max(deadline - time.monotonic(), 0.0)):
                break
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line)
            if needle in line:
                return line
    raise AssertionError(f"{needle!r} not seen; output: {''.join(seen)[-2000:]}")


def kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=5)
    proc.stdout.close()


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy not installed (pip install MAVProxy)")
def test_mavproxy_detects_the_firmware(short_scenario, tmp_path) -> None:
    port = free_udp_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    gcs = subprocess.Popen(
        [MAVPROXY, f"--master=udpin:127.0.0.1:{port}", "--daemon", "--non-interactive"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    fw = subprocess.Popen(
        [sys.executable, "-m", "subeps.hil.firmware_process", "--scenario", str(short_scenario()),
         "--gcs-peer", f"127.0.0.1:{port}", "--idle-heartbeat", "--out", str(tmp_path / "fw")],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert wait_for_text(fw, "READY", 20.0)
        line = wait_for_text(gcs, "Detected vehicle", 20.0)
        assert "1:1" in line
    finally:
        kill(fw)
        kill(gcs)
