"""Decoders under a hostile mixed stream: valid frames interleaved with every kind of bad one.

tests/links already fuzzes single inputs (random bytes, one corrupted frame, random CAN frames)
and checks each reject reason once; here hypothesis builds *streams* mixing valid messages with
junk, truncated, oversized, bad-CRC, wrong-length and unknown-id frames (MAVLink, per UDP
datagram) and bad-CRC, wrong-DLC, wrong-counter, unknown / extended-id, remote and error frames
(CAN): no exception escapes, every bad unit is counted, every valid message around them decodes.
"""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from subeps.hil.icd.can_codec import CanCodec, frame_crc
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.icd.mavlink_wire import MavlinkWire
from subeps.hil.icd.messages import ActuatorFrame

MAV_KINDS = ("junk", "truncated", "oversized", "bad_crc", "bad_len", "unknown_id", "trailing")
CAN_KINDS = ("bad_crc", "short_dlc", "counter_repeat", "unknown_id", "extended_id", "remote",
             "error")


def actuator(k: int) -> ActuatorFrame:
    return ActuatorFrame(k, k * 50_000, 0.01 * (k % 7), -0.02, 0.0, 60.0 + k % 5)


def mavlink_datagram(tx: MavlinkWire, codec: MavlinkCodec, k: int) -> bytes:
    return b"".join(tx.pack(codec.encode(actuator(k))))


def mutate_mavlink(good: bytes, kind: str, junk: bytes, cut: int) -> bytes:
    if kind == "junk":
        return junk.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00") or b"\x00"
    if kind == "truncated":
        return good[: max(1, min(cut, len(good) - 1))]
    if kind == "oversized":                       # length byte claims more than is there
        b = bytearray(good)
        b[1] = 255
        return bytes(b)
    if kind == "bad_crc":
        return good[:-2] + bytes([good[-2] ^ 0x5A, good[-1]])
    if kind == "bad_len":
        b = bytearray(good)
        b[1] = max(1, b[1] - 1 - cut % 4)
        return bytes(b)
    if kind == "unknown_id":
        b = bytearray(good)
        b[7:10] = (60999).to_bytes(3, "little")
        return bytes(b)
    return good + (junk.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00") or b"\x00")


@pytest.mark.reliability(area="Decoders",
                         row="MAVLink: mixed stream (junk, truncated, oversized, bad CRC, bad "
                             "length, unknown id) around valid frames",
                         expected="every valid frame decodes, every reject counted")
@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.sampled_from((None, *MAV_KINDS)), st.binary(min_size=1,
                                                                          max_size=40),
                          st.integers(1, 60)), min_size=1, max_size=40))
def test_mavlink_mixed_stream(plan) -> None:
    tx, rx = MavlinkWire(1, 1), MavlinkWire(2, 1)
    enc, dec = MavlinkCodec(), MavlinkCodec()
    expected, got = [], []
    for k, (kind, junk, cut) in enumerate(plan):
        good = mavlink_datagram(tx, enc, k)
        before = sum(rx.rejected.values())
        data = good if kind is None else mutate_mavlink(good, kind, junk, cut)
        msgs = [d for d in (dec.decode(m) for m in rx.parse(data)) if d is not None]
        after = sum(rx.rejected.values())
        if kind in (None, "trailing"):
            expected.append(k)
            assert [m.seq for m in msgs] == [k]
            assert (after > before) == (kind == "trailing")
        else:
            assert msgs == [], kind
            assert after > before, kind          # every bad datagram is counted
        got += [m.seq for m in msgs]
    assert got == expected


def mutate_can(f: can.Message, kind: str, salt: int) -> can.Message:
    data = bytearray(f.data)
    if kind == "bad_crc":
        data[2 + salt % 6] ^= 1 << (salt % 8)
        return can.Message(arbitration_id=f.arbitration_id, is_extended_id=False, data=data)
    if kind == "short_dlc":
        return can.Message(arbitration_id=f.arbitration_id, is_extended_id=False,
                           data=data[: salt % 8])
    if kind == "unknown_id":
        return can.Message(arbitration_id=0x7F0 + salt % 16, is_extended_id=False, data=data)
    if kind == "extended_id":                    # right number, wrong (29-bit) source
        return can.Message(arbitration_id=f.arbitration_id, is_extended_id=True, data=data)
    if kind == "remote":
        return can.Message(arbitration_id=f.arbitration_id, is_extended_id=False,
                           is_remote_frame=True, dlc=8)
    return can.Message(arbitration_id=f.arbitration_id, is_error_frame=True, data=data)


@pytest.mark.reliability(area="Decoders",
                         row="CAN: mixed stream (bad CRC, wrong DLC, bad counter, unknown / "
                             "extended id) around valid messages",
                         expected="every valid message decodes, every reject counted")
@pytest.mark.reliability(area="Security",
                         row="CAN: unknown / extended (29-bit) id, remote and error frames",
                         expected="rejected (no source field in the DBC frames: the id is the "
                                  "source)")
@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.sampled_from((None, *CAN_KINDS)), st.integers(0, 255)),
                min_size=1, max_size=30))
def test_can_mixed_stream(plan) -> None:
    tx, rx = CanCodec(), CanCodec()
    got: list[int] = []
    must_decode = False       # a valid message right after a valid one always decodes
    for k, (kind, salt) in enumerate(plan):
        frames = tx.encode(actuator(k))
        jumps = rx.rejected["counter_jump"]
        if kind in (None, "counter_repeat"):
            stream = frames if kind is None else [*frames, *frames]   # exact replay
            out = [m.seq for m in (rx.decode(f) for f in stream) if m is not None]
            if out != [k]:
                # more than max_counter_jump messages lost on one frame id: the first one
                # after the gap is refused as a counter jump (then resynchronised)
                assert out == [] and rx.rejected["counter_jump"] > jumps and not must_decode
            if kind == "counter_repeat":
                assert rx.rejected["counter_repeat"] >= len(frames)   # the replay is refused
            got += out
            must_decode = True
            continue
        must_decode = False
        before = sum(rx.rejected.values())
        victim = salt % len(frames)
        bad = mutate_can(frames[victim], kind, salt)
        if kind == "bad_crc":
            assert frame_crc(bad.arbitration_id, bytes(bad.data)) != bad.data[0]
        out = [m for m in (rx.decode(f) for f in
                           [*frames[:victim], bad, *frames[victim + 1:]]) if m is not None]
        assert out == [], kind                   # the message with a bad part is dropped
        assert sum(rx.rejected.values()) > before, kind
    assert got == sorted(set(got))               # in order, no duplicates, nothing invented
