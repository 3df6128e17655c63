"""The signal vocabulary: every vector and enum the firmware and its ICD exchange, declared once.

Like a PX4 ``.msg`` file, each signal group lists its fields with the unit in the name and in
``unit``, and what it means. From these declarations come the firmware's record types (the
compiled tick addresses ``sensor.depth_m``, never ``sensor[0]``), the ICD dataclasses of
:mod:`subeps.hil.icd.messages` (their field lists are built from the groups), the log and CSV
headers and the summary keys; tests check that the MAVLink dialect (``subeps.xml``) and the CAN
DBC carry the same fields and enum values.

The enums are ``IntEnum``/``IntFlag`` classes; compiled code uses the plain ``int`` constants
derived from them below (numba freezes module-level ints), so each value is written once.

Units: SI, angles in rad, depth positive down, plane angles positive = dive. Plausibility ranges
of the sensor fields are data with their source (``sensor_limits.toml``), not literals here.
"""

from __future__ import annotations

import math
from collections import namedtuple
from dataclasses import dataclass
from enum import IntEnum, IntFlag

import numpy as np

KNOT_MPS = 1852.0 / 3600.0
"""One knot in m/s (the international nautical mile, 1852 m, per hour)."""


# ---------------------------------------------------------------------------------- enums
class SensorValid(IntFlag):
    """Validity bits of a sensor frame, one per measurement group (SUBEPS_SENSOR_VALID)."""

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
    """EPS channels, for per-channel flags such as convergence (SUBEPS_EPS_CHANNEL)."""

    SPEED = 1
    DEPTH = 2
    PITCH = 4
    ALL = 7


class SoeBoundary(IntEnum):
    """Which boundary of its SOE table the EPS limits to (SUBEPS_SOE_BOUNDARY)."""

    NONE = 0
    NOMINAL = 1
    ROBUST = 2


class ControlMode(IntEnum):
    """Control mode on the wire (SUBEPS_CONTROL_MODE): actuator frames and HEARTBEAT."""

    SAFE = 0
    MANUAL = 1
    AUTOPILOT = 2
    RECOVERY = 3


class Failsafe(IntFlag):
    """Failsafe and casualty conditions the firmware is acting on (SUBEPS_FAILSAFE)."""

    SENSOR_STALE = 1
    SENSOR_INVALID = 2
    INTERNAL_ERROR = 4
    ACTUATOR_DISAGREE = 8
    JAM_DETECTED = 32
    FLOODING_DETECTED = 64
    EPS_OVERRIDDEN = 128


class EpsOverride(IntEnum):
    """Operator request about envelope protection (SUBEPS_EPS_OVERRIDE)."""

    UNCHANGED = 0
    ENGAGE = 1
    RELEASE = 2


class MavResult(IntEnum):
    """Result of an operator command, sent back in COMMAND_ACK (MAVLink common MAV_RESULT)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


class OverrideState(IntEnum):
    """State of the EPS override procedure (:mod:`subeps.firmware_py.override`)."""

    IDLE = 0
    ARMED = 1
    ENGAGED = 2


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


class Mode(IntEnum):
    """The firmware's mode.

    NORMAL: autopilot under the EPS. FAILSAFE: sensors stale, the safe state. RECOVERY: a
    casualty's recovery procedure has control (which casualty: :class:`Casualty`). HOLD: the
    procedure has ended with the boat safe; it is held there until the operator acknowledges,
    and then control returns to NORMAL (with a jammed surface left out of the autopilot).
    """

    NORMAL = 0
    FAILSAFE = 1
    RECOVERY = 2
    HOLD = 3


class Casualty(IntEnum):
    """The casualty the firmware has detected and answers (NONE in normal running).

    STERN_JAM and SAIL_JAM: the plane is found jammed while it still runs away; the firmware
    answers with what both directions' recoveries share and names the direction once the plane
    has stopped (a runaway can pass through the middle on its way to the other side)."""

    NONE = 0
    STERN_JAM_DIVE = 1
    STERN_JAM_RISE = 2
    SAIL_JAM_DIVE = 3
    SAIL_JAM_RISE = 4
    RUDDER_JAM = 5
    FLOODING = 6
    STERN_JAM = 7
    SAIL_JAM = 8


CONTROL_MODE = {Mode.NORMAL: ControlMode.AUTOPILOT, Mode.FAILSAFE: ControlMode.SAFE,
                Mode.RECOVERY: ControlMode.RECOVERY, Mode.HOLD: ControlMode.RECOVERY}
"""The wire's control mode of each firmware mode."""

# plain ints for compiled code (numba freezes module-level ints at compile time)
MODE_NORMAL, MODE_FAILSAFE, MODE_RECOVERY, MODE_HOLD = (int(m) for m in Mode)
(CASUALTY_NONE, CASUALTY_STERN_JAM_DIVE, CASUALTY_STERN_JAM_RISE, CASUALTY_SAIL_JAM_DIVE,
 CASUALTY_SAIL_JAM_RISE, CASUALTY_RUDDER_JAM, CASUALTY_FLOODING, CASUALTY_STERN_JAM,
 CASUALTY_SAIL_JAM) = (int(c) for c in Casualty)
