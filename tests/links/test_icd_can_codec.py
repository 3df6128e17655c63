"""CAN ICD: DBC frames round-trip within their scaling; CRC, counter and length are enforced."""

from __future__ import annotations

import math

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from icd_samples import actuator, actuator_frames, assert_close, eps, eps_statuses, sensor_frames

from subeps.hil.icd.can_codec import CAN_GROUPS, DBC_PATH, CanCodec, crc8_j1850, frame_crc
from subeps.hil.icd.messages import (
    ActuatorFrame,
    BallastStatus,
    EpsStatus,
    SensorFrame,
    field_names,
    normalise_validity,
)

DB = cantools.database.load_file(str(DBC_PATH))


def resolution(cls: type) -> dict[str, float]:
    """Half an LSB of every scaled signal carrying a field of ``cls`` (plus float slack)."""
    out = {}
    for name in CAN_GROUPS[cls]:
        for sig in DB.get_message_by_name(name).signals:
            out[sig.name] = 0.5 * float(sig.scale) + 1e-9
    return out


def roundtrip(msg, rx: CanCodec | None = None):
    rx = rx or CanCodec()
    got = [d for d in (rx.decode(f) for f in CanCodec().encode(msg)) if d is not None]
    assert not rx.rejected, rx.rejected
    return got


def test_crc8_j1850_check_value() -> None:
    assert crc8_j1850(b"123456789") == 0x4B
    assert crc8_j1850(b"") == 0x00


def test_dbc_layout() -> None:
    for msg in DB.messages:
        assert msg.length == 8 and not msg.is_extended_frame and msg.frame_id < 0x800
        crc, counter = msg.get_signal_by_name("crc"), msg.get_signal_by_name("counter")
        assert (crc.start, crc.length, counter.start, counter.length) == (0, 8, 8, 4)
    for cls, names in CAN_GROUPS.items():
        carried = {s.name for n in names for s in DB.get_message_by_name(n).signals}
        assert carried - {"crc", "counter"} == set(field_names(cls))


@settings(max_examples=200, deadline=None)
@given(sensor_frames)
def test_sensor_frame_round_trip(frame: SensorFrame) -> None:
    (got,) = roundtrip(frame)
    want = normalise_validity(frame)
    assert_close(got, want, resolution(SensorFrame), angles=("roll_rad", "yaw_rad"))


@settings(max_examples=200, deadline=None)
@given(actuator_frames)
def test_actuator_frame_round_trip(frame: ActuatorFrame) -> None:
    (got,) = roundtrip(frame)
    assert_close(got, frame, resolution(ActuatorFrame))


@settings(max_examples=100, deadline=None)
@given(eps_statuses)
def test_eps_status_round_trip(status: EpsStatus) -> None:
    (got,) = roundtrip(status)
    assert_close(got, status, resolution(EpsStatus))


def test_message_spans_frames_in_id_order() -> None:
    codec = CanCodec()
    frames = codec.encode(eps(17))
    assert [f.arbitration_id for f in frames] == list(codec.frame_ids(EpsStatus))
    assert all(len(f.data) == 8 and f.data[1] & 0x0F == 17 % 16 for f in frames)
    assert all(f.data[0] == frame_crc(f.arbitration_id, f.data) for f in frames)


def test_out_of_range_saturates_and_nan_is_not_available() -> None:
    (got,) = roundtrip(actuator(1, rpm_cmd=1e6, stern_plane_cmd_rad=math.nan, blow_fwd=-3.0))
    assert got.rpm_cmd == pytest.approx(3276.7)
    assert math.isnan(got.stern_plane_cmd_rad)
    assert got.blow_fwd == 0.0


def test_non_can_messages_are_refused() -> None:
    with pytest.raises(TypeError):
        CanCodec().encode(BallastStatus(0, 1, 1, 200, 0, 0, 0, 0))


def stream(first: int, count: int) -> list[can.Message]:
    enc = CanCodec()
    return [f for k in range(first, first + count) for f in enc.encode(actuator(k))]


