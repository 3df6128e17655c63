"""Batched CAN I/O: one write per ICD message, same frames on the wire; drain reads it all."""

from __future__ import annotations

import time

import can
from hypothesis import given, settings
from hypothesis import strategies as st
from icd_samples import actuator, eps, sensor

from subeps.hil.icd.can_codec import CanCodec
from subeps.hil.links.can_bus import LOOPBACK_INTERFACE, CanLink
from subeps.hil.links.can_loopback import (
    LoopbackBus,
    LoopbackHub,
    pack_frame,
    split_records,
    unpack_frame,
)
from subeps.hil.links.inproc import inproc_pair


def wire(frames: list[can.Message]) -> list[tuple]:
    return [
        (f.arbitration_id, f.is_extended_id, f.is_remote_frame, f.is_error_frame, f.is_fd, f.dlc,
         bytes(f.data))
        for f in frames
    ]


def read_frames(bus: LoopbackBus, n: int) -> list[can.Message]:
    out = []
    deadline = time.monotonic() + 2.0
    while len(out) < n and time.monotonic() < deadline:
        f = bus.recv(0.1)
        if f is not None:
            out.append(f)
    return out


def test_link_sends_the_same_frames_as_one_send_per_frame() -> None:
    msgs = [sensor(3), actuator(3), eps(3)]
    want = [f for m in msgs for f in CanCodec(fast=False).encode(m)]  # cantools reference
    with LoopbackHub() as hub:
        link = CanLink.open(LOOPBACK_INTERFACE, hub.channel)
        raw = LoopbackBus(hub.channel)  # another CAN node, sees plain frames
        try:
            for m in msgs:
                link.send(m)
            got = read_frames(raw, len(want))
            assert wire(got) == wire(want)
            assert link.stats.tx == 3 and link.stats.tx_frames == len(want)
        finally:
            link.close()
            raw.shutdown()


def test_send_many_equals_send_each_and_honours_receive_own() -> None:
    frames = CanCodec().encode(actuator(7))
    with LoopbackHub() as hub:
        a = LoopbackBus(hub.channel, receive_own_messages=True)
        b = LoopbackBus(hub.channel)
        try:
            a.send_many(frames)
            for f in frames:
                a.send(f)
            got = read_frames(b, 2 * len(frames))
            assert wire(got) == wire(frames) * 2
            own = read_frames(a, 2 * len(frames))
            assert wire(own) == wire(frames) * 2
        finally:
            a.shutdown()
            b.shutdown()


def test_take_buffered_applies_filters() -> None:
    with LoopbackHub() as hub:
        a = LoopbackBus(hub.channel)
        b = LoopbackBus(hub.channel, can_filters=[{"can_id": 0x100, "can_mask": 0x7FF}])
        try:
            a.send_many([can.Message(arbitration_id=i, is_extended_id=False, data=b"")
                         for i in (0x100, 0x101, 0x100)])
            first = b.recv(1.0)
            time.sleep(0.05)
            rest = b.take_buffered() + [f for f in [b.recv(0.1)] if f is not None]
            assert [f.arbitration_id for f in [first, *rest]] == [0x100, 0x100]
        finally:
            a.shutdown()
            b.shutdown()


def test_drain_returns_every_complete_message_without_waiting() -> None:
    with LoopbackHub() as hub:
        a = CanLink.open(LOOPBACK_INTERFACE, hub.channel)
        b = CanLink.open(LOOPBACK_INTERFACE, hub.channel)
        try:
            assert b.drain() == []
            for k in range(5):
                a.send(actuator(k))
            a.send(sensor(9))
            deadline = time.monotonic() + 2.0
            got: list = []
            while len(got) < 6 and time.monotonic() < deadline:
                got += b.drain()
                time.sleep(0.01)
            assert [m.seq for m in got] == [0, 1, 2, 3, 4, 9]
            assert b.stats.rx == 6 and b.stats.rx_frames == 5 * 4 + 8
            assert not b.stats.rejected
        finally:
            a.close()
            b.close()


def test_drain_on_other_links() -> None:
    a, b = inproc_pair()
    for k in range(3):
        a.send(actuator(k))
    assert [m.seq for m in b.drain()] == [0, 1, 2]
    assert b.drain() == [] and b.stats.rx == 3
    v1, v2 = CanLink.open("virtual", "subeps-drain"), CanLink.open("virtual", "subeps-drain")
    try:
        v1.send(actuator(4))
        v1.send(eps(4))
        time.sleep(0.05)
        assert [type(m).__name__ for m in v2.drain()] == ["ActuatorFrame", "EpsStatus"]
    finally:
        v1.close()
        v2.close()


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 0x1FFFFFFF), st.booleans(), st.booleans(), st.booleans(), st.booleans(),
    st.booleans(), st.booleans(), st.binary(max_size=8),
)
def test_wire_record_round_trips_every_flag(
    arbitration_id: int, ext: bool, rtr: bool, err: bool, fd: bool, brs: bool, esi: bool,
    data: bytes,
) -> None:
    msg = can.Message(
        timestamp=12.5, arbitration_id=arbitration_id if ext else arbitration_id & 0x7FF,
        is_extended_id=ext, is_remote_frame=rtr, is_error_frame=err, is_fd=fd,
        bitrate_switch=brs, error_state_indicator=esi, data=data, check=False,
    )
    (record,) = split_records(bytearray(pack_frame(msg)))
    got = unpack_frame(record, "c")
    assert wire([got]) == wire([msg])
    assert (got.timestamp, got.bitrate_switch, got.error_state_indicator, got.is_rx) == (
        12.5, brs, esi, True)
