"""Logs: ``.tlog`` read back by pymavlink's mavutil and mavlogdump, CAN logs by cantools and
python-can, and a killed writer leaves a readable log."""

from __future__ import annotations

import importlib.metadata
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import can
import pytest
from icd_samples import EXAMPLES, actuator, assert_close, eps, sensor
from pymavlink import mavutil

from subeps.hil.icd.can_codec import DBC_PATH, CanCodec
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.icd.messages import SensorFrame, normalise_validity
from subeps.hil.links.can_bus import CanLink
from subeps.hil.links.mavlink_udp import MavlinkUdpLink
from subeps.hil.links.tlog import register_dialect

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), MAVLINK20="1")
ANGLES = ("roll_rad", "yaw_rad")
MAV_TOL = {"depth_m": 5e-4, "roll_rad": 1e-4, "pitch_rad": 1e-4, "yaw_rad": 1e-4}


@pytest.fixture(scope="module")
def tlog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A .tlog of a plant that sent one of each ICD message and heard one actuator frame."""
    path = tmp_path_factory.mktemp("tlog") / "plant.tlog"
    firmware = MavlinkUdpLink()
    with MavlinkUdpLink(peer=firmware.address, system_id=2, tlog=path) as plant:
        for msg in EXAMPLES:
            plant.send(msg)
            assert firmware.recv(1.0) is not None
        firmware.send(actuator(42))
        assert plant.recv(1.0).seq == 42
    firmware.close()
    return path


def read_with_mavutil(path: Path) -> list:
    conn = mavutil.mavlink_connection(str(path))
    out = []
    while (m := conn.recv_match()) is not None:
        out.append(m)
    conn.close()
    return out


def test_tlog_standard_messages_read_by_mavutil(tlog: Path) -> None:
    types = [m.get_type() for m in read_with_mavutil(tlog)]
    for name in (
        "HIL_STATE_QUATERNION",
        "HIL_ACTUATOR_CONTROLS",
        "HEARTBEAT",
        "ATTITUDE",
        "VFR_HUD",
        "STATUSTEXT",
        "COMMAND_LONG",
        "COMMAND_ACK",
    ):
        assert name in types
    assert types.count("HIL_ACTUATOR_CONTROLS") == 2  # one sent, one received


def test_tlog_decodes_back_to_the_same_messages(tlog: Path) -> None:
    previous = mavutil.current_dialect
    mavutil.set_dialect(register_dialect())
    try:
        codec = MavlinkCodec()
        decoded = [d for d in (codec.decode(m) for m in read_with_mavutil(tlog)) if d is not None]
    finally:
        mavutil.set_dialect(previous)
    assert len(decoded) == len(EXAMPLES) + 1 and not codec.rejected
    for got, want in zip(decoded, [*EXAMPLES, actuator(42)], strict=True):
        want = normalise_validity(want) if isinstance(want, SensorFrame) else want
        assert_close(got, want, MAV_TOL, default=1e-5, angles=ANGLES)


def _installed_script(name: str) -> str | None:
    """The script pymavlink installed (from its record, not PATH: a pyenv shim is no script)."""
    for f in importlib.metadata.distribution("pymavlink").files or ():
        if f.name == name and f.locate().is_file():
            return str(f.locate())
    return shutil.which(name)


@pytest.mark.parametrize("how", ["module", "script"])
def test_mavlogdump_reads_tlog(tlog: Path, how: str) -> None:
    if how == "script":
        script = _installed_script("mavlogdump.py")
        if script is None:
            pytest.skip("mavlogdump.py script not installed")
        cmd = [sys.executable, script, str(tlog)]
    else:
        cmd = [sys.executable, "-m", "pymavlink.tools.mavlogdump", str(tlog)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=20, env=ENV, check=True)
    assert "HIL_STATE_QUATERNION" in out.stdout and "HIL_ACTUATOR_CONTROLS" in out.stdout
    assert "EPS: depth limit 180 m active" in out.stdout  # STATUSTEXT


def test_mavlogdump_with_subeps_dialect(tlog: Path) -> None:
    code = textwrap.dedent(
        f"""
        import runpy, sys
        from subeps.hil.links.tlog import register_dialect
        sys.argv = ["mavlogdump.py", "--dialect", register_dialect(), {str(tlog)!r}]
        runpy.run_module("pymavlink.tools.mavlogdump", run_name="__main__")
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=20,
        env=ENV,
        check=True,
    )
    assert "SUBEPS_HIL_PLANT" in out.stdout and "SUBEPS_EPS_STATUS" in out.stdout
    assert "SUBEPS_BALLAST_STATUS" in out.stdout and "UNKNOWN_" not in out.stdout


