"""MAVLink 2 over real UDP sockets on 127.0.0.1."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest
from icd_samples import EXAMPLES, actuator, assert_close, sensor

from subeps.hil.icd.generated import subeps_dialect as mav
from subeps.hil.icd.mavlink_wire import SigningConfig, passphrase_key
from subeps.hil.icd.messages import Heartbeat, SensorFrame, normalise_validity
from subeps.hil.links.mavlink_udp import MavlinkUdpLink

KEY = passphrase_key("udp test")


@pytest.fixture
def pair() -> Iterator[tuple[MavlinkUdpLink, MavlinkUdpLink]]:
    """Firmware end (udpin: learns its peer) and plant end (udpout to the firmware)."""
    firmware = MavlinkUdpLink(system_id=1)
    plant = MavlinkUdpLink(peer=firmware.address, system_id=2)
    yield firmware, plant
    firmware.close()
    plant.close()


def test_every_message_type_over_udp(pair) -> None:
    firmware, plant = pair
    for msg in EXAMPLES:
        plant.send(msg)
        got = firmware.recv(1.0)
        want = normalise_validity(msg) if isinstance(msg, SensorFrame) else msg
        assert_close(
            got,
            want,
            {"depth_m": 5e-4, "roll_rad": 1e-4, "pitch_rad": 1e-4, "yaw_rad": 1e-4},
            default=1e-5,
        )
    assert firmware.stats.rx == len(EXAMPLES) and plant.stats.tx == len(EXAMPLES)
    assert not firmware.stats.rejected


def test_udpin_end_answers_the_sender(pair) -> None:
    firmware, plant = pair
    assert firmware.peer is None
    plant.send(sensor(1))
    assert firmware.recv(1.0).seq == 1
    assert firmware.peer == plant.address
    firmware.send(actuator(1))
    assert plant.recv(1.0).seq == 1


def test_recv_times_out_quickly(pair) -> None:
    firmware, _ = pair
    t0 = time.monotonic()
    assert firmware.recv(0.05) is None
    assert 0.04 <= time.monotonic() - t0 < 0.5
    assert firmware.recv(0.0) is None


@pytest.mark.reliability(area="Decoders",
                         row="MAVLink over UDP: garbage datagrams",
                         expected="counted; the link survives")
def test_garbage_datagrams_are_counted_and_link_survives(pair) -> None:
    firmware, plant = pair
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    good = b"".join(plant.wire.pack(plant.codec.encode(actuator(3))))
    try:
        for junk in (b"", b"\xfd", b"\xfd\x09" + bytes(30), b"hello", good[:-1], good[:5]):
            raw.sendto(junk, firmware.address)
        raw.sendto(good[:-2] + b"\x00\x00", firmware.address)
        raw.sendto(good, firmware.address)
        assert firmware.recv(1.0).seq == 3
    finally:
        raw.close()
    rejected = firmware.stats.rejected
    # "\xfd\x09" + zeros: a HEARTBEAT with a wrong CRC, then 11 bytes of garbage
    assert dict(rejected) == {"bad_crc": 2, "garbage": 2, "truncated": 3}


def test_unmapped_standard_messages_are_ignored(pair) -> None:
    firmware, plant = pair
    plant.send_mavlink([mav.MAVLink_param_request_list_message(1, 1)])
    plant.send(Heartbeat(mav.MAV_TYPE_GCS))
    assert firmware.recv(1.0) == Heartbeat(mav.MAV_TYPE_GCS, 0, 3)
    assert firmware.stats.ignored["PARAM_REQUEST_LIST"] == 1


@pytest.mark.reliability(area="Security",
                         row="signing over UDP",
                         expected="required: unsigned datagrams rejected and counted")
def test_signing_required_over_udp() -> None:
    firmware = MavlinkUdpLink(signing=SigningConfig(KEY))
    tap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # captures the GCS's datagrams
    tap.bind(("127.0.0.1", 0))
    tap.settimeout(1.0)
    gcs = MavlinkUdpLink(
        peer=tap.getsockname(),
        system_id=255,
        component_id=190,
        signing=SigningConfig(KEY, link_id=2),
    )
    intruder = MavlinkUdpLink(peer=firmware.address, system_id=255, component_id=190)
    forger = MavlinkUdpLink(
        peer=firmware.address,
        system_id=255,
        component_id=190,
        signing=SigningConfig(passphrase_key("guess"), link_id=2),
    )
    try:
        order = EXAMPLES[4]
        intruder.send(order)
        forger.send(order)
        assert firmware.recv(0.2) is None
        assert firmware.peer is None  # unauthenticated senders are not answered
        gcs.send(order)
        datagram, _ = tap.recvfrom(65535)
        tap.sendto(datagram, firmware.address)
        assert_close(firmware.recv(1.0), order)
        tap.sendto(datagram, firmware.address)  # replay
        assert firmware.recv(0.2) is None
        stats = firmware.stats.rejected
        assert (stats["unsigned"], stats["bad_signature"], stats["replay"]) == (1, 1, 1)
        assert firmware.stats.rx == 1
    finally:
        tap.close()
        for link in (firmware, gcs, intruder, forger):
            link.close()
