"""Every ICD message survives MAVLink 2 encode → frame → parse → decode."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from icd_samples import (
    EXAMPLES,
    actuator,
    actuator_frames,
    assert_close,
    eps_statuses,
    sensor,
    sensor_frames,
)

from subeps.firmware_py.signals import KNOT_MPS
from subeps.hil.icd.generated import subeps_dialect as mav
from subeps.hil.icd.mavlink_codec import MavlinkCodec, euler_to_quaternion, quaternion_to_euler
from subeps.hil.icd.mavlink_wire import MavlinkWire
from subeps.hil.icd.messages import (
    OperatorOrder,
    SensorFrame,
    SensorValid,
    StatusText,
    normalise_validity,
)

SENSOR_TOL = {
    "depth_m": 0.0005,
    "roll_rad": 1e-4,
    "pitch_rad": 1e-4,
    "yaw_rad": 1e-4,
}


def roundtrip(msg, tx: MavlinkCodec | None = None, rx: MavlinkCodec | None = None):
    tx, rx = tx or MavlinkCodec(), rx or MavlinkCodec()
    wire_a, wire_b = MavlinkWire(1, 1), MavlinkWire(255, 190)
    parsed = wire_b.parse(b"".join(wire_a.pack(tx.encode(msg))))
    assert not wire_b.rejected
    out = [d for d in (rx.decode(m) for m in parsed) if d is not None]
    assert not rx.rejected and not rx.ignored
    return out


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_every_message_type_round_trips(msg) -> None:
    (got,) = roundtrip(msg)
    want = normalise_validity(msg) if isinstance(msg, SensorFrame) else msg
    assert_close(got, want, SENSOR_TOL, default=1e-5, angles=("roll_rad", "yaw_rad"))


@settings(max_examples=200, deadline=None)
@given(sensor_frames)
def test_sensor_frame_round_trip(frame: SensorFrame) -> None:
    (got,) = roundtrip(frame)
    want = normalise_validity(frame)
    assert got.valid_flags == want.valid_flags
    assert_close(got, want, SENSOR_TOL, default=1e-6, angles=("roll_rad", "yaw_rad"))


@settings(max_examples=200, deadline=None)
@given(actuator_frames)
def test_actuator_frame_round_trip_is_float32_exact(frame) -> None:
    (got,) = roundtrip(frame)
    assert (got.seq, got.time_usec, got.control_mode, got.failsafe_flags, got.lockstep) == (
        frame.seq,
        frame.time_usec,
        frame.control_mode,
        frame.failsafe_flags,
        frame.lockstep,
    )
    for name in ("stern_plane_cmd_rad", "rpm_cmd", "blow_fwd", "vent_aft"):
        assert getattr(got, name) == float(np.float32(getattr(frame, name)))


@settings(max_examples=100, deadline=None)
@given(eps_statuses)
def test_eps_status_round_trip(status) -> None:
    (got,) = roundtrip(status)
    assert_close(got, status, default=1e-9)  # float32: assert_close also allows 1e-6 relative


def test_actuator_frame_uses_hil_actuator_controls_with_lockstep_flag() -> None:
    (m,) = MavlinkCodec().encode(actuator(seq=0xDEADBEEF, failsafe_flags=0x81))
    assert m.get_type() == "HIL_ACTUATOR_CONTROLS"
    assert m.flags & mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
    assert m.flags >> 32 == 0xDEADBEEF and (m.flags >> 16) & 0xFF == 0x81
    assert m.mode & mav.MAV_MODE_FLAG_HIL_ENABLED


def test_sensor_frame_standard_fields_keep_their_meaning() -> None:
    state, plant = MavlinkCodec().encode(sensor(0, yaw_rad=math.pi / 2, speed_mps=5.0))
    assert state.get_type() == "HIL_STATE_QUATERNION" and plant.get_type() == "SUBEPS_HIL_PLANT"
    assert state.alt == -120_000  # mm, altitude = -depth
    assert state.vy > 490 and abs(state.vx) < 20  # heading east: NED velocity mostly east
    assert state.true_airspeed == round(100 * math.hypot(5.0, 0.05, -0.02))
    assert state.time_usec == plant.time_usec


def test_invalid_group_reads_nan_and_nan_clears_bit() -> None:
    frame = sensor(1, valid_flags=int(SensorValid.ALL & ~SensorValid.DEPTH), rudder_rad=math.nan)
    (got,) = roundtrip(frame)
    assert math.isnan(got.depth_m) and math.isnan(got.rudder_rad)
    assert not got.valid_flags & (SensorValid.DEPTH | SensorValid.RUDDER)
    assert got.valid_flags & SensorValid.ATTITUDE


def test_long_status_text_is_chunked_and_reassembled() -> None:
    text = "flooding aft compartment: emergency blow ordered, planes full rise, ahead full" * 2
    tx = MavlinkCodec()
    assert len(tx.encode(StatusText(2, text))) == math.ceil(len(text) / 50)
    (got,) = roundtrip(StatusText(2, text), tx=tx)
    assert got == StatusText(2, text)
    exact = "x" * 100  # a multiple of 50 needs an empty final chunk
    assert len(tx.encode(StatusText(6, exact))) == 3
    assert roundtrip(StatusText(6, exact)) == [StatusText(6, exact)]


def test_standard_commands_decode_to_partial_orders() -> None:
    rx = MavlinkCodec()

    def cmd(command: int, *params: float):
        padded = [*params, *[0.0] * (7 - len(params))]
        return mav.MAVLink_command_long_message(1, 1, command, 0, *padded)

    got = [
        rx.decode(cmd(mav.MAV_CMD_DO_CHANGE_SPEED, 0, 5.0, -1)),
        rx.decode(cmd(mav.MAV_CMD_CONDITION_YAW, 90)),
        rx.decode(cmd(mav.MAV_CMD_DO_CHANGE_ALTITUDE, -80)),
    ]
    assert got[0].speed_kn == pytest.approx(5.0 / KNOT_MPS) and math.isnan(got[0].depth_m)
    assert got[1].heading_deg == 90 and math.isnan(got[1].speed_kn)
    assert got[2].depth_m == 80
    assert isinstance(got[0], OperatorOrder)


def test_unpaired_parts_are_counted_not_decoded() -> None:
    rx = MavlinkCodec()
    state, plant = MavlinkCodec().encode(sensor(5))
    assert rx.decode(plant) is None  # plant part without its HIL_STATE_QUATERNION
    assert rx.decode(state) is None and rx.decode(state) is None  # second state: first orphaned
    assert rx.rejected["incomplete"] == 2
    assert rx.decode(plant).seq == 5  # the pair completes once both parts are in


def test_unmapped_messages_are_ignored_and_counted() -> None:
    rx = MavlinkCodec()
    assert rx.decode(mav.MAVLink_param_request_list_message(1, 1)) is None
    assert rx.ignored["PARAM_REQUEST_LIST"] == 1


@given(sensor_frames)
@settings(max_examples=100, deadline=None)
def test_quaternion_euler_round_trip(frame: SensorFrame) -> None:
    q = euler_to_quaternion(frame.roll_rad, frame.pitch_rad, frame.yaw_rad)
    assert sum(c * c for c in q) == pytest.approx(1.0)
    roll, pitch, yaw = quaternion_to_euler(q)
    assert pitch == pytest.approx(frame.pitch_rad, abs=1e-9)
    assert math.cos(roll - frame.roll_rad) == pytest.approx(1.0)
    assert math.cos(yaw - frame.yaw_rad) == pytest.approx(1.0)