def test_rejects_are_counted_and_next_message_decodes() -> None:
    rx = CanCodec()
    good = stream(0, 3)
    assert [m.seq for m in (rx.decode(f) for f in good[:4]) if m] == [0]
    corrupt = bytearray(good[4].data)
    corrupt[5] ^= 0x01
    hostile = [
        can.Message(arbitration_id=0x100, is_extended_id=False, data=corrupt),
        can.Message(arbitration_id=0x100, is_extended_id=False, data=good[4].data[:7]),
        can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)),
        can.Message(arbitration_id=0x100, is_extended_id=True, data=bytes(good[4].data)),
        can.Message(arbitration_id=0x100, is_extended_id=False, is_remote_frame=True, dlc=8),
        good[0],  # replay of message 0's header: repeated counter
    ]
    assert [rx.decode(f) for f in hostile] == [None] * len(hostile)
    assert dict(rx.rejected) == {
        "bad_crc": 1,
        "bad_length": 1,
        "unknown_id": 2,
        "not_data": 1,
        "counter_repeat": 1,
    }
    assert [m.seq for m in (rx.decode(f) for f in good[4:]) if m] == [1, 2]


@pytest.mark.reliability(area="Decoders",
                         row="CAN: counter jump / repeat / lost frame / header mismatch",
                         expected="rejected, then resynchronised")
def test_counter_jump_is_rejected_then_resynchronised() -> None:
    rx = CanCodec(max_counter_jump=2)
    frames = stream(0, 8)
    kept = frames[:4] + frames[20:]  # messages 1..4 lost: counter jumps by 5
    assert [m.seq for m in (rx.decode(f) for f in kept) if m] == [0, 6, 7]
    assert rx.rejected["counter_jump"] == 4  # every frame of message 5


def test_repeated_counter_is_stale() -> None:
    rx = CanCodec()
    frames = stream(0, 2)
    assert rx.decode(frames[0]) is None
    assert rx.decode(frames[0]) is None
    assert rx.rejected["counter_repeat"] == 1
    assert [m.seq for m in (rx.decode(f) for f in frames[1:]) if m] == [0, 1]


def test_lost_frame_drops_the_message_and_counts_it() -> None:
    rx = CanCodec()
    frames = stream(0, 3)
    del frames[6]  # a part of message 1
    assert [m.seq for m in (rx.decode(f) for f in frames) if m] == [0, 2]
    assert rx.rejected["incomplete"] == 1


def test_header_seq_must_match_counter() -> None:
    rx = CanCodec()
    frames = CanCodec().encode(actuator(5))
    hdr = DB.get_message_by_name("ACT_HDR")
    data = bytearray(
        hdr.encode(
            {
                "crc": 0,
                "counter": 5,
                "lockstep": 1,
                "seq": 6,
                "control_mode": 2,
                "failsafe_flags": 0,
            }
        )
    )
    data[0] = frame_crc(0x100, data)
    frames[0] = can.Message(arbitration_id=0x100, is_extended_id=False, data=data)
    assert [rx.decode(f) for f in frames] == [None] * 4
    assert rx.rejected["counter_mismatch"] == 1


@pytest.mark.reliability(area="Decoders",
                         row="CAN: random (id, data)",
                         expected="never raise; counted; the next message decodes")
@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_random_frames_never_raise(arbitration_id: int, data: bytes) -> None:
    rx = CanCodec()
    frame = can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data)
    decoded = rx.decode(frame)
    assert decoded is None
    assert sum(rx.rejected.values()) == (0 if frame_accepted(arbitration_id, data) else 1)
    assert [m.seq for m in (rx.decode(f) for f in CanCodec().encode(actuator(9))) if m] in (
        [9],
        [],  # only if the random frame was a valid part of an actuator frame with counter 9
    )


def frame_accepted(arbitration_id: int, data: bytes) -> bool:
    known = any(m.frame_id == arbitration_id for m in DB.messages)
    return known and len(data) == 8 and frame_crc(arbitration_id, data) == data[0]
