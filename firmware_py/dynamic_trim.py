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

The solver does not call Δ̂ itself (reverse communication, as ARPACK does): :func:`begin` starts
a solve and :func:`advance` takes Δ̂ at the iterate ``s.u`` and says whether it wants another
one, so one compiled solver serves any Δ̂ (the estimator's loop over the model-error network,
a test's analytic function)::

    if begin(s, p, y_lim, a0, b0, c0, u_start, u_safe):
        while advance(s, p, delta(y_lim, s.u)):
            pass
    u_lim = s.u_lim

After a solve: ``u_lim``, ``converged``, ``status`` (:data:`STATUS_NAMES`), ``iterations`` (Δ̂
evaluations), ``residual`` (the trim equation's value a₀y + b₀u + c₀ + Δ̂ at the returned u, in
units of ẏ or ÿ; NaN after a fallback), ``slope`` (last estimate of g′), ``relaxation`` (last ω)
and ``failures`` (fallbacks so far). Nothing raises, nothing allocates.
"""

from __future__ import annotations

import math

from subeps.firmware_py.record import F, Record, kernel

CONVERGED = 0
SATURATED = 1
MAX_ITERATIONS = 2
DIVERGED = 3
NON_FINITE = 4
NO_AUTHORITY = 5
STATUS_NAMES = ("converged", "saturated", "max_iterations", "diverged", "non_finite",
                "no_authority")

PARAMS = Record("dynamic_trim_params", (
    F("u_min", "u", "lower end of the command range the iterates are kept in"),
    F("u_max", "u", "upper end of the command range"),
    F("tolerance", "u", "convergence threshold on the (relaxed, clipped) update |Δu|",
      lo=1e-300),
    F("max_iterations", "", "bound on Δ̂ evaluations per solve", "i8", init=12, lo=1,
      hi=1000),
    F("min_relaxation", "1", "smallest relaxation factor ω", init=0.05, lo=1e-6, hi=1.0),
    F("patience", "", "consecutive growing steps accepted before declaring divergence", "i8",
      init=3, lo=1, hi=1000),
), "Constants of a dynamic-trim solver.")

STATE = Record("dynamic_trim_state", (
    F("u_lim", "u", "the last solve's limit command"),
    F("converged", "", "the last solve converged", "?"),
    F("status", "", "STATUS_NAMES index of the last solve", "i8", init=MAX_ITERATIONS),
    F("iterations", "", "Δ̂ evaluations of the last solve", "i8"),
    F("residual", "ÿ", "trim equation at u_lim (NaN after a fallback)", init=math.nan),
    F("slope", "1", "last estimate of g′"),
    F("relaxation", "1", "last relaxation factor ω", init=1.0),
    F("failures", "", "solves that fell back to the safe value", "i8"),
    F("u", "u", "iterate at which Δ̂ is wanted"),
    F("u_safe", "u", "fallback value of the solve in progress"),
    F("base", "ÿ", "a₀·y_lim + c₀ of the solve in progress"),
    F("b0", "ÿ/u", "b₀ of the solve in progress"),
    F("prev_u", "u", "previous iterate"),
    F("prev_g", "u", "g at the previous iterate"),
    F("prev_du", "u", "previous |Δu|"),
    F("growing", "", "consecutive growing steps", "i8"),
), "Result of the last solve and the iteration in progress.")


@kernel
def _fallback(s, p, status: int) -> None:
    u = s.u_safe if abs(s.u_safe) < math.inf else 0.5 * (p.u_min + p.u_max)
    u = u if u < p.u_max else p.u_max
    s.u_lim = u if u > p.u_min else p.u_min
    s.converged = False
    s.status = status
    s.residual = math.nan
    s.failures += 1


@kernel
def begin(s, p, y_lim: float, a0: float, b0: float, c0: float, u_start: float,
          u_safe: float) -> bool:
    """Start a solve from ``u_start``; True: evaluate Δ̂ at ``s.u`` and call :func:`advance`.
    False: finished already (a non-finite input or no control authority: fallback to
    ``u_safe``, or mid-range if that is not finite)."""
    s.iterations = 0
    s.relaxation = 1.0
    s.slope = 0.0
    s.u_safe = u_safe
    if not abs(y_lim + a0 + b0 + c0 + u_start) < math.inf:
        _fallback(s, p, NON_FINITE)
        return False
    if abs(b0) < 1e-12:
        _fallback(s, p, NO_AUTHORITY)
        return False
    s.base = a0 * y_lim + c0
    s.b0 = b0
    u = u_start if u_start < p.u_max else p.u_max
    u = u if u > p.u_min else p.u_min
    s.u = u
    s.prev_u = u
    s.prev_g = 0.0
    s.prev_du = math.inf
    s.growing = 0
    s.iterations = 1
    return True


@kernel
def advance(s, p, delta: float) -> bool:
    """One iteration with ``delta`` = Δ̂(y_lim, x_s, s.u); True: evaluate Δ̂ at the new ``s.u``
    and call again. False: finished (``s.u_lim`` and the status are the result)."""
    k = s.iterations
    u = s.u
    g = -(s.base + delta) / s.b0
    if not abs(g) < math.inf:
        _fallback(s, p, NON_FINITE)
        return False
    if k > 1 and abs(u - s.prev_u) > 1e-12 * (p.u_max - p.u_min):
        sl = (g - s.prev_g) / (u - s.prev_u)
        s.slope = sl
        if abs(sl) < 1.0:
            omega = 1.0
        elif sl < 1.0:
            omega = 1.0 / (1.0 - sl)
            omega = omega if omega > p.min_relaxation else p.min_relaxation
        else:
            _fallback(s, p, DIVERGED)
            return False
        s.relaxation = omega
    omega = s.relaxation
    raw = u + omega * (g - u)
    un = raw if raw < p.u_max else p.u_max
    un = un if un > p.u_min else p.u_min
    du = abs(un - u)
    if du <= p.tolerance:
        s.u_lim = u
        s.residual = s.b0 * (u - g)
        s.converged = True
        s.status = CONVERGED if un == raw else SATURATED
        return False
    if du > s.prev_du:
        s.growing += 1
        if s.growing >= p.patience:
            _fallback(s, p, DIVERGED)
            return False
    else:
        s.growing = 0
    s.prev_du = du
    s.prev_u = u
    s.prev_g = g
    s.u = un
    if k < p.max_iterations:
        s.iterations = k + 1
        return True
    _fallback(s, p, MAX_ITERATIONS)
    return False
