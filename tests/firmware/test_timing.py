"""Per-stage timing (firmware_py/timing.py): the probe covers the tick and changes nothing, the
budget file is checked, overruns are counted and reported in flight.

No figure here is a speed target (those are `subeps bench firmware`'s): the tests check what
the probe and the counting *do* — stage times that add up to the tick, outputs bit-identical
with the probe on or off, every tick counted against a budget no tick can meet.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numba as nb
import numpy as np
import pytest
from alloc import assert_no_allocation

from subeps.firmware_py import timing
from subeps.firmware_py.firmware import LOG, Firmware, tick
from subeps.firmware_py.signals import FS_SENSOR_STALE
from subeps.firmware_py.timing import (
    N_STAGES,
    STAGES,
    TICK,
    BudgetError,
    Monitor,
    budget_path,
    load_budget,
)
from subeps.hil.firmware_node import SLOW_TICK_WARN_EVERY_S, FirmwareNode
from subeps.hil.icd.messages import StatusText
from subeps.hil.links.inproc import inproc_pair
from subeps.hil.plant import Plant
from subeps.tools import wcet

SHIPPED = budget_path("suboff70")


@pytest.fixture(scope="module")
def flight() -> wcet.Flight:
    """A short flight through a link loss (normal and stale-sensor ticks), probe off."""
    path = replace(wcet.PATHS[[p.name for p in wcet.PATHS].index("failsafe")],
                   duration_s=20.0)
    return wcet.fly(path, 20.0, None)


@nb.njit(nogil=True, error_model="numpy")
def _outside(S, P, frames, times, outer, stages) -> None:
    """Each tick timed from outside (cycle counter around the call) beside its probe."""
    for k in range(frames.shape[0]):
        c0 = timing.read_cycle_counter()
        tick(S, P, frames[k], times[k], times[k])
        outer[k] = timing.read_cycle_counter() - c0
        t = S[0].probe
        for i in range(N_STAGES):
            stages[k, i] = t.cycles[i]
        stages[k, N_STAGES] = t.total


def test_stage_times_add_up_to_the_tick(flight) -> None:
    fw = Firmware("suboff70", 20.0)
    fw.s["probe"]["enabled"] = True
    n = len(flight.times)
    outer = np.zeros(n, dtype=np.int64)
    st = np.zeros((n, N_STAGES + 1), dtype=np.int64)
    _outside(fw.state, fw.params, flight.frames, flight.times, outer, st)
    stale = (flight.log["failsafe"] & FS_SENSOR_STALE) != 0
    assert stale.sum() > 10 and (~stale).sum() > 100
    # the stages tile the probed span exactly, and the probed span lies inside the call
    assert np.array_equal(st[:, :N_STAGES].sum(axis=1), st[:, N_STAGES])
    assert np.all(st[:, N_STAGES] <= outer)
    # what the probe leaves out (the call, the tick's first lines, one counter read) is the
    # probe's own small part of the tick, not a stage it misses
    gap = outer - st[:, N_STAGES]
    assert gap.min() < 0.25 * np.median(st[:, N_STAGES])
    # a normal tick passes every stage; a stale-sensor tick validates, runs the jam detectors
    # and holds safe (the navigation and the heaviness observer, each timed in its own stage,
    # only while their own sensors are live: not in this path's gaps)
    assert np.all(st[~stale][:, :N_STAGES] > 0)
    reached = np.flatnonzero(np.all(st[stale][:, :N_STAGES] > 0, axis=0))
    assert [STAGES[i] for i in reached] == ["validate", "detectors", "casualty"]


def test_probe_on_gives_the_same_outputs_bit_for_bit(flight) -> None:
    budget = load_budget("suboff70", 20.0)
    on = wcet.fly(replace(wcet.PATHS[[p.name for p in wcet.PATHS].index("failsafe")],
                          duration_s=20.0), 20.0, budget)
    assert on.monitor.ticks == len(flight.times) and on.monitor.rec[0]["max"][TICK] > 0
    for name in LOG.names:
        assert on.log[name].tobytes() == flight.log[name].tobytes(), name
    fw_off, fw_on = Firmware("suboff70", 20.0), Firmware("suboff70", 20.0)
    fw_on.s["probe"]["enabled"] = True
    for k in range(len(flight.times)):
        for fw in (fw_off, fw_on):
            fw.tick(flight.times[k], flight.frames[k], flight.times[k])
    assert wcet.same_state(fw_off.state, fw_on.state)
    assert not wcet.same_state(fw_off.state, fw_on.state, skip=())     # only the probe differs


# ------------------------------------------------------------------------- the budget file
def test_shipped_budget_has_every_stage_with_its_reason() -> None:
    for rate in (20.0, 50.0):
        b = load_budget("suboff70", rate)
        assert len(b.stage_us) == N_STAGES and all(u > 0 for u in b.stage_us)
        assert all(len(r) > 20 for r in (*b.stage_reason, b.tick_reason))
        assert sum(b.stage_us) <= b.tick_us < b.period_us
        assert b.us(TICK) == pytest.approx(b.tick_share * 1e6 / rate)


def _edited(tmp_path, pattern: str, new: str):
    """The shipped file with the first match of ``pattern`` replaced."""
    text, n = re.subn(pattern, new, SHIPPED.read_text(), count=1)
    assert n == 1, pattern
    f = tmp_path / "budget.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize(("pattern", "new", "message"), [
    (r"\[stages\.output\]", "[stages.outputs]",
     r"stages: unknown keys \['outputs'\], missing keys \['output'\]"),
    (r"\[stages\.navigation\]", '[stages.navigation_extra]\nbudget_us = 1.0\nreason = "x y"\n'
     "[stages.navigation]", r"stages: unknown keys \['navigation_extra'\], missing keys \[\]"),
    (r"(\[stages\.depth_stage\]\n)budget_us", r"\1budget",
     r"stages.depth_stage: unknown keys \['budget'\], missing keys \['budget_us'\]"),
    (r'(\[stages\.orders\]\nbudget_us = [^\n]*\n)reason = "[^"]*"\n', r"\1",
     r"stages.orders: unknown keys \[\], missing keys \['reason'\]"),
    (r'(\[stages\.detectors\]\nbudget_us = [^\n]*\nreason = )"[^"]*"', r'\1"  "',
     r"stages.detectors.reason: missing"),
    (r"(\[stages\.orders\]\nbudget_us = )", r"\1-", r"stages.orders.budget_us = -.*expected"),
    (r"(\[rates\.20\]\n)tick_share", r"\1share", r"rates.20: unknown keys \['share'\]"),
    (r"\[rates\.50\]", "[rates.fifty]", r"rates.fifty: not a rate"),
])
def test_budget_file_errors_name_the_file_and_the_key(tmp_path, pattern, new, message) -> None:
    f = _edited(tmp_path, pattern, new)
    with pytest.raises(BudgetError, match=re.escape(str(f)) + ": " + message):
        load_budget("suboff70", 20.0, f)


def test_budget_for_a_rate_the_file_lacks_or_beyond_the_tick_is_refused(tmp_path) -> None:
    with pytest.raises(BudgetError, match=r"no budget for 30 Hz \(the file has 20, 50\)"):
        load_budget("suboff70", 30.0)
    f = _edited(tmp_path, r"(\[stages\.casualty\]\nbudget_us = )", r"\g<1>1e5 #")
    with pytest.raises(BudgetError, match=r"add up to .* more than the tick's"):
        load_budget("suboff70", 20.0, f)


# ------------------------------------------------------------------------- the monitor
def test_monitor_counts_overruns_and_percentiles_of_known_times() -> None:
    budget = load_budget("suboff70", 20.0)
    probe = timing.PROBE.new()
    mon = Monitor(budget, probe[0], cycles_per_us_=1000.0, trace=8)
    assert probe[0]["enabled"]
    over_us = budget.stage_us[3] + 1.0
    for k in range(100):                    # stage 3 over its budget in every 10th tick
        us = np.full(N_STAGES, 0.5)
        us[3] = over_us if k % 10 == 0 else 1.0
        probe[0]["cycles"][:] = (us * 1000).astype(np.int64)
        probe[0]["total"] = int(probe[0]["cycles"].sum())
        bits = mon.account()
        assert bits == ((1 << 3) if k % 10 == 0 else 0)
    m = mon.rec[0]
    assert m["overruns"][3] == 10 and m["overruns"].sum() == 10 and mon.tick_overruns == 0
    r = mon.report()["stages"]
    assert r["eps_speed_depth"]["max_us"] == pytest.approx(over_us)
    # a quantile is the upper edge of its histogram bin: never below, at most a bin above
    assert 1.0 <= r["eps_speed_depth"]["p50_us"] <= 1.0 + timing.BIN_US + 1e-12
    assert r["eps_speed_depth"]["p99_us"] == pytest.approx(over_us)
    assert r["validate"]["mean_us"] == pytest.approx(0.5)
    assert mon.traced_us().shape == (8, N_STAGES + 1)        # the ring keeps the last 8
    assert mon.traced_us()[-1, 3] == pytest.approx(1.0)


def test_monitor_accounting_allocates_nothing() -> None:
    fw = Firmware("suboff70", 20.0)
    mon = Monitor(load_budget("suboff70", 20.0), fw.s["probe"], trace=64)
    assert_no_allocation(mon.account)


def _fly_node(budget, seconds: float = 12.0):
    """A FirmwareNode (lockstep, in-process links) flown on the plant's frames."""
    from subeps.hil.scenario import Scenario

    sc = Scenario(name="t", path="<t>", duration_s=seconds, eps=True, link="inproc")
    plant = Plant(sc)
    fw = Firmware("suboff70", 20.0)
    hil, plant_end = inproc_pair()
    gcs, ground = inproc_pair()
    node = FirmwareNode(fw, hil, gcs, timing=Monitor(budget, fw.s["probe"]))
    for k in range(sc.steps):
        node.on_sensor(plant.sensor_frame(k))
        plant.command(k, plant_end.recv(0.0))
        plant.step()
    texts = [m.text for m in ground.drain() if isinstance(m, StatusText)]
    return node, texts


