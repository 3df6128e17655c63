"""Scalar helpers of the compiled tick (one copy each)."""

from __future__ import annotations

import math

from subeps.firmware_py.record import kernel


@kernel
def clip(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi] (NaN stays NaN; lo wins if lo > hi)."""
    if x > hi:
        x = hi
    if x < lo:
        x = lo
    return x


@kernel
def wrap_pi(a: float) -> float:
    """Angle a [rad] wrapped to [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def finite(x: float) -> bool:
    return x == x and abs(x) < math.inf


@kernel
def lerp_table(xs, ys, n: int, x: float) -> float:
    """Piecewise-linear y(x) over the first ``n`` breakpoints ``xs`` (increasing), the end
    values held outside; a non-finite x gives the first value."""
    if n <= 1 or not x > xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    k = 1
    while xs[k] < x:
        k += 1
    w = (x - xs[k - 1]) / (xs[k] - xs[k - 1])
    return ys[k - 1] + w * (ys[k] - ys[k - 1])
