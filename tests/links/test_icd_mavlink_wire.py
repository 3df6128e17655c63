"""MAVLink framing: hostile input is dropped and counted; signing rejects what it must."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from icd_samples import actuator, sensor

from subeps.hil.icd import mavlink_wire as wire_module
from subeps.hil.icd.generated import subeps_dialect as mav
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.icd.mavlink_wire import (
    MavlinkWire,
    SigningConfig,
    load_key,
    passphrase_key,
    signing_timestamp_now,
)

KEY = passphrase_key("subeps test key")


def frames(msg, wire: MavlinkWire | None = None) -> list[bytes]:
    return (wire or MavlinkWire(1, 1)).pack(MavlinkCodec().encode(msg))


def decode_all(wire: MavlinkWire, data: bytes) -> list:
    codec = MavlinkCodec()
    return [d for d in (codec.decode(m) for m in wire.parse(data)) if d is not None]


@pytest.mark.reliability(area="Decoders",
                         row="MAVLink: random bytes",
                         expected="never raise; the next valid frame decodes")
@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_never_raise_and_next_frame_decodes(junk: bytes) -> None:
    rx = MavlinkWire(2, 1)
    good = b"".join(frames(actuator(7)))
    assert all(m.get_type() != "HIL_ACTUATOR_CONTROLS" for m in rx.parse(junk))
    assert [a.seq for a in decode_all(rx, good)] == [7]


@pytest.mark.reliability(area="Decoders",
                         row="MAVLink: each corruption of a frame (bit flip, truncation)",
                         expected="rejected and counted; the next frame decodes")
@settings(max_examples=200, deadline=None)
@given(st.data())
def test_corrupted_frame_is_rejected_and_counted(data: st.DataObject) -> None:
    frame = bytearray(frames(actuator(1))[0])
    pos = data.draw(st.integers(1, len(frame) - 1), label="pos")  # keep the magic byte
    frame[pos] ^= data.draw(st.integers(1, 255), label="flip")
    rx = MavlinkWire(2, 1)
    accepted = rx.parse(bytes(frame))
    if accepted:  # a flip in seq/sysid/compid is covered by the CRC too; only the id can escape
        pytest.fail(f"corruption at byte {pos} accepted: {accepted}")
    assert sum(rx.rejected.values()) >= 1
    assert [a.seq for a in decode_all(rx, b"".join(frames(actuator(2))))] == [2]


@pytest.mark.reliability(area="Decoders",
                         row="MAVLink: garbage / truncated / bad CRC / unknown id",
                         expected="each counted by its reason")
def test_each_reject_reason_is_counted() -> None:
    rx = MavlinkWire(2, 1)
    good = frames(actuator(1))[0]
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    unknown = bytearray(good)
    unknown[7:10] = (60999).to_bytes(3, "little")  # id no dialect defines
    rx.parse(b"\x00garbage\x01")
    rx.parse(good[:-5])  # truncated datagram
    rx.parse(bad_crc)
    rx.parse(bytes(unknown))
    assert rx.rejected["garbage"] == 1
    assert rx.rejected["truncated"] == 1
    assert rx.rejected["bad_crc"] == 1
    assert rx.rejected["unknown_id"] == 1
    assert rx.parse(good)[0].get_type() == "HIL_ACTUATOR_CONTROLS"


def test_garbage_between_frames_in_one_datagram() -> None:
    rx = MavlinkWire(2, 1)
    a, b = frames(actuator(1))[0], frames(actuator(2))[0]
    got = decode_all(rx, b"\x13\x37" + a + b"noise" + b)
    assert [x.seq for x in got] == [1, 2]
    assert rx.rejected["garbage"] == 2


def signed_pair(**rx_kwargs) -> tuple[MavlinkWire, MavlinkWire]:
    tx = MavlinkWire(255, 190, SigningConfig(KEY, link_id=1))
    rx = MavlinkWire(1, 1, SigningConfig(KEY, **rx_kwargs))
    return tx, rx


def test_signed_frames_are_accepted() -> None:
    tx, rx = signed_pair()
    data = b"".join(frames(sensor(1), tx))
    assert [f.seq for f in decode_all(rx, data)] == [1]
    assert not rx.rejected


@pytest.mark.reliability(area="Security",
                         row="signed operator link: an unsigned frame",
                         expected="rejected and counted")
def test_unsigned_frames_rejected_when_signing_required() -> None:
    _, rx = signed_pair()
    assert rx.parse(b"".join(frames(sensor(1)))) == []
    assert rx.rejected["unsigned"] == 2


def test_allow_unsigned_ids_pass() -> None:
    _, rx = signed_pair(allow_unsigned=frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS}))
    radio = mav.MAVLink_radio_status_message(200, 190, 0, 0, 0, 0, 0)
    assert [m.get_type() for m in rx.parse(MavlinkWire(3, 68).pack([radio])[0])] == ["RADIO_STATUS"]


@pytest.mark.reliability(area="Security",
                         row="signed operator link: a frame signed with the wrong key",
                         expected="rejected and counted")
def test_wrongly_signed_frames_rejected() -> None:
    wrong = MavlinkWire(255, 190, SigningConfig(passphrase_key("not the key")))
    _, rx = signed_pair()
    assert rx.parse(b"".join(frames(sensor(1), wrong))) == []
    assert rx.rejected["bad_signature"] == 2


@pytest.mark.reliability(area="Security",
                         row="signed operator link: a replayed frame",
                         expected="rejected and counted")
def test_replayed_frames_rejected() -> None:
    tx, rx = signed_pair()
    data = b"".join(frames(actuator(4), tx))
    assert len(rx.parse(data)) == 1
    assert rx.parse(data) == []
    assert rx.rejected["replay"] == 1
    assert len(rx.parse(b"".join(frames(actuator(5), tx)))) == 1  # fresh frames still pass


def test_stale_new_stream_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    tx, rx = signed_pair()
    two_minutes_ago = signing_timestamp_now() - 120 * 100_000
    monkeypatch.setattr(wire_module, "signing_timestamp_now", lambda: two_minutes_ago)
    frame = frames(actuator(1), tx)[0]
    monkeypatch.undo()
    assert rx.parse(frame) == []
    assert rx.rejected["replay"] == 1


@pytest.mark.reliability(area="Security",
                         row="signed operator link: a forged timestamp",
                         expected="cannot advance the stream; the genuine sender is not locked out")
def test_forged_frame_cannot_advance_stream_timestamp() -> None:
    tx, rx = signed_pair()
    assert len(rx.parse(frames(actuator(1), tx)[0])) == 1
    forged = bytearray(frames(actuator(2), tx)[0])
    forged[-12:-6] = (2**47).to_bytes(6, "little")  # far-future timestamp, signature now wrong
    assert rx.parse(bytes(forged)) == []
    assert rx.rejected["bad_signature"] == 1
    assert len(rx.parse(frames(actuator(3), tx)[0])) == 1  # genuine sender not locked out


@pytest.mark.reliability(area="Security",
                         row="signing keys",
                         expected="from a file (hex or raw), never from code")
def test_key_files(tmp_path) -> None:
    hexfile = tmp_path / "key.hex"
    hexfile.write_text(KEY.hex() + "\n")
    raw = tmp_path / "key.bin"
    raw.write_bytes(KEY)
    assert load_key(hexfile) == KEY == load_key(raw)
    assert SigningConfig.from_key_file(hexfile, link_id=3).link_id == 3
    (tmp_path / "short").write_bytes(b"abc")
    with pytest.raises(ValueError):
        load_key(tmp_path / "short")


def test_signature_block_layout() -> None:
    tx, _ = signed_pair()
    frame = frames(actuator(1), tx)[0]
    assert frame[2] & mav.MAVLINK_IFLAG_SIGNED
    assert frame[-13] == 1  # link id
    (low, high) = struct.unpack("<IH", frame[-12:-6])
    assert abs((low | high << 32) - signing_timestamp_now()) < 100_000 * 5
