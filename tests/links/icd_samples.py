"""Sample ICD messages, hypothesis strategies and comparison helpers for the link tests."""

from __future__ import annotations

import math
from dataclasses import fields

from hypothesis import strategies as st

from subeps.hil.icd.messages import (
    ActuatorFrame,
    BallastStatus,
    CommandAck,
    ControlMode,
    EpsOverride,
    EpsStatus,
    Failsafe,
    Heartbeat,
    OperatorOrder,
    SensorFrame,
    SensorValid,
    Severity,
    SoeBoundary,
    StatusText,
    VehicleTelemetry,
)


def sensor(seq: int = 0, **kw: float) -> SensorFrame:
    values = dict(
        seq=seq,
        time_usec=seq * 20_000,
        depth_m=120.0 + 0.1 * seq,
        roll_rad=0.02,
        pitch_rad=-0.05,
        yaw_rad=1.2,
        p_radps=0.001,
        q_radps=-0.002,
        r_radps=0.003,
        speed_mps=6.0,
        stern_plane_rad=0.1,
        sail_plane_rad=-0.05,
        rudder_rad=0.0,
        shaft_rpm=90.0,
        mbt_fwd_water_frac=1.0,
        mbt_aft_water_frac=0.98,
        hp_air_bar=248.5,
        flood_alarm=0,
        valid_flags=int(SensorValid.ALL),
        v_mps=0.05,
        w_mps=-0.02,
    )
    values.update(kw)
    return SensorFrame(**values)  # type: ignore[arg-type]


def actuator(seq: int = 0, **kw: object) -> ActuatorFrame:
    values = dict(
        seq=seq,
        time_usec=seq * 20_000,
        stern_plane_cmd_rad=0.2,
        sail_plane_cmd_rad=-0.1,
        rudder_cmd_rad=0.05,
        rpm_cmd=-120.0,
        blow_fwd=1.0,
        blow_aft=0.5,
        vent_fwd=0.0,
        vent_aft=0.0,
        control_mode=int(ControlMode.RECOVERY),
        failsafe_flags=int(Failsafe.JAM_DETECTED),
        lockstep=True,
    )
    values.update(kw)
    return ActuatorFrame(**values)  # type: ignore[arg-type]


def eps(seq: int = 0) -> EpsStatus:
    return EpsStatus(
        seq=seq,
        time_usec=seq * 20_000,
        active_limits=5,
        speed_margin_mps=0.8,
        depth_margin_m=-3.5,
        pitch_margin_rad=0.1,
        trim_speed_mps=7.2,
        trim_depth_m=180.0,
        trim_pitch_rad=-0.12,
        speed_requested_mps=9.0,
        depth_requested_m=220.0,
        pitch_requested_rad=-0.3,
        speed_limited_mps=8.0,
        depth_limited_m=180.0,
        pitch_limited_rad=-0.2,
        converged=5,
        iterations=12,
        soe_table_id=0xFFA444DC,
        soe_boundary=int(SoeBoundary.ROBUST),
        soe_samples=200,
    )


EXAMPLES = [
    sensor(3),
    actuator(3),
    eps(3),
    BallastStatus(60_000, 0.4, 0.7, 180.0, 1.0, 0.0, 0.0, 1.0, flood_alarm=2),
    OperatorOrder(depth_m=150.0, speed_kn=8.0, heading_deg=270.0, eps_override=EpsOverride.ENGAGE),
    CommandAck(53000, 0),
    Heartbeat(12, int(ControlMode.AUTOPILOT), 4),
    VehicleTelemetry(61_000_000, 150.5, -0.2, 0.01, -0.05, 2.0, 0.001, 0.002, -0.003, 6.1),
    StatusText(int(Severity.WARNING), "EPS: depth limit 180 m active"),
]


