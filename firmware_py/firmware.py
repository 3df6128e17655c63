"""The fixed-rate firmware tick: sensors → validate → autopilot ⇄ EPS → casualty logic → commands.

One ``tick(now_s, sensor, frame_time_s, feedback)`` per period over preallocated state. Time is an
input (the same clock as the frames' ``time_usec``; in lockstep the plant's); there is no
wall-clock read, no I/O and no allocation inside, and nothing raises out of it: an internal
error is caught, counted and answered with the safe state. Same inputs → same outputs, bit for
bit.

Order of a tick (DESIGN.md "The firmware loop"):

1. validate the sensor vector (NaN, range, jumps, staleness; held last-good values);
2. the operator's orders (depth, speed, heading, or a pitch order that replaces the depth loop);
3. EPS on the speed and depth orders (limits from the SOE table at the current speed);
4. depth stage of the autopilot → pitch command; EPS on the pitch command; attitude stage;
5. casualty logic: a plane jam (feedback against a model of the servo) or flooding (a growing
   heaviness the heave model cannot explain, :mod:`firmware_py.heave`; or, as a backstop,
   sinking against full-rise planes) starts the recovery the SOE assumed, which overrides all
   else;
6. failsafe: with stale sensors the planes go to zero and the shaft to slow ahead.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from subeps.firmware_py.autopilot import KNOT, Autopilot, load_gains
from subeps.firmware_py.heave import HeavinessObserver, load_heave_model
from subeps.firmware_py.io import (
    COMMAND_FIELDS,
    FEEDBACK_FIELDS,
    FS_ACTUATOR_DISAGREE,
    FS_INTERNAL,
    FS_SENSOR_INVALID,
    FS_SENSOR_STALE,
    MODE_FAILSAFE,
    MODE_FLOOD_RECOVERY,
    MODE_JAM_RECOVERY,
    MODE_NORMAL,
    SENSOR_FIELDS,
)
from subeps.firmware_py.validate import STALE, SensorValidator

DATA_DIR = Path(__file__).with_name("data")


@dataclass(frozen=True)
class CasualtyConfig:
    """Detection thresholds and recovery actions (from ``casualty_<vehicle>.toml``)."""

    servo_tau_s: float
    servo_rate_radps: float
    servo_max_rad: float
    jam_threshold_rad: float
    jam_min_angle_rad: float
    jam_persist_s: float
    flood_observer_bandwidth_radps: float
    flood_heaviness_t: float
    flood_heaviness_rate_tps: float
    flood_heavy_persist_s: float
    flood_observer_settle_s: float
    flood_min_depth_m: float
    flood_sink_rate_mps: float
    flood_depth_error_m: float
    flood_persist_s: float
    flood_grace_s: float
    rpm_max: float
    sail_max_rad: float
    stern_max_rad: float
    safe_rpm: float
    crew_period_s: float
    rise_pitch_hold_rad: float
    rise_hold_k_theta: float
    rise_hold_k_q: float
    rise_bow_blow_below_rad: float
    rise_stern_blow_above_rad: float
    rise_stern_vent_below_rad: float
    rise_bow_vent_above_rad: float
    rise_valve_lead_s: float
    rise_stern_max_rad: float
    rise_sail_max_rad: float


def load_casualty_config(vehicle: str = "suboff70", path: str | Path | None = None):
    p = Path(path) if path else DATA_DIR / f"casualty_{vehicle}.toml"
    raw = tomllib.loads(p.read_text())
    raw.pop("source", None)
    names = set(CasualtyConfig.__dataclass_fields__)
    if set(raw) != names:
        raise ValueError(f"{p}: unknown keys {sorted(set(raw) - names)}, "
                         f"missing keys {sorted(names - set(raw))}")
    return CasualtyConfig(**{k: float(v) for k, v in raw.items()})


class Firmware:
    """Autopilot + EPS + casualty logic for one vehicle, ticking at ``rate_hz``.

    Outputs after each tick: ``cmd`` (COMMAND_FIELDS order), ``mode``, ``failsafe`` (bits),
    ``eps`` (the EPS status object, or None when the EPS is off) and the counters.
    """

    def __init__(self, vehicle: str = "suboff70", rate_hz: float = 20.0, eps=None):
        self.vehicle = vehicle
        self.dt = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self.autopilot = Autopilot(load_gains(vehicle), self.dt)
        self.casualty = load_casualty_config(vehicle)
        self.validator = SensorValidator(SENSOR_FIELDS)
        self.eps = eps
        self.heaviness = HeavinessObserver(load_heave_model(vehicle),
                                           self.casualty.flood_observer_bandwidth_radps)
        v = self.validator
        self._iz, self._izd = v.index("depth"), v.index("depth_rate")
        self._ith, self._iq = v.index("pitch"), v.index("pitch_rate")
        self._ipsi, self._ir = v.index("heading"), v.index("yaw_rate")
        self._iphi = v.index("roll")
        self._iu = v.index("speed")
        self.cmd = np.zeros(len(COMMAND_FIELDS))
        self.orders = np.full(4, np.nan)          # depth m, speed m/s, heading rad, pitch rad
        self.servo_model = np.zeros(len(FEEDBACK_FIELDS))
        self.mode = MODE_NORMAL
        self.failsafe = 0
        self.ticks = 0
        self.failsafe_ticks = 0
        self.failsafe_entries = 0
        self.internal_errors = 0
        self.jam_detected_at = math.nan
        self.flood_detected_at = math.nan
        self._jam_timer = 0.0
        self._flood_timer = 0.0
        self._heavy_timer = 0.0
        self._since_start = 0.0
        self._rise = np.zeros(6)         # held emergency-rise orders: stern, sail, 4 valves
        self._rise_timer = math.inf
        self._started = False
        self._last_now = -math.inf

    # ---- outside the tick ------------------------------------------------------------------
    def set_orders(self, depth_m: float = math.nan, speed_kn: float = math.nan,
                   heading_deg: float = math.nan, pitch_deg: float = math.nan) -> None:
        """Operator orders; NaN leaves an axis as it was. A pitch order replaces the depth
        loop until a depth order is given again."""
        if math.isfinite(depth_m):
            self.orders[0] = depth_m
            self.orders[3] = math.nan
        if math.isfinite(speed_kn):
            self.orders[1] = speed_kn * KNOT
        if math.isfinite(heading_deg):
            self.orders[2] = math.radians(heading_deg)
        if math.isfinite(pitch_deg):
            self.orders[3] = math.radians(pitch_deg)

    def request_override(self, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
        """An operator's EPS override request (outside the tick): (MAV_RESULT, log text).
        See :mod:`firmware_py.override` for the procedure."""
        if self.eps is None:
            return 3, "EPS override: no EPS running (unsupported)"
        return self.eps.override.request(kind, now_s, authenticated)

    # ---- the tick --------------------------------------------------------------------------
    def tick(self, now_s: float, sensor: np.ndarray, frame_time_s: float,
             feedback: np.ndarray) -> None:
        """One control period. Never raises."""
        try:
            self._tick(now_s, sensor, frame_time_s, feedback)
        except Exception:  # noqa: BLE001 - the loop must survive anything; counted, safe state
            self.internal_errors += 1
            self.failsafe |= FS_INTERNAL
            self._safe_state()
        self.ticks += 1

    def _tick(self, now_s: float, sensor: np.ndarray, frame_time_s: float,
              feedback: np.ndarray) -> None:
        dt = self.dt
        status = self.validator.validate(sensor, frame_time_s, now_s)
        h = self.validator.held
        z, zd, th, q = h[self._iz], h[self._izd], h[self._ith], h[self._iq]
        psi, r, u = h[self._ipsi], h[self._ir], h[self._iu]
        fs = 0
        if status & STALE or not (math.isfinite(z) and math.isfinite(th) and math.isfinite(u)):
            fs |= FS_SENSOR_STALE
        elif status:
            fs |= FS_SENSOR_INVALID
        if fs & FS_SENSOR_STALE:
            if not self.failsafe & FS_SENSOR_STALE:
                self.failsafe_entries += 1
            self.failsafe = fs
            self.failsafe_ticks += 1
            self._safe_state()
            self._started = False
            return
        ap = self.autopilot
        if self.mode == MODE_FAILSAFE:            # sensors are back: resume from the live state
            self.mode = MODE_NORMAL
        if not self._started:
            ap.reset(z, u)
            self.heaviness.reset()
            self._heavy_timer = self._flood_timer = 0.0
            for i in range(3):
                self.servo_model[i] = feedback[i] if math.isfinite(feedback[i]) else 0.0
            self._since_start = 0.0
            if not math.isfinite(self.orders[0]):
                self.orders[0] = z
            if not math.isfinite(self.orders[1]):
                self.orders[1] = u
            if not math.isfinite(self.orders[2]):
                self.orders[2] = psi
            self._started = True

        depth_order = self.orders[0]
        speed_order = self.orders[1]
        eps = self.eps
        if eps is not None:
            eps.measure(now_s, z, zd, th, q, u, dt)
            speed_order = eps.limit_speed(speed_order, z, u, dt)
            depth_order = eps.limit_depth(depth_order, z, u, dt)
        pitch_cmd = ap.depth_stage(depth_order, z, zd, u)
        if math.isfinite(self.orders[3]):
            pitch_cmd = self.orders[3]
            if eps is not None:
                pitch_cmd = eps.guard_pitch_order(pitch_cmd, z)
        if eps is not None:
            pitch_cmd = eps.limit_pitch(pitch_cmd, th, u, dt)
        ap.attitude_stage(pitch_cmd, th, q, zd, u)
        ap.heading_stage(self.orders[2], psi, r, u)
        ap.speed_stage(speed_order, u)
        c = self.cmd
        c[0] = ap.stern_cmd
        c[1] = ap.sail_cmd
        c[2] = ap.rudder_cmd
        c[3] = ap.rpm_cmd
        c[4] = c[5] = c[6] = c[7] = 0.0

        self.heaviness.update(dt, u, zd, th, h[self._iphi], q, feedback[0], feedback[1])
        fs |= self._casualty(now_s, z, zd, feedback, dt)
        self._apply_recovery()
        self.failsafe = fs
        self._last_now = now_s

    def _casualty(self, now_s: float, z: float, zd: float, feedback: np.ndarray,
                  dt: float) -> int:
        """Jam: stern-plane feedback departs from the servo model; flooding: a heaviness that
        is large and growing (the observer's residual of the heave model), or sinking while the
        depth loop already asks for full rise. Returns failsafe bits."""
        cc = self.casualty
        fs = 0
        # servo model: first-order lag with rate and position limits, as the plant's servos
        target = min(max(self.cmd[0], -cc.servo_max_rad), cc.servo_max_rad)
        rate = (target - self.servo_model[0]) / cc.servo_tau_s
        rate = min(max(rate, -cc.servo_rate_radps), cc.servo_rate_radps)
        self.servo_model[0] += rate * dt
        fb = feedback[0]
        if math.isfinite(fb) and abs(fb - self.servo_model[0]) > cc.jam_threshold_rad:
            self._jam_timer += dt
            fs |= FS_ACTUATOR_DISAGREE
        else:
            self._jam_timer = 0.0
        # a jam to dive holds the plane well over to dive; a plane at zero against its command
        # is the plant's stale-command behaviour (actuator frames lost), not a jam
        if (self.mode == MODE_NORMAL and self._jam_timer >= cc.jam_persist_s
                and fb > cc.jam_min_angle_rad):
            self.mode = MODE_JAM_RECOVERY
            self.jam_detected_at = now_s
        # flooding, first sign: weight the heave model cannot explain, large and still growing
        # (a sensor bias gives an offset without growth); judged once the observer has
        # settled after a (re)start and below the depth where surface effects enter
        self._since_start += dt
        hv = self.heaviness
        heavy = (hv.heaviness_t > cc.flood_heaviness_t
                 and hv.heaviness_rate_tps > cc.flood_heaviness_rate_tps
                 and z > cc.flood_min_depth_m and hv.age_s > cc.flood_observer_settle_s)
        self._heavy_timer = self._heavy_timer + dt if heavy else 0.0
        # backstop, the depth-rate trend: sinking well below the reference although the depth
        # loop already asks for its full bow-up angle or the planes are at full rise (not under
        # a pitch order, which flies the boat instead of the depth loop); not judged
        # in the grace period after a (re)start, when the reference was just reset to a depth
        # the boat may still be passing through at speed
        ap = self.autopilot
        full_rise = (self.cmd[0] <= -0.9 * cc.stern_max_rad
                     or ap.pitch_cmd >= 0.9 * ap.g.pitch_cmd_max_rad)
        sinking = (zd > cc.flood_sink_rate_mps and full_rise
                   and not math.isfinite(self.orders[3])      # the depth loop is flying
                   and z > self.autopilot.depth_ref + cc.flood_depth_error_m
                   and self._since_start > cc.flood_grace_s)
        self._flood_timer = self._flood_timer + dt if sinking else 0.0
        if self.mode == MODE_NORMAL and (self._flood_timer >= cc.flood_persist_s
                                         or self._heavy_timer >= cc.flood_heavy_persist_s):
            self.mode = MODE_FLOOD_RECOVERY
            self.flood_detected_at = now_s
            self._rise_timer = math.inf          # the crew acts at once, then every period
        return fs

    def _apply_recovery(self) -> None:
        cc = self.casualty
        c = self.cmd
        if self.mode == MODE_JAM_RECOVERY:        # crash stop, sail planes full rise, blow
            c[1] = -cc.sail_max_rad
            c[3] = -cc.rpm_max
            c[4] = c[5] = 1.0
        elif self.mode == MODE_FLOOD_RECOVERY:    # emergency rise: the SOE's procedure
            self._rise_timer += self.dt
            if self._rise_timer >= cc.crew_period_s:
                self._rise_timer = 0.0
                h = self.validator.held
                self._emergency_rise(h[self._ith], h[self._iq])
            r = self._rise
            c[0], c[1] = r[0], r[1]
            c[3] = cc.rpm_max
            c[4], c[5], c[6], c[7] = r[2], r[3], r[4], r[5]

    def _emergency_rise(self, th: float, q: float) -> None:
        """The emergency rise the SOE assumes (tools/soe/default_spec.toml [flooding],
        sim.casualty.PitchHold and BlowControl), set once per crew period and held: both
        planes hold the up-angle, δ = clip(k_θ(θ − θ_hold) + k_q·q, ±max) (positive = dive);
        on the pitch predicted ``lead`` s ahead the bow (fwd) group blows below its angle and
        vents above another, the stern (aft) group blows above its angle and vents below it.
        Full ahead throughout; the hole is not assumed to close."""
        cc = self.casualty
        r = self._rise
        if not (math.isfinite(th) and math.isfinite(q)):
            r[0], r[1] = -cc.rise_stern_max_rad, -cc.rise_sail_max_rad   # full rise, blow all
            r[2] = r[3] = 1.0
            r[4] = r[5] = 0.0
            return
        d = cc.rise_hold_k_theta * (th - cc.rise_pitch_hold_rad) + cc.rise_hold_k_q * q
        r[0] = min(max(d, -cc.rise_stern_max_rad), cc.rise_stern_max_rad)
        r[1] = min(max(d, -cc.rise_sail_max_rad), cc.rise_sail_max_rad)
        tp = th + cc.rise_valve_lead_s * q
        r[2] = 1.0 if tp < cc.rise_bow_blow_below_rad else 0.0        # blow fwd
        r[3] = 1.0 if tp > cc.rise_stern_blow_above_rad else 0.0      # blow aft
        r[4] = 1.0 if tp > cc.rise_bow_vent_above_rad else 0.0        # vent fwd
        r[5] = 1.0 if tp < cc.rise_stern_vent_below_rad else 0.0      # vent aft

    def _safe_state(self) -> None:
        """Sensors lost: planes and rudder to zero, shaft to slow ahead, no blow (documented)."""
        c = self.cmd
        c[0] = c[1] = c[2] = 0.0
        c[3] = self.casualty.safe_rpm
        c[4] = c[5] = c[6] = c[7] = 0.0
        if self.mode == MODE_NORMAL:
            self.mode = MODE_FAILSAFE
        self._apply_recovery()

    def counters(self) -> dict:
        """Counters for reports (allocates; not for the tick)."""
        return {"ticks": self.ticks, "failsafe_ticks": self.failsafe_ticks,
                "failsafe_entries": self.failsafe_entries,
                "internal_errors": self.internal_errors,
                "jam_detected_at_s": self.jam_detected_at,
                "flood_detected_at_s": self.flood_detected_at,
                "heaviness_t": self.heaviness.heaviness_t,
                "heaviness_rate_tps": self.heaviness.heaviness_rate_tps,
                "heaviness_rejected": self.heaviness.rejected,
                "eps_override": (self.eps.override.counters() if self.eps is not None
                                 else None),
                "validator": self.validator.counts()}
