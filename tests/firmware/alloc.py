"""Allocation check for per-tick methods, shared by the firmware tests.

tracemalloc traces every Python object and NumPy buffer allocation. ``allocation_profile`` warms
a call up (compilation, caches, free lists) first untraced and then traced, and then measures,
over ``n`` further calls, the *growth* of traced memory (anything a call keeps) and the
transient *peak* above the starting level (temporaries a call makes and frees again, such as a
NumPy temporary from ``a*b + c`` or a ufunc's 0-d array for a Python scalar operand).

The loop is ``itertools.repeat``, which makes no int objects, and the garbage collector is off
during the measurement so that a collection cannot hide or add memory. tracemalloc traces the
whole process, so another thread (a link's receive thread, an interpreter cache refilled once)
can add a kilobyte to one window: growth and peak are the least over ``windows`` successive
windows of ``n`` calls — a call that keeps anything grows every window by ≥ 16 B × n, and a
call's temporaries reach the same peak in every window.
"""

from __future__ import annotations

import gc
import tracemalloc
from collections.abc import Callable
from itertools import repeat

from numba.core.runtime import _nrt_python, rtsys

# A per-call leak of even one small object over 10,000 calls is ≥ 160 kB; this slack covers only
# the one-off churn of interpreter caches (a few objects replaced once, e.g. numba's
# last-argument cache).
MAX_GROWTH = 256


def allocation_profile(call: Callable[[], object], n: int = 10_000,
                       warmup: int = 1_000, windows: int = 3) -> tuple[int, int]:
    """(growth, peak) in bytes over ``n`` calls of ``call`` after warm-up: the least of each over
    ``windows`` windows (a call's own allocations show in every window)."""
    for _ in repeat(None, warmup):
        call()
    gc.collect()
    enabled = gc.isenabled()
    gc.disable()
    tracemalloc.start()
    try:
        for _ in repeat(None, warmup):
            call()
        growth = peak = None
        for _ in range(windows):
            before, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for _ in repeat(None, n):
                call()
            after, top = tracemalloc.get_traced_memory()
            growth = after - before if growth is None else min(growth, after - before)
            peak = top - before if peak is None else min(peak, top - before)
    finally:
        tracemalloc.stop()
        if enabled:
            gc.enable()
    return growth, peak


def assert_no_allocation(call: Callable[[], object], n: int = 10_000,
                         max_peak: int | None = None) -> tuple[int, int]:
    """Fail if ``n`` calls grow traced memory, or (if given) exceed a transient ``max_peak``."""
    growth, peak = allocation_profile(call, n)
    assert growth <= MAX_GROWTH, f"traced memory grew by {growth} B over {n} calls"
    if max_peak is not None:
        assert peak <= max_peak, f"transient allocations reached {peak} B (limit {max_peak} B)"
    return growth, peak


def nrt_allocations(call: Callable[[], object], n: int = 1000) -> tuple[int, int]:
    """(allocations, frees) numba's runtime counts over ``n`` calls of a compiled ``call``:
    the boxes of its array arguments, nothing else, if it allocates nothing itself."""
    call()
    enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        for _ in repeat(None, n):
            call()
        after = rtsys.get_allocation_stats()
    finally:
        if not enabled:
            _nrt_python.memsys_disable_stats()
    return after.alloc - before.alloc, after.free - before.free
