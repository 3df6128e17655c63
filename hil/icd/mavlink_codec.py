"""Typed ICD messages ⇄ MAVLink messages of the subeps dialect (common.xml + subeps.xml).

Field maps (units and repurposed fields, see also the comment at the top of subeps.xml):

- SensorFrame → HIL_STATE_QUATERNION + SUBEPS_HIL_PLANT, paired by ``time_usec``.
  HIL_STATE_QUATERNION keeps its standard meaning: attitude quaternion (ZYX roll/pitch/yaw),
  body rates, ``alt`` = −depth [mm], ``vx/vy/vz`` = NED velocity [cm/s] from the body velocity,
  ``ind/true_airspeed`` = |V| through water [cm/s]; lat/lon/acc are 0 (not modelled).
  SUBEPS_HIL_PLANT adds seq, validity, body u/v/w (float, signed: astern is negative),
  actuator positions, shaft, ballast and flooding. The firmware reads depth, attitude and rates
  from HIL_STATE_QUATERNION and speeds from SUBEPS_HIL_PLANT.
- ActuatorFrame → HIL_ACTUATOR_CONTROLS: ``controls[0..7]`` = stern plane, sail plane, rudder
  [rad], rpm, blow fwd, blow aft, vent fwd, vent aft in physical units (not −1..1);
  ``flags`` = LOCKSTEP (bit 0) | control mode << 8 | failsafe << 16 | seq << 32;
  ``mode`` = MAV_MODE_FLAG bits for standard consumers (ignored on decode).
- OperatorOrder → COMMAND_LONG(MAV_CMD_SUBEPS_SET_ORDER); DO_CHANGE_SPEED, CONDITION_YAW
  (absolute) and DO_CHANGE_ALTITUDE (depth = −altitude) decode to partial orders too.
- VehicleTelemetry → ATTITUDE + VFR_HUD (sent together; VFR_HUD completes the pair).
- Heartbeat ↔ HEARTBEAT (custom_mode = SUBEPS_CONTROL_MODE), CommandAck ↔ COMMAND_ACK,
  StatusText ↔ STATUSTEXT (MAVLink 2 chunking for texts over 50 bytes),
  EpsStatus ↔ SUBEPS_EPS_STATUS (the SOE table's id, boundary and samples in its MAVLink 2
  extension fields: a frame of a sender built without them decodes to 0 = none; the samples
  saturate at 65535),
  BallastStatus ↔ SUBEPS_BALLAST_STATUS.

Values go through float32 on the wire; integers are rounded and saturated to their field.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

from subeps.firmware_py.signals import KNOT_MPS
from subeps.hil.icd.generated import subeps_dialect as mav
from subeps.hil.icd.messages import (
    NAN,
    ActuatorFrame,
    BallastStatus,
    CommandAck,
    ControlMode,
    EpsStatus,
    Heartbeat,
    IcdMessage,
    OperatorOrder,
    SensorFrame,
    SensorValid,
    StatusText,
    VehicleTelemetry,
    normalise_validity,
)

MSG = mav.MAVLink_message
STATUSTEXT_LEN = 50
SEQ_SHIFT = 32
MODE_SHIFT = 8
FAILSAFE_SHIFT = 16
Source = tuple[int, int]


def _sat(value: float, lo: int, hi: int) -> int:
    """Round to the nearest integer and saturate to [lo, hi]; NaN → 0."""
    if not math.isfinite(value):
        return 0 if math.isnan(value) else (hi if value > 0 else lo)
    return max(lo, min(hi, round(value)))


def _finite(value: float, default: float = 0.0) -> float:
    return value if math.isfinite(value) else default


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """ZYX (yaw-pitch-roll) Euler angles → unit quaternion [w, x, y, z]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def quaternion_to_euler(q: list[float]) -> tuple[float, float, float]:
    """Unit quaternion [w, x, y, z] → ZYX Euler angles (roll, pitch, yaw), yaw in (−π, π]."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def body_to_ned(roll: float, pitch: float, yaw: float, uvw: tuple[float, float, float]):
    """Rotate a body-frame vector into NED with the ZYX rotation matrix."""
    u, v, w = uvw
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    n = cy * cp * u + (cy * sp * sr - sy * cr) * v + (cy * sp * cr + sy * sr) * w
    e = sy * cp * u + (sy * sp * sr + cy * cr) * v + (sy * sp * cr - cy * sr) * w
    d = -sp * u + cp * sr * v + cp * cr * w
    return n, e, d


class MavlinkCodec:
    """Stateful translator between ICD messages and pymavlink message objects.

    ``encode`` returns the MAVLink messages for one ICD message, in sending order. ``decode``
    takes one received MAVLink message and returns an ICD message once all its parts arrived
    (multi-part messages are paired per source system/component). Valid MAVLink messages that
    map to nothing are counted in ``ignored``; broken pairings in ``rejected``.
    """

    def __init__(self, target_system: int = 1, target_component: int = 1) -> None:
        self.target_system = target_system
        self.target_component = target_component
        self.rejected: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self._hil_state: dict[Source, MSG] = {}
        self._attitude: dict[Source, MSG] = {}
        self._text_chunks: dict[tuple[Source, int], dict[int, bytes]] = {}
        self._text_id = 0

    # ---------------------------------------------------------------- encode
    def encode(self, msg: IcdMessage) -> list[MSG]:
        """MAVLink messages carrying ``msg``, in the order they must be sent."""
        encoder = _ENCODERS.get(type(msg))
        if encoder is None:
            raise TypeError(f"no MAVLink mapping for {type(msg).__name__}")
        return encoder(self, msg)

    def _encode_sensor(self, f: SensorFrame) -> list[MSG]:
        f = normalise_validity(f)
        ok = f.valid_flags
        att = (f.roll_rad, f.pitch_rad, f.yaw_rad) if ok & SensorValid.ATTITUDE else (0, 0, 0)
        uvw = (
            _finite(f.speed_mps),
            _finite(f.v_mps) if ok & SensorValid.VEL_VW else 0.0,
            _finite(f.w_mps) if ok & SensorValid.VEL_VW else 0.0,
        )
        ned = body_to_ned(*att, uvw)
        airspeed = _sat(100 * math.hypot(*uvw), 0, 0xFFFF)
        state = mav.MAVLink_hil_state_quaternion_message(
            time_usec=f.time_usec,
            attitude_quaternion=euler_to_quaternion(*att),
            rollspeed=f.p_radps,
            pitchspeed=f.q_radps,
            yawspeed=f.r_radps,
            lat=0,
            lon=0,
            alt=_sat(-1000 * f.depth_m, -(2**31), 2**31 - 1),
            vx=_sat(100 * ned[0], -32768, 32767),
            vy=_sat(100 * ned[1], -32768, 32767),
            vz=_sat(100 * ned[2], -32768, 32767),
            ind_airspeed=airspeed,
            true_airspeed=airspeed,
            xacc=0,
            yacc=0,
            zacc=0,
        )
        plant = mav.MAVLink_subeps_hil_plant_message(
            time_usec=f.time_usec,
            seq=f.seq & 0xFFFFFFFF,
            valid_flags=f.valid_flags & 0xFFFF,
            u=f.speed_mps,
            v=f.v_mps,
            w=f.w_mps,
            stern_plane=f.stern_plane_rad,
            sail_plane=f.sail_plane_rad,
            rudder=f.rudder_rad,
            shaft_rpm=f.shaft_rpm,
            mbt_fwd_water=f.mbt_fwd_water_frac,
            mbt_aft_water=f.mbt_aft_water_frac,
            hp_air=f.hp_air_bar,
            flood_alarm=f.flood_alarm & 0xFF,
        )
        return [state, plant]

    def _encode_actuator(self, a: ActuatorFrame) -> list[MSG]:
        controls = [
            a.stern_plane_cmd_rad,
            a.sail_plane_cmd_rad,
            a.rudder_cmd_rad,
            a.rpm_cmd,
            a.blow_fwd,
            a.blow_aft,
            a.vent_fwd,
            a.vent_aft,
        ] + [0.0] * 8
        flags = (
            (mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if a.lockstep else 0)
            | (a.control_mode & 0xFF) << MODE_SHIFT
            | (a.failsafe_flags & 0xFF) << FAILSAFE_SHIFT
            | (a.seq & 0xFFFFFFFF) << SEQ_SHIFT
        )
        mode = mav.MAV_MODE_FLAG_HIL_ENABLED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if a.control_mode != ControlMode.SAFE:
            mode |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        return [mav.MAVLink_hil_actuator_controls_message(a.time_usec, controls, mode, flags)]

    def _encode_eps(self, s: EpsStatus) -> list[MSG]:
        return [
            mav.MAVLink_subeps_eps_status_message(
                time_usec=s.time_usec,
                seq=s.seq & 0xFFFFFFFF,
                active_limits=s.active_limits & 0xFF,
                converged=s.converged & 0xFF,
                iterations=min(max(s.iterations, 0), 255),
                speed_margin=s.speed_margin_mps,
                depth_margin=s.depth_margin_m,
                pitch_margin=s.pitch_margin_rad,
                trim_speed=s.trim_speed_mps,
                trim_depth=s.trim_depth_m,
                trim_pitch=s.trim_pitch_rad,
                speed_requested=s.speed_requested_mps,
                depth_requested=s.depth_requested_m,
                pitch_requested=s.pitch_requested_rad,
                speed_limited=s.speed_limited_mps,
                depth_limited=s.depth_limited_m,
                pitch_limited=s.pitch_limited_rad,
                soe_table_id=s.soe_table_id & 0xFFFFFFFF,
                soe_samples=min(max(s.soe_samples, 0), 0xFFFF),
                soe_boundary=s.soe_boundary & 0xFF,
            )
        ]

    def _encode_ballast(self, b: BallastStatus) -> list[MSG]:
        return [
            mav.MAVLink_subeps_ballast_status_message(
                time_usec=b.time_usec,
                mbt_fwd_water=b.mbt_fwd_water_frac,
                mbt_aft_water=b.mbt_aft_water_frac,
                hp_air=b.hp_air_bar,
                blow_fwd=b.blow_fwd,
                blow_aft=b.blow_aft,
                vent_fwd=b.vent_fwd,
                vent_aft=b.vent_aft,
                flood_alarm=b.flood_alarm & 0xFF,
            )
        ]

    def _encode_order(self, o: OperatorOrder) -> list[MSG]:
        return [
            mav.MAVLink_command_long_message(
                self.target_system,
                self.target_component,
                mav.MAV_CMD_SUBEPS_SET_ORDER,
                0,
                o.depth_m,
                o.speed_kn,
                o.heading_deg,
                o.pitch_deg,
                float(o.eps_override),
                o.apply_at_s,
                1.0 if o.acknowledge else NAN,
            )
        ]

    def _encode_ack(self, a: CommandAck) -> list[MSG]:
        return [mav.MAVLink_command_ack_message(a.command, a.result)]

    def _encode_heartbeat(self, h: Heartbeat) -> list[MSG]:
        is_gcs = h.mav_type == mav.MAV_TYPE_GCS
        autopilot = mav.MAV_AUTOPILOT_INVALID if is_gcs else mav.MAV_AUTOPILOT_GENERIC
        base_mode = 0 if is_gcs else mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if not is_gcs and h.control_mode != ControlMode.SAFE:
            base_mode |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        return [
            mav.MAVLink_heartbeat_message(
                h.mav_type, autopilot, base_mode, h.control_mode, h.system_status, 3
            )
        ]

    def _encode_telemetry(self, t: VehicleTelemetry) -> list[MSG]:
        heading = _sat(math.degrees(_finite(t.yaw_rad)), -(2**31), 2**31) % 360
        return [
            mav.MAVLink_attitude_message(
                (t.time_usec // 1000) & 0xFFFFFFFF,
                t.roll_rad,
                t.pitch_rad,
                t.yaw_rad,
                t.p_radps,
                t.q_radps,
                t.r_radps,
            ),
            mav.MAVLink_vfr_hud_message(
                t.speed_mps, t.speed_mps, heading, 0, -t.depth_m, -t.depth_rate_mps
            ),
        ]

    def _encode_text(self, s: StatusText) -> list[MSG]:
        raw = s.text.encode("utf-8")
        if len(raw) <= STATUSTEXT_LEN:
            return [mav.MAVLink_statustext_message(s.severity, raw, 0, 0)]
        self._text_id = self._text_id % 0xFFFF + 1
        chunks = [raw[i : i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # the final chunk must be shorter than the field
        return [
            mav.MAVLink_statustext_message(s.severity, c, self._text_id, i)
            for i, c in enumerate(chunks[:256])
        ]

    # ---------------------------------------------------------------- decode
    def decode(self, m: MSG) -> IcdMessage | None:
        """Feed one received MAVLink message; return an ICD message when one is complete."""
        decoder = _DECODERS.get(m.get_type())
        if decoder is None:
            self.ignored[m.get_type()] += 1
            return None
        return decoder(self, m, (m.get_srcSystem(), m.get_srcComponent()))

    def _hold_first(self, held: dict[Source, MSG], m: MSG, src: Source) -> None:
        """Keep the first message of a pair from ``src``; one still waiting made no pair."""
        if src in held:
            self.rejected["incomplete"] += 1
        held[src] = m
        return None

    def _take_first(self, held: dict[Source, MSG], src: Source,
                    time_usec: int | None = None) -> MSG | None:
        """The held first message of the pair from ``src`` (stamped ``time_usec`` if given);
        None, counted as incomplete, if there is none."""
        first = held.pop(src, None)
        if first is None or (time_usec is not None and first.time_usec != time_usec):
            self.rejected["incomplete"] += 1
            return None
        return first

    def _decode_hil_state(self, m: MSG, src: Source) -> None:
        return self._hold_first(self._hil_state, m, src)

    def _decode_hil_plant(self, m: MSG, src: Source) -> SensorFrame | None:
        s = self._take_first(self._hil_state, src, m.time_usec)
        if s is None:
            return None
        roll, pitch, yaw = quaternion_to_euler(list(s.attitude_quaternion))
        frame = SensorFrame(
            seq=m.seq,
            time_usec=m.time_usec,
            depth_m=-s.alt / 1000.0,
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            p_radps=s.rollspeed,
            q_radps=s.pitchspeed,
            r_radps=s.yawspeed,
            speed_mps=m.u,
            stern_plane_rad=m.stern_plane,
            sail_plane_rad=m.sail_plane,
            rudder_rad=m.rudder,
            shaft_rpm=m.shaft_rpm,
            mbt_fwd_water_frac=m.mbt_fwd_water,
            mbt_aft_water_frac=m.mbt_aft_water,
            hp_air_bar=m.hp_air,
            flood_alarm=m.flood_alarm,
            valid_flags=m.valid_flags,
            v_mps=m.v,
            w_mps=m.w,
        )
        return normalise_validity(frame)

    def _decode_actuator(self, m: MSG, src: Source) -> ActuatorFrame:
        c = m.controls
        return ActuatorFrame(
            seq=m.flags >> SEQ_SHIFT,
            time_usec=m.time_usec,
            stern_plane_cmd_rad=c[0],
            sail_plane_cmd_rad=c[1],
            rudder_cmd_rad=c[2],
            rpm_cmd=c[3],
            blow_fwd=c[4],
            blow_aft=c[5],
            vent_fwd=c[6],
            vent_aft=c[7],
            control_mode=(m.flags >> MODE_SHIFT) & 0xFF,
            failsafe_flags=(m.flags >> FAILSAFE_SHIFT) & 0xFF,
            lockstep=bool(m.flags & mav.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP),
        )

    def _decode_eps(self, m: MSG, src: Source) -> EpsStatus:
        return EpsStatus(
            seq=m.seq,
            time_usec=m.time_usec,
            active_limits=m.active_limits,
            speed_margin_mps=m.speed_margin,
            depth_margin_m=m.depth_margin,
            pitch_margin_rad=m.pitch_margin,
            trim_speed_mps=m.trim_speed,
            trim_depth_m=m.trim_depth,
            trim_pitch_rad=m.trim_pitch,
            speed_requested_mps=m.speed_requested,
            depth_requested_m=m.depth_requested,
            pitch_requested_rad=m.pitch_requested,
            speed_limited_mps=m.speed_limited,
            depth_limited_m=m.depth_limited,
            pitch_limited_rad=m.pitch_limited,
            converged=m.converged,
            iterations=m.iterations,
            soe_table_id=m.soe_table_id,
            soe_boundary=m.soe_boundary,
            soe_samples=m.soe_samples,
        )

    def _decode_ballast(self, m: MSG, src: Source) -> BallastStatus:
        return BallastStatus(
            time_usec=m.time_usec,
            mbt_fwd_water_frac=m.mbt_fwd_water,
            mbt_aft_water_frac=m.mbt_aft_water,
            hp_air_bar=m.hp_air,
            blow_fwd=m.blow_fwd,
            blow_aft=m.blow_aft,
            vent_fwd=m.vent_fwd,
            vent_aft=m.vent_aft,
            flood_alarm=m.flood_alarm,
        )

    def _decode_command(self, m: MSG, src: Source) -> OperatorOrder | None:
        if m.command == mav.MAV_CMD_SUBEPS_SET_ORDER:
            override = int(m.param5) if math.isfinite(m.param5) else 0
            return OperatorOrder(m.param1, m.param2, m.param3, m.param4, override, m.param6,
                                 m.param7 == 1.0)
        if m.command == mav.MAV_CMD_DO_CHANGE_SPEED:
            speed = m.param2 / KNOT_MPS if m.param2 >= 0 else NAN  # -1/-2: no change
            return OperatorOrder(speed_kn=speed)
        if m.command == mav.MAV_CMD_CONDITION_YAW and m.param4 == 0:
            return OperatorOrder(heading_deg=m.param1)
        if m.command == mav.MAV_CMD_DO_CHANGE_ALTITUDE:
            return OperatorOrder(depth_m=-m.param1)
        self.ignored[f"COMMAND_LONG:{m.command}"] += 1
        return None

    def _decode_ack(self, m: MSG, src: Source) -> CommandAck:
        return CommandAck(m.command, m.result)

    def _decode_heartbeat(self, m: MSG, src: Source) -> Heartbeat:
        return Heartbeat(m.type, m.custom_mode, m.system_status)

    def _decode_attitude(self, m: MSG, src: Source) -> None:
        return self._hold_first(self._attitude, m, src)

    def _decode_vfr_hud(self, m: MSG, src: Source) -> VehicleTelemetry | None:
        a = self._take_first(self._attitude, src)
        if a is None:
            return None
        return VehicleTelemetry(
            time_usec=a.time_boot_ms * 1000,
            depth_m=-m.alt,
            depth_rate_mps=-m.climb,
            roll_rad=a.roll,
            pitch_rad=a.pitch,
            yaw_rad=a.yaw,
            p_radps=a.rollspeed,
            q_radps=a.pitchspeed,
            r_radps=a.yawspeed,
            speed_mps=m.airspeed,
        )

    def _decode_text(self, m: MSG, src: Source) -> StatusText | None:
        raw = bytes(m._text_raw).split(b"\x00", 1)[0]
        if m.id == 0:
            return StatusText(m.severity, raw.decode("utf-8", errors="replace"))
        key = (src, m.id)
        chunks = self._text_chunks.setdefault(key, {})
        chunks[m.chunk_seq] = raw
        if len(raw) == STATUSTEXT_LEN:
            if len(self._text_chunks) > 16:  # forget the oldest unfinished text
                self._text_chunks.pop(next(iter(self._text_chunks)))
                self.rejected["incomplete"] += 1
            return None
        del self._text_chunks[key]
        if sorted(chunks) != list(range(len(chunks))):
            self.rejected["incomplete"] += 1
            return None
        text = b"".join(chunks[i] for i in range(len(chunks)))
        return StatusText(m.severity, text.decode("utf-8", errors="replace"))


_ENCODERS: dict[type, Any] = {
    SensorFrame: MavlinkCodec._encode_sensor,
    ActuatorFrame: MavlinkCodec._encode_actuator,
    EpsStatus: MavlinkCodec._encode_eps,
    BallastStatus: MavlinkCodec._encode_ballast,
    OperatorOrder: MavlinkCodec._encode_order,
    CommandAck: MavlinkCodec._encode_ack,
    Heartbeat: MavlinkCodec._encode_heartbeat,
    VehicleTelemetry: MavlinkCodec._encode_telemetry,
    StatusText: MavlinkCodec._encode_text,
}

_DECODERS: dict[str, Any] = {
    "HIL_STATE_QUATERNION": MavlinkCodec._decode_hil_state,
    "SUBEPS_HIL_PLANT": MavlinkCodec._decode_hil_plant,
    "HIL_ACTUATOR_CONTROLS": MavlinkCodec._decode_actuator,
    "SUBEPS_EPS_STATUS": MavlinkCodec._decode_eps,
    "SUBEPS_BALLAST_STATUS": MavlinkCodec._decode_ballast,
    "COMMAND_LONG": MavlinkCodec._decode_command,
    "COMMAND_ACK": MavlinkCodec._decode_ack,
    "HEARTBEAT": MavlinkCodec._decode_heartbeat,
    "ATTITUDE": MavlinkCodec._decode_attitude,
    "VFR_HUD": MavlinkCodec._decode_vfr_hud,
    "STATUSTEXT": MavlinkCodec._decode_text,
}

__all__ = [
    "MavlinkCodec",
    "body_to_ned",
    "euler_to_quaternion",
    "quaternion_to_euler",
]
