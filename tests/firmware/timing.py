"""Per-call time of each per-tick EPS/autopilot method (not a test; run it directly).

    PYTHONPATH=. python tests/firmware/timing.py [calls]

Prints median, p99 and max of ``time.perf_counter_ns`` around each call (default 100,000 calls
after 2,000 warm-up calls), in µs; the timer's own cost (an empty call) is printed first and
not subtracted.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from eps_blocks import per_tick_calls  # noqa: E402


def per_call_ns(call, n: int) -> np.ndarray:
    for _ in range(2000):
        call()
    out = np.empty(n, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        call()
        out[i] = clock() - t0
    return out


def main(n: int = 100_000) -> None:
    rows = [("(empty call: timer cost)", per_call_ns(lambda: None, n))]
    rows += [(name, per_call_ns(call, n)) for name, call in per_tick_calls().items()]
    width = max(len(r[0]) for r in rows)
    print(f"{'method':{width}}  {'median':>8} {'p99':>8} {'max':>8}   [µs, {n} calls]")
    for name, t in rows:
        print(f"{name:{width}}  {np.median(t) / 1e3:8.2f} {np.percentile(t, 99) / 1e3:8.2f} "
              f"{t.max() / 1e3:8.2f}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 100_000)
