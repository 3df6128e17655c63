"""PID controller for the autopilot loops (depth → pitch, pitch → stern plane, speed → rpm).

* Derivative on measurement, through a first-order filter: a step in the depth order does not
  kick the planes, and sensor noise is not amplified without bound.
* Output saturation at the actuator or order limits.
* Anti-windup, because the planes spend long spells on their stops in a large depth change:
  back-calculation (the integrator is driven back by ``(u_sat − u)/T_t``, Åström & Hägglund) or
  conditional integration (integrate only when that does not push further into saturation).
  ``"none"`` exists only to show what the other two prevent.
* Gain scheduling hook: ``set_gains`` may be called every tick (e.g. from a ``SpeedSchedule``
  on speed, since plane authority grows with U²). The integrator stores the integral *term*,
  so a change of ``ki`` does not bump the output.

The state is plain Python floats; a tick is scalar arithmetic and allocates nothing. Invalid
input (non-finite values, dt ≤ 0) holds the last output and counts a fault instead of raising.
"""

from __future__ import annotations

import math

from subeps.firmware_py.schedule import SpeedSchedule

ANTI_WINDUP_MODES = ("back_calculation", "conditional", "none")


class PID:
    """Discrete PID ``u = kp·e + I + D + feedforward`` clipped to ``[u_min, u_max]``.

    ``derivative_filter`` is the time constant T_f [s] of ``D = −kd·s/(T_f·s + 1)·y``;
    ``tracking_time`` is T_t [s] of back-calculation (default √(T_i·T_d), or T_i without D).
    """

    def __init__(self, kp: float, ki: float, kd: float, u_min: float, u_max: float, *,
                 derivative_filter: float = 0.0, anti_windup: str = "back_calculation",
                 tracking_time: float | None = None, schedule: SpeedSchedule | None = None):
        if not u_min < u_max:
            raise ValueError(f"PID: need u_min < u_max, got [{u_min}, {u_max}]")
        if anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f"PID: anti_windup must be one of {ANTI_WINDUP_MODES}, "
                             f"got {anti_windup!r}")
        if derivative_filter < 0.0:
            raise ValueError("PID: derivative_filter must be ≥ 0")
        if schedule is not None and not {"kp", "ki", "kd"} <= set(schedule.names):
            raise ValueError("PID: a gain schedule needs columns kp, ki and kd")
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.tf = float(derivative_filter)
        self._mode = ANTI_WINDUP_MODES.index(anti_windup)
        self._tracking_time = tracking_time
        self._schedule = schedule
        if schedule is not None:
            self._ikp, self._iki, self._ikd = (schedule.index(n) for n in ("kp", "ki", "kd"))
        self.kp = self.ki = self.kd = 0.0
        self._aw_rate = 0.0
        self.set_gains(kp, ki, kd)
        self.integral = 0.0
        self.derivative = 0.0
        self.output = 0.0
        self.saturated = 0
        self.faults = 0
        self._y_prev = 0.0
        self._primed = False

    def set_gains(self, kp: float, ki: float, kd: float) -> None:
        """Install new gains (the scheduling hook; tick-safe)."""
        self.kp = kp
        self.ki = ki
        self.kd = kd
        tt = self._tracking_time
        if tt is None:
            if ki > 0.0 and kp > 0.0:
                ti = kp / ki
                tt = math.sqrt(ti * kd / kp) if kd > 0.0 else ti
            else:
                tt = 0.0
        self._aw_rate = 1.0 / tt if tt > 0.0 else 0.0

    def schedule_on(self, x: float) -> None:
        """Interpolate the gain schedule at ``x`` (e.g. speed) and install those gains."""
        s = self._schedule
        if s is None:
            return
        s.at(x)
        v = s.values
        self.set_gains(v[self._ikp], v[self._iki], v[self._ikd])

    def reset(self, integral: float = 0.0) -> None:
        """Forget the history; start from integral term ``integral`` (e.g. for bumpless entry)."""
        self.integral = integral
        self.derivative = 0.0
        self.output = min(max(integral, self.u_min), self.u_max)
        self.saturated = 0
        self._primed = False

    def update(self, setpoint: float, measurement: float, dt: float,
               feedforward: float = 0.0) -> float:
        """Advance one tick of ``dt`` seconds and return the saturated output."""
        if not dt > 0.0 or not math.isfinite(setpoint + measurement + feedforward + dt):
            self.faults += 1
            return self.output
        e = setpoint - measurement
        if self._primed:
            tf = self.tf
            self.derivative = (tf * self.derivative
                               - self.kd * (measurement - self._y_prev)) / (tf + dt)
        else:
            self.derivative = 0.0
            self._primed = True
        self._y_prev = measurement
        v = self.kp * e + self.integral + self.derivative + feedforward
        u = v
        self.saturated = 0
        if u > self.u_max:
            u = self.u_max
            self.saturated = 1
        elif u < self.u_min:
            u = self.u_min
            self.saturated = -1
        di = self.ki * e * dt
        mode = self._mode
        if mode == 0:  # back-calculation, gain capped at 1 per tick for a stable discrete loop
            g = self._aw_rate * dt
            self.integral += di + (g if g < 1.0 else 1.0) * (u - v)
        elif mode == 1:  # conditional integration
            if self.saturated == 0 or (self.saturated > 0) != (di > 0.0):
                self.integral += di
        else:
            self.integral += di
        self.output = u
        return u