FS_SENSOR_STALE = int(Failsafe.SENSOR_STALE)
FS_SENSOR_INVALID = int(Failsafe.SENSOR_INVALID)
FS_INTERNAL_ERROR = int(Failsafe.INTERNAL_ERROR)
FS_ACTUATOR_DISAGREE = int(Failsafe.ACTUATOR_DISAGREE)
FS_JAM_DETECTED = int(Failsafe.JAM_DETECTED)
FS_FLOODING_DETECTED = int(Failsafe.FLOODING_DETECTED)
FS_EPS_OVERRIDDEN = int(Failsafe.EPS_OVERRIDDEN)
LIMIT_SPEED_HI, LIMIT_SPEED_LO = int(EpsLimit.SPEED_HI), int(EpsLimit.SPEED_LO)
LIMIT_DEPTH_HI, LIMIT_DEPTH_LO = int(EpsLimit.DEPTH_HI), int(EpsLimit.DEPTH_LO)
LIMIT_PITCH_HI, LIMIT_PITCH_LO = int(EpsLimit.PITCH_HI), int(EpsLimit.PITCH_LO)
LIMIT_OVERRIDE = int(EpsLimit.OVERRIDE)
CHANNEL_SPEED, CHANNEL_DEPTH, CHANNEL_PITCH = (int(EpsChannel.SPEED), int(EpsChannel.DEPTH),
                                               int(EpsChannel.PITCH))
OVERRIDE_IDLE, OVERRIDE_ARMED, OVERRIDE_ENGAGED = (int(s) for s in OverrideState)


# ---------------------------------------------------------------------------------- groups
@dataclass(frozen=True)
class Signal:
    """One field of a signal group: name (unit suffix), unit, meaning; ``group`` is the
    validity bit that covers a sensor field; ``wire`` says whether it goes on the ICD."""

    name: str
    unit: str
    doc: str
    group: SensorValid | None = None
    wire: bool = True
    dtype: str = "f8"


@dataclass(frozen=True)
class SignalGroup:
    """An ordered group of signals, with its numpy record type."""

    name: str
    doc: str
    signals: tuple[Signal, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.signals)

    @property
    def wire_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.signals if s.wire)

    @property
    def dtype(self) -> np.dtype:
        return np.dtype([(s.name, s.dtype) for s in self.signals], align=True)

    def unit(self, name: str) -> str:
        return self[name].unit

    @property
    def index(self):
        """Named positions of the fields in a flat float vector of this group
        (``SENSOR.index.depth_m``): a namedtuple, frozen as constants by compiled code."""
        return namedtuple(f"{self.name.title().replace('_', '')}Index", self.names)(
            *range(len(self.signals)))

    def __getitem__(self, name: str) -> Signal:
        for s in self.signals:
            if s.name == name:
                return s
        raise KeyError(f"{self.name}: no signal {name!r}")

    def new(self, fill: float = math.nan) -> np.ndarray:
        """A 1-element record array of this group, every float field ``fill``."""
        a = np.zeros(1, dtype=self.dtype)
        for s in self.signals:
            if s.dtype == "f8":
                a[s.name] = fill
        return a


_V = SensorValid
SENSOR = SignalGroup("sensor", "Plant → firmware: what the boat's instruments report.", (
    Signal("depth_m", "m", "depth gauge: axis depth from sea pressure, positive down", _V.DEPTH),
    Signal("roll_rad", "rad", "INS/AHRS roll φ", _V.ATTITUDE),
    Signal("pitch_rad", "rad", "INS/AHRS pitch θ, bow up positive", _V.ATTITUDE),
    Signal("yaw_rad", "rad", "INS/AHRS heading ψ", _V.ATTITUDE),
    Signal("p_radps", "rad/s", "INS roll rate p", _V.RATES),
    Signal("q_radps", "rad/s", "INS pitch rate q", _V.RATES),
    Signal("r_radps", "rad/s", "INS yaw rate r", _V.RATES),
    Signal("speed_mps", "m/s", "EM log: surge speed through water u", _V.SPEED),
    Signal("stern_plane_rad", "rad", "stern-plane position feedback (+ dive)", _V.STERN_PLANE),
    Signal("sail_plane_rad", "rad", "sail-plane position feedback (+ dive)", _V.SAIL_PLANE),
    Signal("rudder_rad", "rad", "rudder position feedback", _V.RUDDER),
    Signal("shaft_rpm", "rpm", "shaft tachometer, negative astern", _V.SHAFT),
    Signal("mbt_fwd_water_frac", "1", "forward MBT group water fill 0..1", _V.MBT),
    Signal("mbt_aft_water_frac", "1", "aft MBT group water fill 0..1", _V.MBT),
    Signal("hp_air_bar", "bar", "HP air bank pressure (the lower bank)", _V.HP_AIR),
    Signal("v_mps", "m/s", "INS/DVL sway velocity v through water (body y)", _V.VEL_VW),
    Signal("w_mps", "m/s", "INS/DVL heave velocity w through water (body z)", _V.VEL_VW),
))

