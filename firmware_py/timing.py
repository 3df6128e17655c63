"""Per-stage timing probe of the tick: a cycle counter read between the stages.

Like ArduPilot's ``AP_Scheduler``, which measures every task against its ``max_time_micros``,
the tick marks the end of each of its :data:`STAGES` when the probe is enabled
(``probe.enabled``, a run option); the cost of a disabled probe is one predictable branch per
stage. A mark reads the processor's cycle counter (``llvm.readcyclecounter``: the TSC on x86,
constant-rate and monotonic on every current x86 part) — a few nanoseconds, no call into the
operating system, no allocation. :func:`cycles_per_us` calibrates it against the monotonic
clock once, outside the tick. The stage times of the last tick are in ``probe.cycles``; the
caller (a benchmark, the firmware process) converts, aggregates and checks them against a
budget outside the tick.
"""

from __future__ import annotations

import time

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from subeps.firmware_py.record import F, Record, kernel

STAGES = ("validate", "navigation", "orders", "eps_speed_depth", "depth_stage", "eps_pitch",
          "attitude_heading_speed", "detectors", "casualty", "output")
"""The stages of the tick, in order (budget files name these)."""
N_STAGES = len(STAGES)
(ST_VALIDATE, ST_NAVIGATION, ST_ORDERS, ST_EPS_SPEED_DEPTH, ST_DEPTH_STAGE, ST_EPS_PITCH,
 ST_ATTITUDE, ST_DETECTORS, ST_CASUALTY, ST_OUTPUT) = range(N_STAGES)

PROBE = Record("timing_probe", (
    F("enabled", "", "marks are taken", "?"),
    F("start", "cycles", "counter at the start of the tick", "i8"),
    F("last", "cycles", "counter at the last mark", "i8"),
    F("cycles", "cycles", "each stage's time in the last tick (0: not reached)", "i8",
      shape=(N_STAGES,)),
    F("total", "cycles", "the last tick from its start to its last mark", "i8"),
))


@intrinsic
def read_cycle_counter(typingctx):
    """The processor's cycle counter (llvm.readcyclecounter) as int64."""
    sig = types.int64()

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.IntType(64), [])
        fn = builder.module.declare_intrinsic("llvm.readcyclecounter", fnty=fnty)
        return builder.call(fn, [])

    return sig, codegen


@kernel
def begin(t) -> None:
    """Start of a tick: clear the stage times and take the first mark."""
    if t.enabled:
        for i in range(N_STAGES):
            t.cycles[i] = 0
        c = read_cycle_counter()
        t.start = c
        t.last = c


@kernel
def mark(t, stage: int) -> None:
    """End of ``stage``: its time since the previous mark."""
    if t.enabled:
        c = read_cycle_counter()
        t.cycles[stage] += c - t.last
        t.last = c
        t.total = c - t.start


def cycles_per_us(seconds: float = 0.05) -> float:
    """Cycle-counter ticks per microsecond, measured against the monotonic clock."""
    probe = PROBE.new()
    probe[0]["enabled"] = True
    rates = []
    for _ in range(3):
        begin(probe[0])
        t0 = time.perf_counter_ns()
        while time.perf_counter_ns() - t0 < seconds * 1e9:
            pass
        mark(probe[0], 0)
        t1 = time.perf_counter_ns()
        rates.append(probe[0]["total"] / ((t1 - t0) / 1e3))
    return float(np.median(rates))
