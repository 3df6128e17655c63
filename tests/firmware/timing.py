"""Time of the EPS part of a firmware tick (not a test; run it directly).

    python tests/firmware/timing.py [repeats]

Replays the recorded inputs of ``data/eps_replay.npz`` (6 × 1000 ticks: limits active, solves,
faults) through ``measure`` + ``limit_speed`` + ``limit_depth`` + ``limit_pitch`` in one compiled
call per tick, timed with ``time.perf_counter_ns`` around the call; that includes numba's
dispatch of a call from Python, printed first (an empty kernel with the same arguments) and not
subtracted. Then the same ticks in one compiled loop (the firmware's compiled tick calls the
kernels without any dispatch): mean per tick. Median, p99 and max per repeat; the machine is
shared, so the spread over repeats matters.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from eps_blocks import eps_tick, eps_tick_a  # noqa: E402

from subeps.firmware_py.eps import PARAMS, STATE  # noqa: E402
from subeps.firmware_py.eps_data import load_params  # noqa: E402
from subeps.firmware_py.record import kernel  # noqa: E402

DT = 0.05


@kernel
def _empty(s, p, now, z, zd, th, q, u, dt, so, do, pc) -> float:
    return now


@kernel
def _loop(s, p, X, dt) -> float:
    acc = 0.0
    for k in range(X.shape[0]):
        r = X[k]
        acc += eps_tick(s[0], p[0], k * dt, r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7],
                        r[9])
    return acc


def inputs() -> list[np.ndarray]:
    g = np.load(Path(__file__).with_name("data") / "eps_replay.npz")
    segs = sorted({k.split("/")[0] for k in g.files})
    return [np.ascontiguousarray(g[f"{s}/inputs"], dtype=np.float64) for s in segs]


def per_tick_ns(call, segments) -> np.ndarray:
    clock = time.perf_counter_ns
    out = []
    for X in segments:
        s, p = STATE.new(), PARAMS.new()
        load_params(p)
        for k, (z, zd, th, q, u, _dt, so, do, _g, pc) in enumerate(X):
            t0 = clock()
            call(s, p, k * DT, z, zd, th, q, u, DT, so, do, pc)
            out.append(clock() - t0)
    return np.array(out)


def main(repeats: int = 5) -> None:
    segments = inputs()
    n = sum(len(X) for X in segments)
    per_tick_ns(eps_tick_a, segments[:1])          # compile / load the cache
    per_tick_ns(_empty, segments[:1])
    s, p = STATE.new(), PARAMS.new()
    load_params(p)
    _loop(s, p, segments[0][:10], DT)
    print(f"EPS tick = measure + 3 limits, {n} recorded ticks, {repeats} repeats [µs]")
    for name, call in (("empty call (dispatch)", _empty), ("EPS tick, one call", eps_tick_a)):
        for r in range(repeats):
            t = per_tick_ns(call, segments) / 1e3
            print(f"  {name:22s} #{r}: median {np.median(t):6.2f}  p99 "
                  f"{np.percentile(t, 99):6.2f}  max {t.max():7.2f}")
    for r in range(repeats):
        total = 0
        for X in segments:
            s, p = STATE.new(), PARAMS.new()
            load_params(p)
            t0 = time.perf_counter_ns()
            _loop(s, p, X, DT)
            total += time.perf_counter_ns() - t0
        print(f"  compiled loop          #{r}: mean {total / n / 1e3:6.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