def test_every_tick_overruns_a_tiny_budget_warned_at_a_limited_rate() -> None:
    tiny = load_budget("suboff70", 20.0).scaled(0.001 / 250.0)    # tick budget 0.001 µs
    node, texts = _fly_node(tiny)
    s = node.summary()
    n = node.fw.ticks
    assert n == 240 and node.errors == 0
    t = s["timing"]
    assert t["ticks"] == n and t["stages"]["tick"]["overruns"] == n
    assert all(t["stages"][name]["overruns"] == n for name in STAGES)
    assert s["counters"]["timing_overruns"]["tick"] == n
    slow = [x for x in texts if x.startswith("slow tick")]
    assert len(slow) == math.ceil(12.0 / SLOW_TICK_WARN_EVERY_S) == t["slow_tick_warnings"]
    assert t["slow_tick_warnings_suppressed"] == n - len(slow)
    assert re.match(r"slow tick \d+ us > 0 us \(\w+ \d+ us\), 1 overruns t=0.00s", slow[0])
    assert [e["tick_overruns"] for e in s["events"] if "slow_tick_us" in e] == [1, 101, 201]


def test_no_overrun_counted_or_warned_within_a_huge_budget() -> None:
    node, texts = _fly_node(load_budget("suboff70", 20.0).scaled(1e4), seconds=3.0)
    t = node.summary()["timing"]
    assert t["ticks"] == 60 and t["stages"]["tick"]["overruns"] == 0
    assert t["stages"]["tick"]["max_us"] > 0 and not [x for x in texts if "slow tick" in x]


def test_firmware_process_counts_in_real_time_by_default(tmp_path, capsys) -> None:
    from subeps.hil.firmware_process import timing_monitor

    fw = Firmware("suboff70", 20.0)
    assert timing_monitor(fw, "auto", realtime=False) is None
    assert timing_monitor(fw, "off", realtime=True) is None
    mon = timing_monitor(fw, "auto", realtime=True)
    assert mon.budget.file == str(SHIPPED) and fw.s["probe"]["enabled"]
    assert timing_monitor(fw, str(SHIPPED), realtime=False).budget.tick_us == 250.0
    bad = tmp_path / "budget.toml"
    bad.write_text(SHIPPED.read_text().replace("[stages.orders]", "[stages.order]"))
    with pytest.raises(BudgetError, match="stages: unknown keys"):
        timing_monitor(fw, str(bad), realtime=True)
    assert timing_monitor(Firmware("suboff70", 30.0), "auto", realtime=True) is None
    assert "no budget for 30 Hz" in capsys.readouterr().err