COMMAND = SignalGroup("command", "Firmware → plant: actuator commands of one tick.", (
    Signal("stern_plane_cmd_rad", "rad", "stern-plane order (+ dive)"),
    Signal("sail_plane_cmd_rad", "rad", "sail-plane order (+ dive)"),
    Signal("rudder_cmd_rad", "rad", "rudder order"),
    Signal("rpm_cmd", "rpm", "shaft speed order, negative astern"),
    Signal("blow_fwd", "1", "forward MBT blow valve opening 0..1"),
    Signal("blow_aft", "1", "aft MBT blow valve opening 0..1"),
    Signal("vent_fwd", "1", "forward MBT vent valve opening 0..1"),
    Signal("vent_aft", "1", "aft MBT vent valve opening 0..1"),
))

ORDER = SignalGroup("order", "The operator's orders inside the firmware (NaN: none given).", (
    Signal("depth_m", "m", "depth order"),
    Signal("speed_mps", "m/s", "speed order"),
    Signal("heading_rad", "rad", "heading order"),
    Signal("pitch_rad", "rad", "pitch order: flies a pitch instead of the depth loop"),
))

EPS_STATUS = SignalGroup("eps_status", "What the envelope protection is doing this tick.", (
    Signal("active_limits", "", "EpsLimit bits of the limits holding a command", dtype="i8"),
    Signal("speed_margin_mps", "m/s", "speed order's distance to the nearest speed limit"),
    Signal("depth_margin_m", "m", "depth's distance to the deep limit (negative beyond)"),
    Signal("pitch_margin_rad", "rad", "pitch's distance to the pitch limit"),
    Signal("trim_speed_mps", "m/s", "predicted dynamic-trim speed"),
    Signal("trim_depth_m", "m", "predicted dynamic-trim depth"),
    Signal("trim_pitch_rad", "rad", "predicted dynamic-trim pitch"),
    Signal("speed_requested_mps", "m/s", "speed order before limiting"),
    Signal("depth_requested_m", "m", "depth order before limiting"),
    Signal("pitch_requested_rad", "rad", "pitch command before limiting"),
    Signal("speed_limited_mps", "m/s", "speed order after limiting"),
    Signal("depth_limited_m", "m", "depth order after limiting"),
    Signal("pitch_limited_rad", "rad", "pitch command after limiting"),
    Signal("converged", "", "EpsChannel bits of the channels whose solves converged", dtype="i8"),
    Signal("iterations", "", "largest fixed-point iteration count of the tick", dtype="i8"),
    Signal("soe_table_id", "", "the SOE table the limits come from: the first 4 bytes of its "
           "file's sha256, big-endian (soe_table.table_id); 0 with the EPS off", dtype="i8"),
    Signal("soe_boundary", "", "SoeBoundary of the table the EPS limits to (NONE: EPS off)",
           dtype="i8"),
    Signal("soe_samples", "", "robust samples the table was built from (0: nominal boundary "
           "or EPS off)", dtype="i8"),
    Signal("speed_hi_mps", "m/s", "upper speed limit command", wire=False),
    Signal("speed_lo_mps", "m/s", "lower speed limit command", wire=False),
    Signal("depth_hi_m", "m", "deep depth limit command", wire=False),
    Signal("depth_lo_m", "m", "shallow depth limit command", wire=False),
    Signal("pitch_hi_rad", "rad", "bow-up pitch limit command", wire=False),
    Signal("pitch_lo_rad", "rad", "bow-down pitch limit command", wire=False),
    Signal("z_max_m", "m", "SOE deep boundary at the present speed", wire=False),
    Signal("z_min_m", "m", "SOE shallow boundary at the present speed", wire=False),
    Signal("interventions", "", "limit activations so far, all channels", wire=False,
           dtype="i8"),
))


def limit_bit_names(bits: int) -> list[str]:
    """Names of the EpsLimit bits set in ``bits`` (reports)."""
    return [m.name for m in EpsLimit if m.value & int(bits)]


def failsafe_names(bits: int) -> list[str]:
    """Names of the Failsafe bits set in ``bits`` (reports)."""
    return [m.name.lower() for m in Failsafe if m.value & int(bits)]


SNS = SENSOR.index
"""Positions of the sensor fields in the firmware's sensor vector (compiled code)."""
CMD = COMMAND.index
"""Positions of the command fields in the firmware's command vector (compiled code)."""
ORD = ORDER.index
"""Positions of the order fields in the firmware's order vector (compiled code)."""
N_SENSOR, N_COMMAND, N_ORDER = len(SENSOR.signals), len(COMMAND.signals), len(ORDER.signals)
