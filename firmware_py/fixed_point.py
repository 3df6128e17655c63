"""Dynamic-trim limit detection: the command at which a limit parameter settles on its limit.

The EPS models each limit parameter y (speed, depth, pitch) by
``ẏ = a₀y + b₀u + c₀ + Δ̂(y, x_s, u)`` (relative degree 1) or
``ÿ = a₁ẏ + a₀y + b₀u + c₀ + Δ̂`` (relative degree 2). At dynamic trim the fast derivatives are
zero, so both forms reduce to ``0 = a₀·y + b₀·u + c₀ + Δ̂(y, x_s, u)``; with ``y = y_lim`` this is
solved for ``u_lim`` by the fixed-point iteration (Horn et al. 1998; Yavrucuk 2003)

    u^{k+1} = g(u^k) = −[a₀·y_lim + c₀ + Δ̂(y_lim, x_s, u^k)] / b₀,

which contracts when ``|∂Δ̂/∂u| < |b₀|``, i.e. when the slope s = g′ has |s| < 1. The slope is
estimated from successive iterates; where |s| ≥ 1 with s < 1 the step is relaxed,
``u ← u + ω·(g(u) − u)`` with ``ω = 1/(1 − s)`` (which makes the relaxed map's slope zero for a
locally linear Δ̂, a secant step). For s ≥ 1 no relaxation factor in (0, 1] can contract, so the
solver gives up. Iterates are clipped to the command range, so a limit that lies beyond the
range converges onto the range bound (``SATURATED``): that bound is then the right limit
command. The iteration count is bounded; on failure the caller's safe value is returned and
the status says why.

The tick path is scalar Python arithmetic plus calls of Δ̂, which must not allocate either
(e.g. a bound method of a network from ``firmware_py.nn``). Results are written into the
solver's attributes (its preallocated result record); nothing is raised.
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
STATUS_NAMES = ("converged", "saturated", "max_iterations", "diverged", "non_finite",
                "no_authority")

ModelError = Callable[[float, Any, float], float]
"""Δ̂(y, x_s, u) → float: modelling-error estimate at limit value y, slow state x_s, command u."""


class DynamicTrimSolver:
    """Fixed-point solver for ``0 = a₀·y_lim + b₀·u + c₀ + Δ̂(y_lim, x_s, u)``.

    ``u_min``/``u_max``: the command range the iterates are kept in; ``tolerance``: convergence
    threshold on the (relaxed, clipped) update |Δu|; ``max_iterations``: hard bound on Δ̂
    evaluations per solve; ``min_relaxation``: smallest ω used; ``patience``: consecutive growing
    steps accepted before declaring divergence.

    After ``solve``: ``u_lim``, ``converged``, ``status``, ``iterations``, ``residual`` (the trim
    equation's value a₀y + b₀u + c₀ + Δ̂ at the returned u, in units of ẏ or ÿ; NaN after a
    fallback), ``slope`` (last estimate of g′) and ``relaxation`` (last ω).
    """

    def __init__(self, *, u_min: float, u_max: float, tolerance: float = 1e-6,
                 max_iterations: int = 12, min_relaxation: float = 0.05, patience: int = 3):
        if not u_min < u_max:
            raise ValueError(f"dynamic trim: need u_min < u_max, got [{u_min}, {u_max}]")
        if not tolerance > 0.0 or max_iterations < 1 or not 0.0 < min_relaxation <= 1.0:
            raise ValueError("dynamic trim: need tolerance > 0, max_iterations ≥ 1, "
                             "0 < min_relaxation ≤ 1")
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
        """Solve for the limit command; return ``u_lim`` (also in ``self.u_lim``).

        ``firmware_py.nn._solve_trim`` is this iteration compiled with the EPS's Δ̂ (used by
        ``LimitParameterEstimator`` with an ``eps.ModelErrorNetwork``); a change here must be
        made there too (tests/firmware/test_compiled_eps.py checks they agree bit for bit).
        """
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