def wrapped_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def assert_close(
    got: object,
    want: object,
    tol: dict[str, float] | None = None,
    default: float = 1e-6,
    angles: tuple[str, ...] = (),
) -> None:
    """Field-wise comparison: ints exact, floats within ``tol[name]`` (NaN equals NaN)."""
    assert type(got) is type(want), (got, want)
    tol = tol or {}
    for f in fields(want):  # type: ignore[arg-type]
        g, w = getattr(got, f.name), getattr(want, f.name)
        if isinstance(w, float):
            if math.isnan(w):
                assert math.isnan(g), (f.name, g, w)
                continue
            t = tol.get(f.name, default)
            diff = wrapped_diff(g, w) if f.name in angles else abs(g - w)
            assert diff <= t + 1e-6 * abs(w), (f.name, g, w, diff, t)
        else:
            assert g == w, (f.name, g, w)


# Value ranges that fit both wires (CAN signal ranges are the tighter ones).
def _f(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


ANGLE = _f(-math.pi, math.pi)
sensor_frames = st.builds(
    SensorFrame,
    seq=st.integers(0, 2**32 - 1),
    time_usec=st.integers(0, 2**48 - 1),
    depth_m=_f(-10.0, 800.0),
    roll_rad=ANGLE,
    pitch_rad=_f(-1.4, 1.4),
    yaw_rad=ANGLE,
    p_radps=_f(-3.0, 3.0),
    q_radps=_f(-3.0, 3.0),
    r_radps=_f(-3.0, 3.0),
    speed_mps=_f(-12.0, 15.0),
    stern_plane_rad=_f(-0.6, 0.6),
    sail_plane_rad=_f(-0.6, 0.6),
    rudder_rad=_f(-0.6, 0.6),
    shaft_rpm=_f(-3000.0, 3000.0),
    mbt_fwd_water_frac=_f(0.0, 1.0),
    mbt_aft_water_frac=_f(0.0, 1.0),
    hp_air_bar=_f(0.0, 600.0),
    flood_alarm=st.integers(0, 255),
    valid_flags=st.integers(0, int(SensorValid.ALL)),
    v_mps=_f(-5.0, 5.0) | st.just(math.nan),
    w_mps=_f(-5.0, 5.0),
)
actuator_frames = st.builds(
    ActuatorFrame,
    seq=st.integers(0, 2**32 - 1),
    time_usec=st.integers(0, 2**48 - 1),
    stern_plane_cmd_rad=_f(-0.6, 0.6),
    sail_plane_cmd_rad=_f(-0.6, 0.6),
    rudder_cmd_rad=_f(-0.6, 0.6),
    rpm_cmd=_f(-3000.0, 3000.0),
    blow_fwd=_f(0.0, 1.0),
    blow_aft=_f(0.0, 1.0),
    vent_fwd=_f(0.0, 1.0),
    vent_aft=_f(0.0, 1.0),
    control_mode=st.sampled_from([int(m) for m in ControlMode]),
    failsafe_flags=st.integers(0, 255),
    lockstep=st.booleans(),
)
eps_statuses = st.builds(
    EpsStatus,
    seq=st.integers(0, 2**32 - 1),
    time_usec=st.integers(0, 2**48 - 1),
    active_limits=st.integers(0, 127),
    speed_margin_mps=_f(-30.0, 30.0),
    depth_margin_m=_f(-600.0, 600.0),
    pitch_margin_rad=_f(-3.0, 3.0),
    trim_speed_mps=_f(-30.0, 30.0),
    trim_depth_m=_f(-600.0, 600.0),
    trim_pitch_rad=_f(-1.5, 1.5),
    speed_requested_mps=_f(-30.0, 30.0),
    depth_requested_m=_f(-600.0, 600.0),
    pitch_requested_rad=_f(-1.5, 1.5),
    speed_limited_mps=_f(-30.0, 30.0) | st.just(math.nan),
    depth_limited_m=_f(-600.0, 600.0),
    pitch_limited_rad=_f(-1.5, 1.5),
    converged=st.integers(0, 7),
    iterations=st.integers(0, 63),
    soe_table_id=st.integers(0, 2**32 - 1),
    soe_boundary=st.sampled_from([int(b) for b in SoeBoundary]),
    soe_samples=st.integers(0, 2**16 - 1),
)
