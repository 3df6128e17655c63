"""CAN links: python-can virtual bus, the TCP loopback bus on 127.0.0.1, and vcan0 if present."""

from __future__ import annotations

import socket
import time

import can
import pytest
from icd_samples import actuator, assert_close, eps, sensor

from subeps.hil.icd.messages import SensorFrame, normalise_validity
from subeps.hil.links.can_bus import LOOPBACK_INTERFACE, CanLink, vcan_available
from subeps.hil.links.can_loopback import LoopbackBus, LoopbackHub

TOL = {"depth_m": 1e-4, "hp_air_bar": 0.01, "shaft_rpm": 0.1, "rpm_cmd": 0.1}


def exchange(a: CanLink, b: CanLink) -> None:
    for msg in (sensor(1), actuator(1), eps(1)):
        a.send(msg)
        got = b.recv(1.0)
        want = normalise_validity(msg) if isinstance(msg, SensorFrame) else msg
        assert_close(got, want, TOL, default=1e-3)
    assert a.stats.tx == 3 and b.stats.rx == 3 and not b.stats.rejected
    assert b.stats.rx_frames == 8 + 4 + 7          # EpsStatus: 6 frames + the SOE table's


def test_virtual_bus_one_process() -> None:
    a = CanLink.open("virtual", "subeps-test-virtual")
    b = CanLink.open("virtual", "subeps-test-virtual")
    try:
        exchange(a, b)
    finally:
        a.close()
        b.close()


def test_loopback_hub_relays_to_every_other_client() -> None:
    with LoopbackHub() as hub:
        buses = [LoopbackBus(hub.channel) for _ in range(3)]
        own = LoopbackBus(hub.channel, receive_own_messages=True)
        try:
            frame = can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False)
            buses[0].send(frame)
            for bus in buses[1:] + [own]:
                got = bus.recv(1.0)
                assert got is not None and got.arbitration_id == 0x123
                assert bytes(got.data) == b"\x01\x02" and got.is_rx
            assert buses[0].recv(0.05) is None  # no echo to the sender
            own.send(can.Message(arbitration_id=0x7, data=b"", is_extended_id=True))
            assert own.recv(1.0).arbitration_id == 0x7  # its own frame, by request
            assert buses[1].recv(1.0).is_extended_id
        finally:
            for bus in buses + [own]:
                bus.shutdown()


def test_loopback_link_round_trip() -> None:
    with LoopbackHub() as hub:
        a = CanLink.open(LOOPBACK_INTERFACE, hub.channel)
        b = CanLink.open(LOOPBACK_INTERFACE, hub.channel)
        try:
            exchange(a, b)
        finally:
            a.close()
            b.close()


def test_loopback_stays_on_this_host() -> None:
    with pytest.raises(ValueError):
        LoopbackHub(host="0.0.0.0")
    with pytest.raises(ValueError):
        LoopbackBus("192.0.2.1:1")


def test_no_hub_is_an_initialisation_error() -> None:
    with socket.socket() as s:  # a port nobody listens on once closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(can.CanInitializationError):
        LoopbackBus(f"127.0.0.1:{port}", connect_timeout=1.0)


def test_hub_loss_is_counted_not_raised() -> None:
    hub = LoopbackHub().start()
    link = CanLink.open(LOOPBACK_INTERFACE, hub.channel)
    try:
        hub.stop()
        t0 = time.monotonic()
        assert link.recv(0.5) is None
        assert time.monotonic() - t0 < 2.0
        assert link.stats.rejected["rx_error"] >= 1
        for _ in range(3):  # the first sends may still reach the closed socket's buffer
            link.send(actuator(1))
        assert link.stats.rejected["tx_error"] >= 1
    finally:
        link.close()


@pytest.mark.skipif(not vcan_available(), reason="no SocketCAN vcan0 on this host")
def test_socketcan_vcan0() -> None:
    a = CanLink.open("socketcan", "vcan0")
    b = CanLink.open("socketcan", "vcan0")
    try:
        exchange(a, b)
    finally:
        a.close()
        b.close()


@pytest.mark.skipif(
    LOOPBACK_INTERFACE not in can.interfaces.BACKENDS,
    reason="entry point can.interface:subeps_loopback not installed yet",
)
def test_loopback_through_python_can_entry_point() -> None:
    with LoopbackHub() as hub:
        bus = can.Bus(interface=LOOPBACK_INTERFACE, channel=hub.channel)
        try:
            assert isinstance(bus, LoopbackBus)
        finally:
            bus.shutdown()
