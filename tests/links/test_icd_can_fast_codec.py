"""The compiled CAN codec is bit-exact with cantools for any value, on encode and decode."""

from __future__ import annotations

import math
from dataclasses import fields

import can
from hypothesis import given, settings
from hypothesis import strategies as st
from icd_samples import actuator

from subeps.hil.icd.can_codec import CAN_GROUPS, CanCodec, _from_signal, frame_crc
from subeps.hil.icd.messages import ActuatorFrame, EpsStatus, SensorFrame

FAST, REF = CanCodec(), CanCodec(fast=False)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-10.0, 10.0)


def any_message(cls: type) -> st.SearchStrategy:
    """``cls`` with every field drawn from its whole type: NaN, ±inf, out of range included."""
    kw: dict[str, st.SearchStrategy] = {}
    for f in fields(cls):
        kind = str(f.type)
        if kind == "float":
            kw[f.name] = ANY_FLOAT
        elif kind == "bool":
            kw[f.name] = st.booleans()
        else:
            kw[f.name] = st.integers(-(2**64), 2**64) | st.integers(0, 255)
    kw["seq"] = st.integers(0, 2**32 - 1)
    return st.builds(cls, **kw)


def same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


def test_every_icd_frame_is_compiled() -> None:
    assert set(FAST._fast_by_id) == {
        FAST.db.get_message_by_name(n).frame_id for names in CAN_GROUPS.values() for n in names
    }
    assert not REF._fast_by_id


@settings(max_examples=300, deadline=None)
@given(st.one_of(any_message(SensorFrame), any_message(ActuatorFrame), any_message(EpsStatus)))
def test_encode_is_bit_exact_with_cantools(msg: object) -> None:
    got, want = FAST.encode(msg), REF.encode(msg)  # type: ignore[arg-type]
    assert [(f.arbitration_id, f.is_extended_id, f.dlc, bytes(f.data)) for f in got] == [
        (f.arbitration_id, f.is_extended_id, f.dlc, bytes(f.data)) for f in want
    ]


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(sorted(FAST._fast_by_id)), st.binary(min_size=8, max_size=8))
def test_decode_is_bit_exact_with_cantools(fid: int, data: bytes) -> None:
    cls = FAST._group_of[fid]
    types = FAST._types[cls]
    got = dict(FAST._fast_by_id[fid].decode(data))
    ref = FAST._by_id[fid].decode(data, decode_choices=True)
    want = {k: _from_signal(types[k], v) for k, v in ref.items() if k in types}
    assert got.keys() == want.keys()
    assert all(same(got[k], want[k]) for k in want), (got, want)


@settings(max_examples=200, deadline=None)
@given(st.one_of(any_message(SensorFrame), any_message(ActuatorFrame), any_message(EpsStatus)))
def test_fast_and_reference_decoders_agree(msg: object) -> None:
    frames = REF.encode(msg)  # type: ignore[arg-type]
    fast_rx, ref_rx = CanCodec(), CanCodec(fast=False)
    got = [m for m in (fast_rx.decode(f) for f in frames) if m is not None]
    want = [m for m in (ref_rx.decode(f) for f in frames) if m is not None]
    assert len(got) == len(want) == 1
    for f in fields(got[0]):
        assert same(getattr(got[0], f.name), getattr(want[0], f.name)), f.name
    assert fast_rx.rejected == ref_rx.rejected


def test_crc_is_still_checked_on_the_fast_path() -> None:
    frame = FAST.encode(actuator(5))[2]
    assert frame_crc(frame.arbitration_id, frame.data) == frame.data[0]
    data = bytearray(frame.data)
    data[3] ^= 1
    rx = CanCodec()
    bad = can.Message(arbitration_id=frame.arbitration_id, data=data, is_extended_id=False)
    assert rx.decode(bad) is None
    assert rx.rejected["bad_crc"] == 1
