"""Soak: a long lockstep run with random operator orders and random faults (sensor dropouts and
link losses of 0.2–3 s), both processes real, RSS of both sampled every simulated minute.

Checks: no crash, no loop error, no false casualty detection, every fault accounted for (each
link loss is exactly its frames in ``lost_frames`` and each fault raises a firmware failsafe
event inside its window), and RSS growth after warm-up. ``test_soak_short`` (10 simulated
minutes) runs by default; ``test_soak_2h`` is ``-m slow``.
"""

from __future__ import annotations

import json
import math

import pytest

from subeps.tools.reliability import RATE_HZ, fw_summary, random_scenario, run_impaired

DT = 1.0 / RATE_HZ
WARM_UP_S = 120.0
RSS_GROWTH_MAX_MB = 1.0


def soak(tmp_path, duration_s: float, seed: int) -> dict:
    text, orders, faults = random_scenario(duration_s, seed)
    r = run_impaired(text, tmp_path, orders=orders, timeout_s=60.0 + duration_s / 5,
                     rss_every_s=60.0)
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    fs = fw_summary(tmp_path / "fw")
    steps = int(round(duration_s * RATE_HZ))
    lost = sum(1 for k in range(steps) for f in faults if f["kind"] == "link_loss"
               and f["t_s"] <= k * DT < f["t_s"] + f["duration_s"])
    fs_times = [e["t_s"] for e in fs["events"] if "failsafe" in e]
    unaccounted = [f for f in faults if not any(
        f["t_s"] - 1e-9 <= t <= f["t_s"] + f["duration_s"] + 0.6 for t in fs_times)]
    warm = [x for x in r.rss if x[0] >= WARM_UP_S]
    growth = {"plant": math.nan, "firmware": math.nan}
    if len(warm) >= 2:
        growth = {"plant": warm[-1][1] - warm[0][1], "firmware": warm[-1][2] - warm[0][2]}
    res = {"plant_rc": r.plant_rc, "firmware_rcs": r.firmware_rcs, "timed_out": r.timed_out,
           "steps": ps["steps"], "expected_steps": steps, "ticks": fs["ticks"],
           "lost_frames": ps["lost_frames"], "expected_lost": lost,
           "loop_errors": fs["loop_errors"], "orders": len(orders),
           "orders_received": fs["orders_received"], "order_timeouts": fs["order_timeouts"],
           "faults": len(faults), "unaccounted": unaccounted,
           "modes": sorted({e["mode"] for e in fs["events"] if "mode" in e}),
           "failsafe_entries": fs["counters"]["failsafe_entries"],
           "rss_growth_mb": growth, "rss": r.rss, "wall_s": r.wall_s,
           "plant_error": ps["error"]}
    (tmp_path / "soak.json").write_text(json.dumps(res, indent=2, default=str) + "\n")
    return res


def check(res: dict) -> None:
    assert res["plant_rc"] == 0 and res["firmware_rcs"] == [0] and not res["timed_out"]
    assert not res["plant_error"] and res["loop_errors"] == 0
    assert res["steps"] == res["expected_steps"] == res["ticks"]
    assert res["lost_frames"] == res["expected_lost"]
    assert res["orders_received"] == res["orders"] and res["order_timeouts"] == 0
    assert res["unaccounted"] == [], res["unaccounted"]
    assert set(res["modes"]) <= {"FAILSAFE", "NORMAL"}           # no false casualty


def check_memory(res: dict) -> None:
    """Logs are written as the run goes (no rows kept in memory): ≤ 1 MB RSS growth."""
    g = res["rss_growth_mb"]
    assert max(g.values()) <= RSS_GROWTH_MAX_MB, g


def test_soak_short(tmp_path) -> None:
    res = soak(tmp_path, 600.0, seed=21)
    check(res)
    assert res["faults"] >= 8 and res["orders"] >= 4
    check_memory(res)


@pytest.mark.slow
def test_soak_2h(tmp_path) -> None:
    res = soak(tmp_path, 7200.0, seed=22)
    check_memory(res)
    check(res)


def test_short_link_loss_during_a_dive_is_not_flooding(tmp_path) -> None:
    """The first 400 s of the 2 h soak (seed 22), in process: a 0.78 s link loss at t = 359.89 s
    while the boat dives at ~1.7 m/s towards a 194 m order at 13 kn gives FAILSAFE 360.4 →
    NORMAL 360.7 and then FLOOD_RECOVERY (emergency blow) at 377.9 s; without that one fault
    there is no flooding detection."""
    from subeps.hil.scenario import load_scenario
    from subeps.hil.sil import run_sil

    text, _, _ = random_scenario(7200.0, 22)
    p = tmp_path / "repro.toml"
    p.write_text(text.replace("duration_s = 7200.0", "duration_s = 400.0"))
    s = run_sil(load_scenario(p).with_link("inproc"), tmp_path / "run", make_plot=False)
    assert not s["flood_recovery"], s["modes"][-3:]
