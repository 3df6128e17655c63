"""Autopilot: depth → pitch → stern planes (sail planes on depth rate), heading → rudder,
speed → rpm. Gains and schedules are data (``autopilot_<vehicle>.toml``), not literals here.

The depth loop is split in two stages so that the EPS can act between them, as the paper's
command-limiting architecture does: ``depth_stage`` turns the (limited, prefiltered) depth order
into a pitch command; the EPS clips that pitch command; ``attitude_stage`` flies it with the
planes. Each stage is scalar arithmetic on preallocated state and allocates nothing.

Signs: depth z positive down; pitch θ positive bow up; plane angles positive = dive (both
planes); rudder positive turns the boat to port (negative yaw rate), as in the plant.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from subeps.firmware_py.pid import PID
from subeps.firmware_py.prefilter import CommandPrefilter
from subeps.firmware_py.schedule import SpeedSchedule

DATA_DIR = Path(__file__).with_name("data")
KNOT = 0.514444


@dataclass(frozen=True)
class AutopilotGains:
    """Gains and limits of every loop, loaded from the vehicle's autopilot file."""

    depth_ki: float
    pitch_cmd_max_rad: float
    pitch_kp: float
    pitch_ki: float
    pitch_kq: float
    sail_kzdot: float
    stern_max_rad: float
    sail_max_rad: float
    heading_kp: float
    heading_kr: float
    rudder_max_rad: float
    speed_kp: float
    speed_ki: float
    rpm_max: float
    plane_ref_speed_mps: float
    depth_prefilter_omega: float
    depth_prefilter_zeta: float
    depth_rate_limit_mps: float
    depth_rate_per_speed2: float
    rpm_ff_speed_kn: tuple[float, ...]
    rpm_ff_rpm: tuple[float, ...]
    depth_speed_kn: tuple[float, ...]
    depth_kp: tuple[float, ...]
    depth_kd: tuple[float, ...]


