"""Second-order command prefilter ``ẍ = ω_n²(c − x) − 2ζω_n·ẋ``.

Put in front of the depth and pitch autopilot loops so that the closed loop the EPS models (a
second-order approximation with known ω, ζ) sees smooth orders, and so that the output rate and
acceleration can feed the loops forward.

Unconstrained, each tick is the exact zero-order-hold discretisation: with the order c held over
the tick, ``[x − c, ẋ]`` evolves by the 2×2 transition matrix ``Φ = exp(A·dt)``, computed in
closed form for under-, critically and over-damped ζ (and recomputed only when dt changes). If
a rate or acceleration limit is set and the exact step would break it, that tick is taken as a
limited semi-implicit Euler step instead (acceleration clipped, then rate clipped, position by
the trapezoid of the rates).

Scalar Python arithmetic only; no allocation per tick. A non-finite order or dt ≤ 0 holds the
output and counts a fault.
"""

from __future__ import annotations

import math


class CommandPrefilter:
    """Second-order prefilter with natural frequency ``omega_n`` [rad/s] and damping ``zeta``.

    ``rate_limit`` and ``acceleration_limit`` are optional bounds on |ẋ| and |ẍ| in the units
    of the command per second (and per second²).
    """

    def __init__(self, omega_n: float, zeta: float, *, rate_limit: float | None = None,
                 acceleration_limit: float | None = None, initial: float = 0.0):
        if not (omega_n > 0.0 and math.isfinite(omega_n)):
            raise ValueError(f"prefilter: omega_n must be a positive number, got {omega_n}")
        if not (zeta > 0.0 and math.isfinite(zeta)):
            raise ValueError(f"prefilter: zeta must be a positive number, got {zeta}")
        for name, lim in (("rate_limit", rate_limit), ("acceleration_limit", acceleration_limit)):
            if lim is not None and not lim > 0.0:
                raise ValueError(f"prefilter: {name} must be positive, got {lim}")
        self.omega_n = float(omega_n)
        self.zeta = float(zeta)
        self.rate_limit = math.inf if rate_limit is None else float(rate_limit)
        self.acceleration_limit = (math.inf if acceleration_limit is None
                                   else float(acceleration_limit))
        self._limited = rate_limit is not None or acceleration_limit is not None
        self._dt = -1.0
        self._p11 = self._p12 = self._p21 = self._p22 = 0.0
        self.position = float(initial)
        self.rate = 0.0
        self.acceleration = 0.0
        self.limited = False
        self.faults = 0

    def reset(self, position: float, rate: float = 0.0) -> None:
        """Start from ``position`` (e.g. the measured depth) so the first order is not a step."""
        self.position = position
        self.rate = rate
        self.acceleration = 0.0

    def _set_dt(self, dt: float) -> None:
        """Closed-form Φ = exp(A·dt) for A = [[0, 1], [−ω², −2ζω]]."""
        w = self.omega_n
        z = self.zeta
        e = math.exp(-z * w * dt)
        if z < 1.0:
            wd = w * math.sqrt(1.0 - z * z)
            c = math.cos(wd * dt)
            s = math.sin(wd * dt) / wd
        elif z > 1.0:
            wd = w * math.sqrt(z * z - 1.0)
            c = math.cosh(wd * dt)
            s = math.sinh(wd * dt) / wd
        else:
            c = 1.0
            s = dt
        self._p11 = e * (c + z * w * s)
        self._p12 = e * s
        self._p21 = -e * w * w * s
        self._p22 = e * (c - z * w * s)
        self._dt = dt

    def update(self, command: float, dt: float) -> float:
        """Advance one tick of ``dt`` seconds toward ``command``; return the filtered order."""
        if not dt > 0.0 or not math.isfinite(command + dt):
            self.faults += 1
            return self.position
        if dt != self._dt:
            self._set_dt(dt)
        x = self.position
        v = self.rate
        w2 = self.omega_n * self.omega_n
        d = 2.0 * self.zeta * self.omega_n
        err = x - command
        xn = command + self._p11 * err + self._p12 * v
        vn = self._p21 * err + self._p22 * v
        self.limited = False
        if self._limited:
            amax = self.acceleration_limit
            vmax = self.rate_limit
            a0 = w2 * (command - x) - d * v
            if abs(vn) > vmax or abs(a0) > amax or abs(vn - v) > amax * dt:
                self.limited = True
                a = a0 if a0 < amax else amax
                a = a if a > -amax else -amax
                vn = v + a * dt
                vn = vn if vn < vmax else vmax
                vn = vn if vn > -vmax else -vmax
                xn = x + 0.5 * (v + vn) * dt
        self.position = xn
        self.rate = vn
        a = w2 * (command - xn) - d * vn
        if self._limited:
            amax = self.acceleration_limit
            a = a if a < amax else amax
            a = a if a > -amax else -amax
        self.acceleration = a
        return xn
