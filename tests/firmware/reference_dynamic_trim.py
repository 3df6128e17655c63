"""Reference dynamic-trim solver in plain Python, to check the compiled one bit for bit.

A plain-Python fixed-point iteration, written apart from the compiled kernel and kept
unchanged: ``firmware_py/dynamic_trim.py`` must give the same floats for every Δ̂
(tests/firmware/test_dynamic_trim.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

CONVERGED = 0
SATURATED = 1
MAX_ITERATIONS = 2
DIVERGED = 3
NON_FINITE = 4
NO_AUTHORITY = 5

ModelError = Callable[[float, Any, float], float]
"""Δ̂(y, x_s, u) → float."""


class DynamicTrimSolver:
    """Fixed-point solver for ``0 = a₀·y_lim + b₀·u + c₀ + Δ̂(y_lim, x_s, u)``."""

    def __init__(self, *, u_min: float, u_max: float, tolerance: float = 1e-6,
                 max_iterations: int = 12, min_relaxation: float = 0.05, patience: int = 3):
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        self.min_relaxation = float(min_relaxation)
        self.patience = int(patience)
        self._min_du = 1e-12 * (self.u_max - self.u_min)
        self.u_lim = 0.0
        self.converged = False
        self.status = MAX_ITERATIONS
        self.iterations = 0
        self.residual = math.nan
        self.slope = 0.0
        self.relaxation = 1.0
        self.failures = 0

    def _fallback(self, u_safe: float, status: int) -> float:
        u = u_safe if math.isfinite(u_safe) else 0.5 * (self.u_min + self.u_max)
        u = u if u < self.u_max else self.u_max
        self.u_lim = u if u > self.u_min else self.u_min
        self.converged = False
        self.status = status
        self.residual = math.nan
        self.failures += 1
        return self.u_lim

    def solve(self, y_lim: float, a0: float, b0: float, c0: float, delta: ModelError,
              x_slow: Any, u_start: float, u_safe: float) -> float:
        self.iterations = 0
        self.relaxation = 1.0
        self.slope = 0.0
        umin = self.u_min
        umax = self.u_max
        if not math.isfinite(y_lim + a0 + b0 + c0 + u_start):
            return self._fallback(u_safe, NON_FINITE)
        if abs(b0) < 1e-12:
            return self._fallback(u_safe, NO_AUTHORITY)
        base = a0 * y_lim + c0
        u = u_start if u_start < umax else umax
        u = u if u > umin else umin
        omega = 1.0
        prev_u = u
        prev_g = 0.0
        prev_du = math.inf
        growing = 0
        k = 0
        while k < self.max_iterations:
            k += 1
            self.iterations = k
            d = delta(y_lim, x_slow, u)
            g = -(base + d) / b0
            if not math.isfinite(g):
                return self._fallback(u_safe, NON_FINITE)
            if k > 1 and abs(u - prev_u) > self._min_du:
                s = (g - prev_g) / (u - prev_u)
                self.slope = s
                if abs(s) < 1.0:
                    omega = 1.0
                elif s < 1.0:
                    omega = 1.0 / (1.0 - s)
                    omega = omega if omega > self.min_relaxation else self.min_relaxation
                else:
                    return self._fallback(u_safe, DIVERGED)
                self.relaxation = omega
            raw = u + omega * (g - u)
            un = raw if raw < umax else umax
            un = un if un > umin else umin
            du = abs(un - u)
            if du <= self.tolerance:
                self.u_lim = u
                self.residual = b0 * (u - g)
                self.converged = True
                self.status = CONVERGED if un == raw else SATURATED
                return u
            if du > prev_du:
                growing += 1
                if growing >= self.patience:
                    return self._fallback(u_safe, DIVERGED)
            else:
                growing = 0
            prev_du = du
            prev_u = u
            prev_g = g
            u = un
        return self._fallback(u_safe, MAX_ITERATIONS)