def load_gains(vehicle: str = "suboff70", path: str | Path | None = None) -> AutopilotGains:
    """Read ``firmware_py/data/autopilot_<vehicle>.toml`` (or ``path``); unknown keys are errors."""
    p = Path(path) if path else DATA_DIR / f"autopilot_{vehicle}.toml"
    raw = tomllib.loads(p.read_text())
    raw.pop("source", None)
    ff = raw.pop("rpm_feedforward")
    ds = raw.pop("depth_schedule")
    tables = {"rpm_ff_speed_kn", "rpm_ff_rpm", "depth_speed_kn", "depth_kp", "depth_kd"}
    names = {f for f in AutopilotGains.__dataclass_fields__} - tables
    unknown = set(raw) - names
    missing = names - set(raw)
    if unknown or missing:
        raise ValueError(f"{p}: unknown keys {sorted(unknown)}, missing keys {sorted(missing)}")
    return AutopilotGains(**{k: float(v) for k, v in raw.items()},
                          rpm_ff_speed_kn=tuple(ff["speed_kn"]), rpm_ff_rpm=tuple(ff["rpm"]),
                          depth_speed_kn=tuple(ds["speed_kn"]), depth_kp=tuple(ds["kp"]),
                          depth_kd=tuple(ds["kd"]))


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Autopilot:
    """The boat's autopilot. Orders in: depth (m), heading (rad), speed (m/s)."""

    def __init__(self, gains: AutopilotGains, dt: float):
        g = gains
        self.g = g
        self.dt = dt
        self.depth_filter = CommandPrefilter(g.depth_prefilter_omega, g.depth_prefilter_zeta,
                                             rate_limit=g.depth_rate_limit_mps)
        self.depth_gains = SpeedSchedule(g.depth_speed_kn, {"kp": g.depth_kp, "kd": g.depth_kd})
        self.depth_gains.at(g.plane_ref_speed_mps / KNOT)
        self.depth_pid = PID(self.depth_gains.values[0], g.depth_ki, 0.0, -g.pitch_cmd_max_rad,
                             g.pitch_cmd_max_rad, anti_windup="back_calculation")
        self.pitch_pid = PID(g.pitch_kp, g.pitch_ki, 0.0, -g.stern_max_rad, g.stern_max_rad,
                             anti_windup="back_calculation")
        self.speed_pid = PID(g.speed_kp, g.speed_ki, 0.0, -g.rpm_max, g.rpm_max,
                             anti_windup="back_calculation")
        self.rpm_ff = SpeedSchedule(g.rpm_ff_speed_kn, {"rpm": g.rpm_ff_rpm})
        self.depth_ref = 0.0
        self.pitch_cmd = 0.0
        self.stern_cmd = 0.0
        self.sail_cmd = 0.0
        self.rudder_cmd = 0.0
        self.rpm_cmd = 0.0

    def reset(self, depth_m: float, speed_mps: float) -> None:
        """Bumpless start from the measured state."""
        self.depth_filter.reset(depth_m)
        self.depth_pid.reset()
        self.pitch_pid.reset()
        self.rpm_ff.at(speed_mps / KNOT)
        self.speed_pid.reset()
        self.depth_ref = depth_m

    def depth_stage(self, depth_order_m: float, depth_m: float, depth_rate_mps: float,
                    speed_mps: float = math.nan) -> float:
        """Prefilter the depth order and return the pitch command (rad) that flies it.

        The reference's rate limit grows with U² (plane authority does), so the reference does
        not run away from a slow boat and wind up the depth loop's integrator. kp and the
        depth-rate gain kd are scheduled on speed (``[depth_schedule]``).
        """
        g = self.g
        dg = self.depth_gains
        if math.isfinite(speed_mps):
            self.depth_filter.rate_limit = min(g.depth_rate_limit_mps,
                                               max(0.1, g.depth_rate_per_speed2 * speed_mps ** 2))
            dg.at(speed_mps / KNOT)
            self.depth_pid.set_gains(dg.values[0], g.depth_ki, 0.0)
        ref = self.depth_filter.update(depth_order_m, self.dt)
        self.depth_ref = ref
        # deeper than the reference → bow up; descending fast → bow up (rate damping)
        self.pitch_cmd = self.depth_pid.update(
            depth_m, ref, self.dt,
            feedforward=dg.values[1] * (depth_rate_mps - self.depth_filter.rate))
        return self.pitch_cmd

    def attitude_stage(self, pitch_cmd_rad: float, pitch_rad: float, q_radps: float,
                       depth_rate_mps: float, speed_mps: float) -> None:
        """Stern planes fly the pitch command; sail planes damp the depth-rate error.

        Below the reference speed plane gains grow with (U_ref/U)² (plane lift falls with U²),
        up to 4×; above it they are held (the hull is unstable there and needs full gain).
        """
        g = self.g
        k = min(max((g.plane_ref_speed_mps / max(abs(speed_mps), 1.0)) ** 2, 1.0), 4.0)
        self.pitch_pid.set_gains(k * g.pitch_kp, k * g.pitch_ki, 0.0)
        # bow higher than commanded (θ > θ_c) → planes to dive (positive)
        self.stern_cmd = self.pitch_pid.update(pitch_rad, pitch_cmd_rad, self.dt,
                                               feedforward=k * g.pitch_kq * q_radps)
        sail = g.sail_kzdot * k * (self.depth_filter.rate - depth_rate_mps)
        self.sail_cmd = max(-g.sail_max_rad, min(g.sail_max_rad, sail))

    def heading_stage(self, heading_order_rad: float, heading_rad: float, r_radps: float,
                      speed_mps: float) -> float:
        g = self.g
        k = min(max((g.plane_ref_speed_mps / max(abs(speed_mps), 1.0)) ** 2, 1.0), 4.0)
        cmd = k * (g.heading_kp * wrap_pi(heading_rad - heading_order_rad)
                   + g.heading_kr * r_radps)
        self.rudder_cmd = max(-g.rudder_max_rad, min(g.rudder_max_rad, cmd))
        return self.rudder_cmd

    def speed_stage(self, speed_order_mps: float, speed_mps: float) -> float:
        self.rpm_ff.at(speed_order_mps / KNOT)
        self.rpm_cmd = self.speed_pid.update(speed_order_mps, speed_mps, self.dt,
                                             feedforward=self.rpm_ff.values[0])
        return self.rpm_cmd
