"""Typed ICD messages shared by the firmware, the plant and the ground station.

Every link back end (MAVLink, CAN, in-process) carries exactly these types; the wire layouts
live in ``subeps.xml`` and ``subeps.dbc`` next to this file. Like uORB topics, field names carry
their units (``_m``, ``_rad``, ``_radps``, ``_mps``, ``_bar``, ``_usec``) and angles follow SNAME
conventions: roll/pitch/yaw in the NED frame, z (depth) positive down, body rates p, q, r.

``seq`` is the lockstep step index k: the plant stamps sensor frame k, the firmware answers with
actuator frame k. ``time_usec`` is the plant's simulated time for step k (never wall-clock).

A SensorFrame measurement group whose bit in ``valid_flags`` is clear carries no value: it reads
NaN after any link, and encoders clear the bit of a group that holds a non-finite value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, make_dataclass, replace

from subeps.firmware_py.signals import (
    COMMAND,
    EPS_STATUS,
    SENSOR,
    ControlMode,
    EpsChannel,
    EpsLimit,
    EpsOverride,
    Failsafe,
    SensorValid,
    Severity,
    SoeBoundary,
)

NAN = math.nan


def _frame_class(name: str, doc: str, head, signals, tail, default: float = NAN) -> type:
    """An ICD dataclass whose middle fields are a signal group's wire fields (floats)."""
    cls = make_dataclass(name, [*head, *[(n, float, field(default=default)) for n in signals],
                                *tail], frozen=True, slots=True)
    cls.__doc__ = doc
    cls.__module__ = __name__
    return cls


SensorFrame = _frame_class(
    "SensorFrame", "Plant → firmware measurements for lockstep step ``seq`` (fields: "
    "signals.SENSOR).", (("seq", int), ("time_usec", int)), SENSOR.wire_names,
    (("flood_alarm", int, field(default=0)),
     ("valid_flags", int, field(default=int(SensorValid.ALL)))))

SENSOR_GROUPS: dict[SensorValid, tuple[str, ...]] = {
    g: tuple(sig.name for sig in SENSOR.signals if sig.group == g)
    for g in SensorValid if g not in (SensorValid.ALL, SensorValid.FLOOD_SENSOR)}
"""Which SensorFrame fields each validity bit covers (from signals.SENSOR)."""


_GROUPS: tuple[tuple[int, tuple[str, ...]], ...] = tuple(
    (int(bit), names) for bit, names in SENSOR_GROUPS.items()
)


_GROUP_FIELDS = tuple(n for _, names in _GROUPS for n in names)
_ALL_GROUP_BITS = sum(bit for bit, _ in _GROUPS)


def normalise_validity(frame: SensorFrame) -> SensorFrame:
    """Apply the validity rule: non-finite group → bit cleared; cleared bit → NaN values."""
    valid = frame.valid_flags
    if valid & _ALL_GROUP_BITS == _ALL_GROUP_BITS and math.isfinite(
        sum([getattr(frame, n) for n in _GROUP_FIELDS])
    ):
        return frame  # common case: everything valid and finite
    for bit, names in _GROUPS:
        if valid & bit and not all(math.isfinite(getattr(frame, n)) for n in names):
            valid &= ~bit
    nans = {
        n: NAN
        for bit, names in _GROUPS
        if not valid & bit
        for n in names
        if not math.isnan(getattr(frame, n))
    }
    if valid == frame.valid_flags and not nans:
        return frame
    return replace(frame, valid_flags=valid, **nans)


ActuatorFrame = _frame_class(
    "ActuatorFrame", "Firmware → plant commands answering sensor frame ``seq`` (same "
    "``time_usec``; fields: signals.COMMAND). Valve commands are opening fractions 0..1.",
    (("seq", int), ("time_usec", int)), COMMAND.wire_names,
    (("control_mode", int, field(default=int(ControlMode.AUTOPILOT))),
     ("failsafe_flags", int, field(default=0)), ("lockstep", bool, field(default=True))),
    default=0.0)


def _status_field(name: str) -> tuple:
    i8 = EPS_STATUS[name].dtype == "i8"
    return name, int if i8 else float, field(default=0 if i8 else NAN)


