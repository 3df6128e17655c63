"""Saturation of a value to its physical range (plane stops, shaft limits, valve travel).

The plant's kernels have this copy and the firmware has ``firmware_py.arith.clip`` (same
semantics): each package's on-disk numba cache is stamped with its own sources only, so a
plant kernel that inlined a firmware helper would not be recompiled when that helper changes.
"""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, inline="always")
def clip(x, lo, hi):
    """x limited to [lo, hi] (NaN stays NaN; lo wins if lo > hi)."""
    if x > hi:
        x = hi
    if x < lo:
        x = lo
    return x
