"""The worst-path driver (tools/wcet.py) really takes each expensive branch of the tick.

Coverage of the branch, from the firmware's own state and counters, not time: iteration counts
at the cap, EpsLimit bits, projections, detector timers, failsafe entries and exits, override
transitions, validator counts. Each path flies with the probe on and a monitor counting, as the
benchmark flies it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from subeps.firmware_py.eps import CHANNELS
from subeps.firmware_py.timing import N_STAGES, TICK, load_budget
from subeps.tools import wcet
from subeps.tools.bench_firmware import gate


@pytest.fixture(scope="module")
def budget():
    return load_budget("suboff70", 20.0)


@pytest.mark.parametrize("path", wcet.PATHS, ids=[p.name for p in wcet.PATHS])
def test_worst_path_reaches_its_branches(path, budget) -> None:
    f = wcet.fly(path, 20.0, budget)
    assert path.reaches and not f.missed(path.reaches), f.facts
    n = len(f.times)
    assert f.monitor.ticks == n and f.monitor.traced_us().shape == (n, N_STAGES + 1)
    assert f.counters["internal_errors"] == 0


def test_trim_path_holds_every_solve_of_every_channel_at_its_cap(budget) -> None:
    path = next(p for p in wcet.PATHS if p.name == "trim_at_cap")
    seen = []

    def watch(fw, facts):
        path.watch(fw, facts)
        e = fw.s["eps"]
        seen.append([(int(e[ch][s]["iterations"]), bool(e[ch][s]["converged"]),
                      int(fw.p["eps"][ch]["solver"]["max_iterations"]))
                     for ch in CHANNELS for s in wcet._solves(e, ch)])

    wcet.fly(replace(path, watch=watch, duration_s=5.0), 20.0, budget)
    late = seen[20:]                        # after the first second
    assert len(late) == 80 and all(len(t) >= 5 for t in late)     # all three channels solved
    at_cap = np.mean([it == cap and not ok for t in late for it, ok, cap in t])
    assert at_cap > 0.95, at_cap


def test_ordinary_flight_does_not_take_the_forced_branches() -> None:
    f = wcet.fly(wcet.ORDINARY, 20.0, None)
    assert f.facts["ticks_depth_limiting"] > 0                 # the EPS does limit a while
    assert f.facts["ticks_all_channels_limiting"] == 0
    assert f.counters["failsafe_entries"] == 0 and f.counters["casualty"] == "NONE"


def _row(p99: float, worst: float, budget: float) -> dict:
    return {"budget_us": budget, "p99_us": {"median": p99}, "worst_p99_us": {"median": worst},
            "worst_path": "p"}


def test_gate_fails_on_a_p99_over_budget_or_a_missed_branch() -> None:
    ok = {"validate": _row(1.0, 2.0, 3.0), "tick": _row(10.0, 20.0, 250.0)}
    assert gate(ok, {"p": {"missed": []}}) == []
    assert gate({**ok, "eps_pitch": _row(1.0, 61.0, 60.0)}, {}) == [
        "eps_pitch: p99 1.00 µs (worst path 61.00 µs, p) > budget 60 µs"]
    assert gate(ok, {"p": {"missed": ["ticks_hold"]}}) == ["path p missed ticks_hold"]
    assert TICK == N_STAGES