EpsStatus = _frame_class(
    "EpsStatus", "Firmware → GCS: what the envelope protection is doing at tick ``seq`` "
    "(fields: the wire fields of signals.EPS_STATUS; ``active_limits`` EpsLimit bits, "
    "``converged`` EpsChannel bits, ``iterations`` the largest count of the tick). The SOE "
    "table the status was computed against: ``soe_table_id`` the first 4 bytes, big-endian, of "
    "the sha256 of the table file's bytes (its first 8 hex digits, as the firmware's start-up "
    "STATUSTEXT writes it: \"table id xxxxxxxx\"), ``soe_boundary`` a SoeBoundary (1 nominal, "
    "2 robust), ``soe_samples`` the robust samples it was built from (0 for nominal); all "
    "three 0 with the EPS off.",
    (("seq", int), ("time_usec", int)), (),
    [_status_field(n) for n in EPS_STATUS.wire_names])


@dataclass(frozen=True, slots=True)
class BallastStatus:
    """Firmware → GCS: main ballast tanks, HP air and flooding alarms."""

    time_usec: int
    mbt_fwd_water_frac: float
    mbt_aft_water_frac: float
    hp_air_bar: float
    blow_fwd: float
    blow_aft: float
    vent_fwd: float
    vent_aft: float
    flood_alarm: int = 0


@dataclass(frozen=True, slots=True)
class OperatorOrder:
    """GCS → firmware: helmsman / autopilot orders; NaN leaves an order unchanged."""

    depth_m: float = NAN
    speed_kn: float = NAN
    heading_deg: float = NAN
    pitch_deg: float = NAN
    eps_override: int = int(EpsOverride.UNCHANGED)
    apply_at_s: float = NAN
    """Simulated time the order applies from (the firmware queues it); NaN: at once."""
    acknowledge: bool = False
    """Acknowledge the ended casualty recovery: control returns to the autopilot."""


@dataclass(frozen=True, slots=True)
class CommandAck:
    """Firmware → GCS acknowledgement of an order (MAVLink COMMAND_ACK; MAV_RESULT codes)."""

    command: int
    result: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Presence of a node (MAVLink HEARTBEAT); ``mav_type`` 12 = MAV_TYPE_SUBMARINE, 6 = GCS."""

    mav_type: int
    control_mode: int = int(ControlMode.SAFE)
    system_status: int = 3  # MAV_STATE_STANDBY


@dataclass(frozen=True, slots=True)
class VehicleTelemetry:
    """Firmware → GCS navigation display (MAVLink ATTITUDE + VFR_HUD), millisecond time."""

    time_usec: int
    depth_m: float
    depth_rate_mps: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    p_radps: float
    q_radps: float
    r_radps: float
    speed_mps: float


@dataclass(frozen=True, slots=True)
class StatusText:
    """Operator-facing warning or notice (MAVLink STATUSTEXT; long texts are chunked)."""

    severity: int
    text: str


IcdMessage = (
    SensorFrame
    | ActuatorFrame
    | EpsStatus
    | BallastStatus
    | OperatorOrder
    | CommandAck
    | Heartbeat
    | VehicleTelemetry
    | StatusText
)

ICD_TYPES: tuple[type, ...] = (
    SensorFrame,
    ActuatorFrame,
    EpsStatus,
    BallastStatus,
    OperatorOrder,
    CommandAck,
    Heartbeat,
    VehicleTelemetry,
    StatusText,
)


def field_names(cls: type) -> tuple[str, ...]:
    """Field names of an ICD dataclass, in declaration order."""
    return tuple(f.name for f in fields(cls))


__all__ = [
    "ICD_TYPES",
    "NAN",
    "SENSOR_GROUPS",
    "ActuatorFrame",
    "BallastStatus",
    "CommandAck",
    "ControlMode",
    "EpsChannel",
    "EpsLimit",
    "EpsOverride",
    "EpsStatus",
    "Failsafe",
    "Heartbeat",
    "IcdMessage",
    "OperatorOrder",
    "SensorFrame",
    "SensorValid",
    "Severity",
    "SoeBoundary",
    "StatusText",
    "VehicleTelemetry",
    "field_names",
    "normalise_validity",
]
