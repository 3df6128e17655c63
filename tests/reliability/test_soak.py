"""Soak: a long lockstep run with random operator orders and random faults (sensor dropouts and
link losses of 0.2–3 s), both processes real, RSS of both sampled every simulated minute.

Checks: no crash, no loop error, no false casualty detection, every order applied at the tick it
is stamped for, every fault accounted for: each link loss is exactly its frames in
``lost_frames``; the firmware's validator counts a non-finite value of a channel on exactly the
steps it, or a channel of its validity group, dropped out or the link was lost; a fault on a
*required* channel or a link loss raises a firmware failsafe event inside its window, while a
non-required channel (the shaft tachometer) only marks itself (firmware_py/sensor_limits.toml);
and RSS growth after warm-up. ``test_soak_short`` (10 simulated minutes) runs by default;
``test_soak_2h`` is ``-m slow``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from subeps.tools.reliability import (
    RATE_HZ,
    fw_summary,
    random_scenario,
    run_impaired,
    steps_in,
)

WARM_UP_S = 120.0
RSS_GROWTH_MAX_MB = 1.0


def tick_of(t_s: float) -> float:
    """The time of the first tick at or after t_s (when a stamped order applies)."""
    return math.ceil(t_s * RATE_HZ - 1e-6) / RATE_HZ


def required_channels() -> set[str]:
    """The sensor fields whose staleness is the stale-sensor failsafe."""
    import tomllib

    from subeps.firmware_py import validate

    limits = tomllib.loads(Path(validate.__file__).with_name("sensor_limits.toml").read_text())
    return {name for name, f in limits["fields"].items() if f["required"]}


def group_of(channel: str) -> tuple[str, ...]:
    """The channels that share ``channel``'s validity bit: one dropping out clears the group."""
    from subeps.hil.icd.messages import SENSOR_GROUPS

    return next(names for names in SENSOR_GROUPS.values() if channel in names)


def soak(tmp_path, duration_s: float, seed: int) -> dict:
    text, orders, faults = random_scenario(duration_s, seed)
    r = run_impaired(text, tmp_path, timeout_s=60.0 + duration_s / 5, rss_every_s=60.0)
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    fs = fw_summary(tmp_path)
    steps = int(round(duration_s * RATE_HZ))
    lost = sum(steps_in(f["t_s"], f["duration_s"]) for f in faults if f["kind"] == "link_loss")
    fs_times = [e["t_s"] for e in fs["events"] if "failsafe" in e]
    required = required_channels()
    unaccounted = [f for f in faults if (f["kind"] == "link_loss" or f["channel"] in required)
                   and not any(f["t_s"] - 1e-9 <= t <= f["t_s"] + f["duration_s"] + 0.6
                               for t in fs_times)]
    counted = {c: v["nonfinite"] for c, v in fs["counters"]["validator"].items()
               if c != "frame"}
    expected_nan = {c: lost + sum(steps_in(f["t_s"], f["duration_s"]) for f in faults
                                  if f.get("channel") in group_of(c)) for c in counted}
    applied = [e["t_s"] for e in fs["events"] if "order" in e]
    late = [(o["t_s"], t) for o, t in zip(orders, applied, strict=False)
            if abs(t - tick_of(o["t_s"])) > 1e-6]
    warm = [x for x in r.rss if x[0] >= WARM_UP_S]
    growth = {"plant": math.nan, "firmware": math.nan}
    if len(warm) >= 2:
        growth = {"plant": warm[-1][1] - warm[0][1], "firmware": warm[-1][2] - warm[0][2]}
    res = {"plant_rc": r.plant_rc, "firmware_rcs": r.firmware_rcs, "timed_out": r.timed_out,
           "steps": ps["steps"], "expected_steps": steps, "ticks": fs["ticks"],
           "lost_frames": ps["lost_frames"], "expected_lost": lost,
           "loop_errors": fs["loop_errors"], "orders": len(orders),
           "orders_received": fs["orders_received"], "orders_applied": len(applied),
           "orders_late": late, "faults": len(faults), "unaccounted": unaccounted,
           "nonfinite_counted": counted, "nonfinite_expected": expected_nan,
           "modes": sorted({e["mode"] for e in fs["events"] if "mode" in e}),
           "failsafe_entries": fs["counters"]["failsafe_entries"],
           "rss_growth_mb": growth, "rss": r.rss, "wall_s": r.wall_s,
           "plant_error": ps["error"]}
    (tmp_path / "soak.json").write_text(json.dumps(res, indent=2, default=str) + "\n")
    return res


def check(res: dict) -> None:
    brief = {k: res[k] for k in ("plant_rc", "firmware_rcs", "timed_out", "plant_error",
                                 "loop_errors", "steps", "ticks", "wall_s")}
    assert res["plant_rc"] == 0 and res["firmware_rcs"] == [0] and not res["timed_out"], brief
    assert not res["plant_error"] and res["loop_errors"] == 0, brief
    assert res["steps"] == res["expected_steps"] == res["ticks"], brief
    assert res["lost_frames"] == res["expected_lost"]
    # every order received before the start and applied at the tick it was stamped for
    assert res["orders_received"] == res["orders_applied"] == res["orders"]
    assert res["orders_late"] == []
    assert res["unaccounted"] == [], res["unaccounted"]
    assert res["nonfinite_counted"] == res["nonfinite_expected"]
    assert set(res["modes"]) <= {"FAILSAFE", "NORMAL"}           # no false casualty


def check_memory(res: dict) -> None:
    """Logs are written as the run goes (no rows kept in memory): ≤ 1 MB RSS growth."""
    g = res["rss_growth_mb"]
    assert max(g.values()) <= RSS_GROWTH_MAX_MB, g


@pytest.mark.reliability(area="Soak", row="10 simulated minutes, random orders and faults, "
                         "lockstep, real processes", expected="no crash or loop error, every "
                         "order applied at its tick, every fault accounted for, no false "
                         "casualty, RSS growth ≤ 1 MB")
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


@pytest.mark.reliability(area="Regression", row="0.78 s link loss during a 13 kn dive (2 h "
                         "soak, seed 22, t = 359.89 s)", expected="no flooding detected (the "
                         "failure: a false emergency blow at 377.9 s)")
def test_short_link_loss_during_a_dive_is_not_flooding(tmp_path) -> None:
    """The first 400 s of the 2 h soak (seed 22), in process: a 0.78 s link loss at t = 359.89 s
    while the boat dives at ~1.7 m/s towards a 194 m order at 13 kn gives FAILSAFE 360.4 →
    NORMAL 360.7; the failure guarded against: FLOOD_RECOVERY (a false emergency blow) at
    377.9 s, and without that one fault no flooding detection."""
    from subeps.hil.scenario import load_scenario
    from subeps.hil.sil import run_sil

    text, _, faults = random_scenario(7200.0, 22)
    p = tmp_path / "repro.toml"
    p.write_text(text.replace("duration_s = 7200.0", "duration_s = 400.0"))
    s = run_sil(load_scenario(p).with_link("inproc"), tmp_path / "run", make_plot=False)
    losses = [f for f in faults if f["kind"] == "link_loss" and f["t_s"] < 400.0]
    assert losses[-1] == {"t_s": 359.89, "kind": "link_loss", "duration_s": 0.78}
    assert s["lost_frames"] == sum(steps_in(f["t_s"], f["duration_s"]) for f in losses)
    assert not s["flood_recovery"] and s["casualties"] == [], s["modes"][-3:]