CAN_MESSAGES = [sensor(1), actuator(1), eps(1), sensor(2), actuator(2)]


def write_can_log(path: Path) -> None:
    tx = CanLink.open("virtual", f"log-{path.name}", log=path)
    rx = CanLink.open("virtual", f"log-{path.name}")
    try:
        for msg in CAN_MESSAGES:
            tx.send(msg)
            assert rx.recv(1.0) is not None
    finally:
        tx.close()
        rx.close()


def decode_log(path: Path) -> list:
    codec = CanCodec()
    with can.LogReader(path) as reader:
        out = [d for d in (codec.decode(f) for f in reader) if d is not None]
    assert not codec.rejected
    return out


@pytest.mark.parametrize("suffix", [".log", ".blf", ".asc"])
def test_can_logs_decode_back(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"bus{suffix}"
    write_can_log(path)
    got = decode_log(path)
    assert [type(m).__name__ for m in got] == [type(m).__name__ for m in CAN_MESSAGES]
    assert [m.seq for m in got] == [1, 1, 1, 2, 2]
    tol = {"depth_m": 1e-4, "shaft_rpm": 0.05, "hp_air_bar": 0.005, "rpm_cmd": 0.05}
    for g, w in zip(got, CAN_MESSAGES, strict=True):
        w = normalise_validity(w) if isinstance(w, SensorFrame) else w
        assert_close(g, w, tol, default=1e-3, angles=ANGLES)


def test_candump_log_decoded_by_cantools(tmp_path: Path) -> None:
    path = tmp_path / "bus.log"
    write_can_log(path)
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", str(DBC_PATH)],
        stdin=path.open(),
        capture_output=True,
        text=True,
        timeout=20,
        check=True,
    )
    for name in (
        "SNS_DEPTH(",
        "depth_m: 120.1",
        "hp_air_bar:",
        "ACT_PLANES(",
        "stern_plane_cmd_rad: 0.2 rad",
        "EPS_HDR(",
        "active_limits: 5",
        "counter:",
        "crc:",
    ):
        assert name in out.stdout, name


@pytest.mark.reliability(area="Processes",
                         row="killed log writer",
                         expected=".tlog and CAN .log readable to the last frame")
def test_killed_writer_leaves_readable_logs(tmp_path: Path) -> None:
    code = textwrap.dedent(
        f"""
        import os, signal
        from subeps.hil.icd.can_codec import CanCodec
        from subeps.hil.icd.mavlink_codec import MavlinkCodec
        from subeps.hil.icd.mavlink_wire import MavlinkWire
        from subeps.hil.icd.messages import ActuatorFrame
        from subeps.hil.links.can_log import CanLogWriter
        from subeps.hil.links.tlog import TlogWriter
        tlog = TlogWriter({str(tmp_path / "k.tlog")!r})
        clog = CanLogWriter({str(tmp_path / "k.log")!r})
        wire, mc, cc = MavlinkWire(1, 1), MavlinkCodec(), CanCodec()
        for k in range(50):
            a = ActuatorFrame(k, k * 20000, 0.1, 0.0, 0.0, 60.0)
            for f in wire.pack(mc.encode(a)):
                tlog.write(f)
            for f in cc.encode(a):
                clog.write(f)
        os.kill(os.getpid(), signal.SIGKILL)
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], env=ENV, timeout=20)
    assert proc.returncode == -9
    seqs = [m.flags >> 32 for m in read_with_mavutil(tmp_path / "k.tlog")]
    assert seqs == list(range(50))
    assert [m.seq for m in decode_log(tmp_path / "k.log")] == list(range(50))
