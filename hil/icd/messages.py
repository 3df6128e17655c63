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
from dataclasses import dataclass, fields, replace
from enum import IntEnum, IntFlag

NAN = math.nan


class SensorValid(IntFlag):
    """Validity bits of a SensorFrame (dialect enum SUBEPS_SENSOR_VALID)."""

    DEPTH = 1
    ATTITUDE = 2
    RATES = 4
    SPEED = 8
    VEL_VW = 16
    STERN_PLANE = 32
    SAIL_PLANE = 64
    RUDDER = 128
    SHAFT = 256
    MBT = 512
    HP_AIR = 1024
    FLOOD_SENSOR = 2048
    ALL = 4095


class EpsLimit(IntFlag):
    """Limits the EPS is holding (SUBEPS_EPS_LIMIT); HI/LO = upper/lower boundary."""

    SPEED_HI = 1
    SPEED_LO = 2
    DEPTH_HI = 4
    DEPTH_LO = 8
    PITCH_HI = 16
    PITCH_LO = 32
    OVERRIDE = 64


class EpsChannel(IntFlag):
    """EPS channels, used for per-channel flags such as convergence (SUBEPS_EPS_CHANNEL)."""

    SPEED = 1
    DEPTH = 2
    PITCH = 4
    ALL = 7


class ControlMode(IntEnum):
    """Firmware control mode (SUBEPS_CONTROL_MODE), reported in actuator frames and HEARTBEAT."""

    SAFE = 0
    MANUAL = 1
    AUTOPILOT = 2
    RECOVERY = 3


class Failsafe(IntFlag):
    """Failsafe / casualty conditions the firmware is acting on (SUBEPS_FAILSAFE)."""

    SENSOR_STALE = 1
    SENSOR_INVALID = 2
    LINK_LOSS = 4
    ACTUATOR_DISAGREE = 8
    OUT_OF_RANGE = 16
    JAM_DETECTED = 32
    FLOODING_DETECTED = 64
    EPS_OVERRIDDEN = 128


class EpsOverride(IntEnum):
    """Operator request about envelope protection (SUBEPS_EPS_OVERRIDE)."""

    UNCHANGED = 0
    ENGAGE = 1
    RELEASE = 2


class Severity(IntEnum):
    """STATUSTEXT severity, identical to MAVLink's MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """Plant → firmware measurements for lockstep step ``seq``."""

    seq: int
    time_usec: int
    depth_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    p_radps: float
    q_radps: float
    r_radps: float
    speed_mps: float
    stern_plane_rad: float
    sail_plane_rad: float
    rudder_rad: float
    shaft_rpm: float
    mbt_fwd_water_frac: float
    mbt_aft_water_frac: float
    hp_air_bar: float
    flood_alarm: int = 0
    valid_flags: int = int(SensorValid.ALL)
    v_mps: float = NAN
    w_mps: float = NAN


# Which SensorFrame fields each validity bit covers.
SENSOR_GROUPS: dict[SensorValid, tuple[str, ...]] = {
    SensorValid.DEPTH: ("depth_m",),
    SensorValid.ATTITUDE: ("roll_rad", "pitch_rad", "yaw_rad"),
    SensorValid.RATES: ("p_radps", "q_radps", "r_radps"),
    SensorValid.SPEED: ("speed_mps",),
    SensorValid.VEL_VW: ("v_mps", "w_mps"),
    SensorValid.STERN_PLANE: ("stern_plane_rad",),
    SensorValid.SAIL_PLANE: ("sail_plane_rad",),
    SensorValid.RUDDER: ("rudder_rad",),
    SensorValid.SHAFT: ("shaft_rpm",),
    SensorValid.MBT: ("mbt_fwd_water_frac", "mbt_aft_water_frac"),
    SensorValid.HP_AIR: ("hp_air_bar",),
}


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


@dataclass(frozen=True, slots=True)
class ActuatorFrame:
    """Firmware → plant commands answering sensor frame ``seq`` (same ``time_usec``).

    Valve commands are opening fractions 0..1 (0/1 for on-off valves).
    """

    seq: int
    time_usec: int
    stern_plane_cmd_rad: float
    sail_plane_cmd_rad: float
    rudder_cmd_rad: float
    rpm_cmd: float
    blow_fwd: float = 0.0
    blow_aft: float = 0.0
    vent_fwd: float = 0.0
    vent_aft: float = 0.0
    control_mode: int = int(ControlMode.AUTOPILOT)
    failsafe_flags: int = 0
    lockstep: bool = True


@dataclass(frozen=True, slots=True)
class EpsStatus:
    """Firmware → GCS: what the envelope protection is doing at tick ``seq``.

    Margins are distance to the nearest boundary (negative: beyond it); ``trim_*`` are the
    predicted dynamic-trim values; ``*_requested_*`` / ``*_limited_*`` the commands before and
    after limiting; ``converged`` holds one EpsChannel bit per channel whose fixed-point
    iteration converged, ``iterations`` the largest iteration count used.
    """

    seq: int
    time_usec: int
    active_limits: int
    speed_margin_mps: float
    depth_margin_m: float
    pitch_margin_rad: float
    trim_speed_mps: float
    trim_depth_m: float
    trim_pitch_rad: float
    speed_requested_mps: float
    depth_requested_m: float
    pitch_requested_rad: float
    speed_limited_mps: float
    depth_limited_m: float
    pitch_limited_rad: float
    converged: int = int(EpsChannel.ALL)
    iterations: int = 0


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
    "StatusText",
    "VehicleTelemetry",
    "field_names",
    "normalise_validity",
]
