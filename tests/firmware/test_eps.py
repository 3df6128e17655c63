"""The EPS on its records: what every status field means, the speed limits at depth, the
pitch-order guard, the round robin, the override's hard limits, parameter loading, faults,
determinism and allocations. (Against the plant: test_eps_closed_loop.py.)"""

from __future__ import annotations

import hashlib
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from eps_blocks import Eps
from numba.core.runtime import _nrt_python, rtsys

from subeps.firmware_py import eps as E
from subeps.firmware_py import eps_data
from subeps.firmware_py.dynamic_trim import MAX_ITERATIONS
from subeps.firmware_py.eps import CHANNELS, STATUS
from subeps.firmware_py.eps_data import load_params
from subeps.firmware_py.record import ParameterError
from subeps.firmware_py.signals import (
    EPS_STATUS,
    KNOT_MPS,
    EpsChannel,
    EpsLimit,
    EpsOverride,
    SoeBoundary,
)
from subeps.firmware_py.soe_table import DATA_DIR as SOE_DIR
from subeps.firmware_py.weights import WeightsFileError

SOE = Path(__file__).with_name("data") / "soe_synthetic.json"
TABLE = json.loads(SOE.read_text())
DT = 0.05
KN15 = 15 * KNOT_MPS


def z_max(u_mps: float) -> float:
    """The table's deep boundary at u: a row's own value on a row, the shallower of the two
    rows between them (the EPS does not interpolate a boundary that can fall steeply)."""
    kn = u_mps / KNOT_MPS
    sp, zm = np.array(TABLE["speed_kn"], float), np.array(TABLE["z_max_m"], float)
    if kn <= sp[0] or kn >= sp[-1]:
        return float(zm[0] if kn <= sp[0] else zm[-1])
    k = int(np.searchsorted(sp, kn))
    return float(zm[k] if abs(sp[k] - kn) < 1e-9 else min(zm[k - 1], zm[k]))


def tick(e: Eps, k: int, z: float, u: float, *, speed: float, depth: float, pitch: float,
         th: float = 0.0, zd: float = 0.0, q: float = 0.0) -> tuple[float, float, float]:
    e.measure(k * DT, z, zd, th, q, u, DT)
    a = e.limit_speed(speed, z, u, DT)
    b = e.limit_depth(depth, z, u, DT)
    c = e.limit_pitch(pitch, th, u, DT)
    return a, b, c


@pytest.fixture(scope="module")
def linear():
    """No Δ̂ (prior off, online part not learning and zero): the limit commands are the
    limits themselves and the trim predictions are the commands."""
    return lambda: Eps("suboff70", DT, soe_path=SOE, prior=False, learn=False)


def test_the_status_is_the_icd_group_by_name():
    assert STATUS.names == EPS_STATUS.names
    assert E.STATE.dtype["status"] == EPS_STATUS.dtype
    assert (EpsLimit.SPEED_HI, EpsLimit.DEPTH_HI, EpsLimit.PITCH_HI) == (1, 4, 16)
    assert (EpsChannel.SPEED, EpsChannel.DEPTH, EpsChannel.PITCH) == (1, 2, 4)


def test_every_status_field_means_what_the_icd_says(linear):
    e = linear()
    p = e.p
    z, u = 100.0, KN15
    th = -0.05
    st = e.status
    # orders inside every limit: nothing active
    a, b, c = tick(e, 0, z, u, speed=KN15, depth=120.0, pitch=0.05, th=th)
    assert st["active_limits"] == 0
    # the SOE boundary at the present speed, and the margins
    assert st["z_max_m"] == pytest.approx(z_max(u), abs=1e-9)
    assert st["z_min_m"] == pytest.approx(15.0)
    assert st["depth_margin_m"] == pytest.approx(z_max(u) - p["depth_margin_m"] - z)
    assert st["pitch_margin_rad"] == pytest.approx(p["pitch_max_rad"] - abs(th))
    # requested and limited: the inputs and the returned commands
    assert (st["speed_requested_mps"], st["depth_requested_m"], st["pitch_requested_rad"]) == (
        KN15, 120.0, 0.05)
    assert (st["speed_limited_mps"], st["depth_limited_m"], st["pitch_limited_rad"]) == (a, b, c)
    # limit commands: with Δ̂ = 0 the depth and pitch ones are the limits themselves
    assert st["depth_hi_m"] == pytest.approx(z_max(u) - p["depth_margin_m"], abs=0.02)
    assert st["depth_lo_m"] == pytest.approx(15.0 + p["depth_shallow_margin_m"], abs=0.02)
    lim = p["pitch_max_rad"] - p["pitch_margin_rad"]
    assert st["pitch_hi_rad"] == pytest.approx(lim) and st["pitch_lo_rad"] == pytest.approx(-lim)
    # speed limits: the table's speeds whose deep boundary (less the margin) is below 100 m
    lo, hi = E.speed_limits(e.s, p, z)
    assert (lo, hi) == (0.0, p["speed_order_max_mps"])
    assert st["speed_hi_mps"] <= hi and st["speed_lo_mps"] == 0.0
    # the speed margin: the order's distance to the nearer limit
    assert st["speed_margin_mps"] == pytest.approx(st["speed_hi_mps"] - KN15)
    # trim predictions: with Δ̂ = 0 (a₀ = −b₀, c₀ = 0) where the last commands would settle
    assert st["trim_depth_m"] == pytest.approx(float(e.s["depth"]["command"]))
    assert st["trim_pitch_rad"] == pytest.approx(float(e.s["pitch"]["command"]))
    assert st["trim_speed_mps"] == pytest.approx(float(e.s["speed"]["command"]))
    # every solve converged on the first tick; iterations: the largest count of the tick
    assert st["converged"] == EpsChannel.ALL
    counts = [int(e.s[c][s]["iterations"]) for c in CHANNELS
              for s in ("upper", "lower") if c != "speed" or s == "upper"]
    assert st["iterations"] == max(counts) and st["iterations"] >= 2
    assert st["interventions"] == 0

    # orders beyond the limits: each active bit in the ICD's order, interventions counted
    tick(e, 1, z, u, speed=12.0, depth=400.0, pitch=0.5, th=th)
    assert st["active_limits"] == EpsLimit.SPEED_HI | EpsLimit.DEPTH_HI | EpsLimit.PITCH_HI
    assert st["interventions"] == 3
    assert st["speed_margin_mps"] < 0.0 and st["speed_limited_mps"] < 12.0
    tick(e, 2, z, u, speed=KN15, depth=1.0, pitch=-0.5, th=th)
    assert st["active_limits"] == EpsLimit.DEPTH_LO | EpsLimit.PITCH_LO
    assert st["interventions"] == 3                   # a side switch is not a new activation
    tick(e, 3, z, u, speed=KN15, depth=120.0, pitch=0.0, th=th)
    assert st["active_limits"] == 0 and st["interventions"] == 3
    tick(e, 4, z, u, speed=KN15, depth=400.0, pitch=0.0, th=th)
    assert st["active_limits"] == EpsLimit.DEPTH_HI and st["interventions"] == 4


def table_id(path: Path) -> int:
    """The ICD's SOE table id of a file: the first 4 bytes of its sha256, big-endian."""
    return int.from_bytes(hashlib.sha256(path.read_bytes()).digest()[:4], "big")


@pytest.mark.parametrize(("boundary", "code", "samples"), [
    ("robust", SoeBoundary.ROBUST, TABLE["provenance"]["samples"]),
    ("nominal", SoeBoundary.NOMINAL, 0)])
def test_the_status_names_the_soe_table_it_was_computed_against(boundary, code, samples):
    """The table's id (from its file's bytes), the boundary in use and, for the robust one, the
    samples it was built from: in the status from the first measurement on, every tick."""
    e = Eps("suboff70", DT, soe_path=SOE, soe_boundary=boundary)
    assert (e.p["soe_table_id"], e.p["soe_boundary"], e.p["soe_samples"]) == (
        table_id(SOE), code, samples)
    st = e.status
    for k in range(4):
        tick(e, k, 100.0, KN15, speed=KN15, depth=120.0, pitch=0.0)
        assert (st["soe_table_id"], st["soe_boundary"], st["soe_samples"]) == (
            table_id(SOE), code, samples), k
        st["soe_table_id"] = st["soe_boundary"] = st["soe_samples"] = 0


def test_converged_bits_name_the_channel_whose_solve_failed(linear):
    for ch, bit in (("speed", EpsChannel.SPEED), ("depth", EpsChannel.DEPTH),
                    ("pitch", EpsChannel.PITCH)):
        e = linear()
        sol = e.p[ch]["solver"]
        sol["max_iterations"] = 1                # one Δ̂ evaluation can never converge
        tick(e, 0, 100.0, KN15, speed=KN15, depth=120.0, pitch=0.0)
        assert e.status["converged"] == EpsChannel.ALL & ~bit, ch
        assert int(e.s[ch]["upper"]["status"]) == MAX_ITERATIONS


def test_iterations_is_the_largest_count_of_this_ticks_solves(linear):
    e = linear()
    for k in range(7):
        tick(e, k, 100.0, KN15, speed=KN15, depth=120.0, pitch=0.0)
        slot = k + 1                              # the EPS's tick count after measure
        due = [c for i, c in enumerate(("depth", "pitch", "speed")) if slot <= 1 or slot % 3 == i]
        counts = [int(e.s[c]["upper"]["iterations"]) for c in due]
        counts += [int(e.s[c]["lower"]["iterations"]) for c in due if c != "speed"]
        assert e.status["iterations"] == max(counts), k


def test_speed_channel_converged_when_its_lower_limit_needs_no_solve(linear):
    """At 100 m the table's lower speed limit is 0: no lower solve, and the channel's bit is
    set by its upper solve alone (the lower solver has never run)."""
    e = linear()
    tick(e, 0, 100.0, KN15, speed=KN15, depth=120.0, pitch=0.0)
    assert int(e.s["speed"]["lower"]["iterations"]) == 0
    assert e.status["converged"] & EpsChannel.SPEED


def test_speed_limits_at_depth():
    e = Eps("suboff70", DT, soe_path=SOE)
    s, p = e.s, e.p
    m = p["depth_margin_m"]
    kn = np.array(TABLE["speed_kn"], float) * KNOT_MPS
    # at 289 m less the depth margin only the 8 and 10 kn rows are safe: the run between them,
    # less the speed margin at both ends (the rows beyond are not safe)
    lo, hi = E.speed_limits(s, p, 289.0 - m)
    assert lo == pytest.approx(kn[3] + p["speed_margin_mps"])
    assert hi == pytest.approx(kn[4] - p["speed_margin_mps"])
    # shallow: every row; the ends mean 0 and the speed range
    assert E.speed_limits(s, p, 50.0) == (0.0, p["speed_order_max_mps"])
    # nowhere safe: the speed of the deepest boundary (first of the 290 m rows), both ends
    assert E.speed_limits(s, p, 400.0) == (kn[3], kn[3])


def test_where_the_speed_corrections_cross_the_upper_one_holds(linear):
    """The dynamic-trim corrections narrow the speed band from both ends (the upper limit only
    down, the lower only up); where they cross, the band is too narrow for the loop's
    transients, and the upper one holds, down to the table's lower limit: with the lower one in
    force at a one-row band the order went to 14.1 kn against a 14.0 kn limit, and the boat
    past the deep boundary (seed 43 run 9603). At 289 m less the margin the band is 8-10 kn
    less the speed margin. The status names the limits the limiter holds."""
    z = 289.0 - linear().p["depth_margin_m"]
    for up in (0.0, -1.0):
        e = linear()
        lo, hi = E.speed_limits(e.s, e.p, z)
        for k in range(200):
            e.s["speed_down_mps"] = 2.0 * (hi - lo)        # the lower limit past the upper
            e.s["speed_up_mps"] = up * (hi - lo) * 1.5     # and the upper below the lower
            cmd, _, _ = tick(e, k, z, 0.5 * (lo + hi), speed=hi + 1.0, depth=z, pitch=0.0)
        assert e.s["speed_lo_mps"] > e.s["speed_hi_mps"]
        assert cmd == pytest.approx(max(float(e.s["speed_hi_mps"]), lo))
        assert cmd == pytest.approx(hi if up == 0.0 else lo)
        # the status shows the limits the limiter holds, not the crossed corrections
        assert e.status["speed_hi_mps"] == e.status["speed_lo_mps"] == pytest.approx(cmd)


def test_off_its_row_the_boat_is_sent_to_the_faster_safe_row_above_the_reversal_speed():
    e = Eps("suboff70", DT, soe_path=SOE)
    s, p = e.s, e.p
    kn = np.array(TABLE["speed_kn"], float) * KNOT_MPS        # 2, 4, ..., 20 kn
    z_min = p["soe_z_min_m"]
    z_min[: p["n_soe"]] = 15.0
    z = 40.0
    unsafe = z - p["depth_shallow_margin_m"] + p["speed_row_slack_m"] + 1.0
    assert kn[0] < p["speed_control_min_mps"] < kn[2]
    # at 8 kn, its row not safe at 40 m: 6 and 10 kn are as near, the faster is taken
    z_min[3] = unsafe
    s["boundary_speed_mps"] = kn[3]
    assert E.speed_limits(s, p, z)[0] == pytest.approx(kn[4] + p["speed_margin_mps"])
    # at 4 kn, its row and the 6 kn row not safe: 2 kn is nearer than 8 kn but below the
    # planes' reversal speed, so 8 kn
    z_min[3] = 15.0
    z_min[1] = z_min[2] = unsafe
    s["boundary_speed_mps"] = kn[1]
    assert E.speed_limits(s, p, z)[0] == pytest.approx(kn[3] + p["speed_margin_mps"])
    # only the slow row safe: it is taken
    z_min[3:p["n_soe"]] = unsafe
    assert E.speed_limits(s, p, z) == (0.0, pytest.approx(kn[0] - p["speed_margin_mps"]))


def test_the_depth_loops_overshoot_of_a_depth_limit_does_not_cut_the_speed():
    e = Eps("suboff70", DT, soe_path=SOE)
    s, p = e.s, e.p
    kn = np.array(TABLE["speed_kn"], float) * KNOT_MPS
    s["boundary_speed_mps"] = 15 * KNOT_MPS
    limit_16 = TABLE["z_max_m"][7] - p["depth_margin_m"]      # the 16 kn row's depth limit
    hi_at_limit = E.speed_limits(s, p, limit_16)[1]
    assert E.speed_limits(s, p, limit_16 + 0.9 * p["speed_row_slack_m"])[1] == hi_at_limit
    assert E.speed_limits(s, p, limit_16 + 1.1 * p["speed_row_slack_m"])[1] == pytest.approx(
        kn[6] - p["speed_margin_mps"])


def test_a_boat_faster_than_its_depth_allows_is_read_at_the_speed_it_is_brought_back_to():
    """At 250 m the synthetic table's rows up to 14 kn are safe (upper limit 13.5 kn): a boat at
    14.6 kn is read at 13.5 kn (the 12-14 kn rows, 260 m), not at its own 14-16 kn rows (240 m);
    at 16.5 kn it is read only ``speed_pull_back_mps`` slower (still the 14-16 kn rows)."""
    for u_kn, z_max_m in ((14.6, 260.0), (16.5, 240.0)):
        e = Eps("suboff70", DT, soe_path=SOE)
        u = u_kn * KNOT_MPS
        assert (u - e.p["speed_pull_back_mps"]) / KNOT_MPS > 13.0
        e.measure(0.0, 250.0, 0.0, 0.0, 0.0, u, DT)
        assert e.status["z_max_m"] == z_max_m, u_kn


@pytest.mark.parametrize("zd,order_m,hi_kn", [(0.0, 250.0, 18.0), (1.0, 250.0, 16.0),
                                             (1.0, 205.0, 18.0), (-1.0, 250.0, 18.0)])
def test_the_speed_limits_hold_at_the_depth_the_boat_dives_to(linear, zd, order_m, hi_kn):
    """At 200 m the synthetic table's rows up to 18 kn are safe. Diving at 1 m/s toward 250 m,
    the boat will be at 220 m within the 20 s lead, where the 18 kn row is not: the upper speed
    limit is the 16 kn row's, so the speed is off before the boat is there — no deeper than the
    depth order, and not for a boat that holds or climbs. Told only on arrival, a boat diving
    from 35 m at 14.1 kn passed the 15 kn row's 42 m before the speed came off (seed 46 run
    7575)."""
    e = linear()
    for k in range(400):
        tick(e, k, 200.0, KN15, speed=10.0, depth=order_m, pitch=0.0, zd=zd)
    assert e.s["speed_hi_mps"] == pytest.approx(hi_kn * KNOT_MPS - e.p["speed_margin_mps"])


def test_the_speed_limits_at_the_present_depth_hold_while_diving(linear):
    """Diving from 33 m toward 45 m, where every row is safe, the limits at 33 m still hold:
    there the 18 and 20 kn rows' shallow boundaries (30 m, here) leave the boat too shallow,
    so the upper limit is the 16 kn row's, not the speed range (read at the depth ahead alone,
    the present depth's rows were lost: review of 5076fb4)."""
    e = linear()
    e.p["soe_z_min_m"][8:10] = 30.0
    for k in range(400):
        tick(e, k, 33.0, KN15, speed=10.0, depth=45.0, pitch=0.0, zd=1.0)
    assert e.s["depth_ahead_m"] == pytest.approx(45.0)
    assert e.s["speed_hi_mps"] == pytest.approx(16 * KNOT_MPS - e.p["speed_margin_mps"])


@pytest.mark.parametrize("c0", [1.0, -1.0])
def test_a_depth_limit_command_stays_near_its_limit_whatever_the_solve_says(linear, c0):
    """A trim shift c₀/a₀ far beyond the depth range (as a low-speed model error gives) drives
    the solves to the ends of the order range (0 m or 450 m); the commands are held within
    ``depth_cmd_beyond_limit_m`` beyond and ``depth_cmd_inside_limit_m`` inside their limits."""
    e = linear()
    s, p = e.s, e.p
    for k in range(4):                       # tick 4 is the depth channel's round-robin slot
        e.measure(k * DT, 100.0, 0.0, 0.0, 0.0, KN15, DT)
        s["depth"]["c0"] = c0
        e.limit_depth(120.0, 100.0, KN15, DT)
    z_lo, z_hi = s["z_min_m"] + p["depth_shallow_margin_m"], s["z_max_m"] - p["depth_margin_m"]
    assert int(s["depth"]["upper"]["status"]) == 1          # saturated at an end of the range
    inside, beyond = p["depth_cmd_inside_limit_m"], p["depth_cmd_beyond_limit_m"]
    assert z_hi - inside <= e.status["depth_hi_m"] <= z_hi + beyond
    assert z_lo - beyond <= e.status["depth_lo_m"] <= z_lo + inside
    assert e.status["depth_hi_m"] in (pytest.approx(z_hi - inside), pytest.approx(z_hi + beyond))


def test_pitch_order_guard_fades_near_the_depth_limits():
    e = Eps("suboff70", DT, soe_path=SOE)
    tick(e, 0, 100.0, KN15, speed=KN15, depth=100.0, pitch=0.0)
    p = e.p
    z_hi = z_max(KN15) - p["depth_margin_m"]
    z_lo = 15.0 + p["depth_shallow_margin_m"]
    band, pmax = p["pitch_order_depth_band_m"], p["pitch_max_rad"]
    g = e.guard_pitch_order
    assert g(-0.2, 100.0) == -0.2 and g(0.2, 100.0) == 0.2         # far from both limits
    assert g(-0.3, z_hi - band / 2) == pytest.approx(-pmax / 2)    # half-way into the band
    assert g(-0.3, z_hi) == pytest.approx(0.0) and g(0.1, z_hi) == 0.1
    assert g(0.0, z_hi + band / 4) == pytest.approx(pmax / 4)     # beyond: bow up
    assert g(0.3, z_lo + band / 4) == pytest.approx(pmax / 4)     # shallow side: bow up fades
    assert g(math.nan, 100.0) == 0.0                               # no order: the middle
    # with the override engaged the guard holds the hard limits
    e.override_request(EpsOverride.ENGAGE, 10.0, True)
    e.override_request(EpsOverride.ENGAGE, 12.0, True)
    e.override_tick(12.0)
    assert g(-0.3, z_hi) == -0.3
    assert g(-0.3, p["hard_depth_max_m"]) == pytest.approx(0.0)


def test_the_rudder_shrinks_near_the_deep_limit():
    """A hard turn bleeds speed and the deep boundary rises with it: within turn_guard_band_m
    of the deep limit the rudder's travel shrinks linearly to turn_guard_rudder_rad."""
    e = Eps("suboff70", DT, soe_path=SOE)
    tick(e, 0, 100.0, KN15, speed=KN15, depth=100.0, pitch=0.0)
    p = e.p
    z_hi = z_max(KN15) - p["depth_margin_m"]
    band, small, full = p["turn_guard_band_m"], p["turn_guard_rudder_rad"], math.radians(25.0)
    g = e.guard_rudder
    assert g(-full, full, z_hi - band - 1.0) == -full                # far from the limit
    assert g(full, full, z_hi) == pytest.approx(small)               # at the limit
    assert g(-full, full, z_hi + 20.0) == pytest.approx(-small)      # beyond it
    assert g(full, full, z_hi - band / 2) == pytest.approx(0.5 * (small + full))
    assert g(0.05, full, z_hi) == 0.05                               # small rudder untouched
    assert math.isnan(g(math.nan, full, z_hi)) and g(full, full, math.nan) == full
    e.override_request(EpsOverride.ENGAGE, 10.0, True)               # override: hard limits
    e.override_request(EpsOverride.ENGAGE, 12.0, True)
    e.override_tick(12.0)
    assert g(full, full, z_hi) == full
    assert g(full, full, p["hard_depth_max_m"]) == pytest.approx(small)


def test_round_robin_solves_one_channel_a_tick(linear):
    e = linear()
    tick(e, 0, 100.0, KN15, speed=KN15, depth=120.0, pitch=0.0)
    for k in range(1, 10):
        before = {c: e.s[c]["upper"].tobytes() for c in CHANNELS}
        # a different depth each tick, so a solve would show in the solver's state
        tick(e, k, 100.0 + k, KN15 + 0.1 * k, speed=KN15, depth=120.0, pitch=0.0)
        changed = [c for c in before if e.s[c]["upper"].tobytes() != before[c]]
        slot = k + 1
        assert changed == [("depth", "pitch", "speed")[slot % 3]], k


def test_the_override_holds_the_hard_limits_and_reports_the_soft_ones():
    e = Eps("suboff70", DT, soe_path=SOE)
    p = e.p
    assert e.override_request(EpsOverride.ENGAGE, 0.0, True)[0] == 5     # IN_PROGRESS
    for k in range(1200):      # the depth order ramps at 5 m/s
        now = k * DT
        if k == 40:
            assert e.override_request(EpsOverride.ENGAGE, now, True)[0] == 0   # ACCEPTED
        tick(e, k, 100.0, KN15, speed=12.0, depth=400.0, pitch=0.7)
    st = e.status
    assert st["active_limits"] & EpsLimit.OVERRIDE and e.override_engaged
    assert st["depth_limited_m"] == pytest.approx(p["hard_depth_max_m"])
    # (pitch commands stay inside their ±25° range, inside the ±30° hard limit)
    assert st["pitch_limited_rad"] == pytest.approx(p["pitch_cmd_range_rad"])
    assert st["speed_limited_mps"] == pytest.approx(p["hard_speed_max_mps"])
    assert st["depth_hi_m"] < p["hard_depth_max_m"]                      # soft, reported
    assert e.override_counters()["engagements"] == 1
    e.override_request(EpsOverride.RELEASE, 1200 * DT, True)
    tick(e, 1200, 100.0, KN15, speed=12.0, depth=400.0, pitch=0.7)
    assert not st["active_limits"] & EpsLimit.OVERRIDE
    # the measure kernel expires it too: engage again, then run past its 600 s
    e.override_request(EpsOverride.ENGAGE, 30.0, True)
    e.override_request(EpsOverride.ENGAGE, 32.0, True)
    assert e.override_engaged
    tick(e, 12700, 100.0, KN15, speed=12.0, depth=400.0, pitch=0.7)
    assert not e.override_engaged and e.override_counters()["expiries"] == 1


def test_priming_on_the_first_measurement():
    e = Eps("suboff70", DT, soe_path=SOE)
    e.measure(0.0, 123.0, 0.3, 0.02, 0.001, 6.0, DT)
    s = e.s
    assert s["primed"] and s["tick"] == 1
    assert s["depth_limiter"]["command"] == 123.0 and s["speed_limiter"]["command"] == 6.0
    assert s["pitch_limiter"]["command"] == 0.0
    assert s["depth"]["command"] == 123.0 and s["speed"]["command"] == 6.0
    # the estimates started on the measurement, then advanced one tick
    assert abs(s["depth"]["y_hat"] - 123.0) < 0.1 and abs(s["pitch"]["y_hat"] - 0.02) < 0.01
    # a later reset starts over from the new measurement, keeping the counters
    tick(e, 1, 123.0, 6.0, speed=6.0, depth=500.0, pitch=0.0)
    n = int(e.status["interventions"])
    assert n >= 1
    e.reset(80.0, 0.0, 0.0, 0.0, 4.0)
    assert s["depth_limiter"]["command"] == 80.0 and s["tick"] == 0
    assert s["depth_limiter"]["interventions"] + s["speed_limiter"]["interventions"] + \
        s["pitch_limiter"]["interventions"] == n


def test_bad_inputs_never_raise_and_keep_the_commands_finite():
    e = Eps("suboff70", DT, soe_path=SOE)
    rng = np.random.default_rng(5)
    bad = (math.nan, math.inf, -math.inf)
    for k in range(600):
        v = [100.0 + 0.1 * k, 0.1, 0.01, 0.0, KN15, 9.0, 200.0, 0.1, DT]
        for i in range(len(v)):
            if rng.uniform() < 0.1:
                v[i] = bad[rng.integers(3)] if i != 8 else rng.choice([0.0, -1.0, math.nan])
        z, zd, th, q, u, so, do, pc, dt = v
        e.measure(k * DT, z, zd, th, q, u, dt)
        cmds = (e.limit_speed(so, z, u, dt), e.limit_depth(do, z, u, dt),
                e.guard_pitch_order(pc, z), e.limit_pitch(pc, th, u, dt))
        assert all(math.isfinite(c) for c in cmds), (k, v, cmds)
    faults = sum(int(e.s[c]["faults"]) for c in CHANNELS)
    faults += sum(int(e.s[f"{c}_limiter"]["faults"]) for c in CHANNELS)
    assert faults > 100


def test_same_inputs_give_the_same_state_bit_for_bit():
    def run():
        e = Eps("suboff70", DT)
        for k in range(1500):
            z = 150.0 + 60.0 * math.sin(0.002 * k)
            tick(e, k, z, 6.0 + math.sin(0.001 * k), speed=9.0, depth=280.0,
                 pitch=0.3 * math.sin(0.01 * k), th=0.05 * math.sin(0.003 * k))
        return e.state.tobytes()

    assert run() == run()


def test_kernels_allocate_nothing():
    """The tick's kernels on record views: no numba runtime allocation at all."""
    e = Eps("suboff70", DT)
    s, p = e.s, e.p
    calls = (lambda k: E.measure(s, p, k * DT, 150.0, 0.1, 0.01, 0.0, 6.0, DT),
             lambda k: E.limit_speed(s, p, 9.0, 150.0, 6.0, DT),
             lambda k: E.limit_depth(s, p, 400.0, 150.0, 6.0, DT),
             lambda k: E.guard_pitch_order(s, p, -0.2, 150.0, 0.0),
             lambda k: E.limit_pitch(s, p, -0.2, 0.01, 6.0, DT),
             lambda k: E.override_tick(s, p, k * DT))
    for k in range(3):
        for c in calls:
            c(k)
    enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        for k in range(3, 303):
            for c in calls:
                c(k)
        after = rtsys.get_allocation_stats()
    finally:
        if not enabled:
            _nrt_python.memsys_disable_stats()
    assert after.alloc == before.alloc and after.free == before.free


# ---------------------------------------------------------------- loading


def _config(tmp_path: Path, edit) -> Path:
    import tomllib

    import tomli_w

    doc = tomllib.loads((eps_data.DATA_DIR / "eps_suboff70.toml").read_text())
    edit(doc)
    path = tmp_path / "eps_test.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


@pytest.mark.parametrize("edit,match", [
    (lambda d: d["limits"].pop("depth_margin_m"), r"limits\.: .*missing keys \['depth_margin_m'\]"),
    (lambda d: d["depth"]["limiter"].update(extra=1.0), r"unknown keys \['extra'\]"),
    (lambda d: d["pitch"].update(gain_y=-1.0), r"pitch\.gain_y = -1 .*outside"),
    (lambda d: d["solver"].update(max_iterations=2.5), r"solver\.max_iterations"),
    (lambda d: d.update(nn_prior="yes"), r"nn_prior"),
    (lambda d: d["speed"].update(input_scale=[1.0, 2.0]), r"speed\.input_scale"),
    (lambda d: d.pop("override"), r"missing keys \['override'\]"),
    (lambda d: d["override"].update(confirm_min_s=50.0), r"confirm_min_s < confirm_window_s"),
    (lambda d: d["limits"].update(pitch_margin_rad=0.5), r"pitch_margin_rad < pitch_max_rad"),
    (lambda d: d["online_network"].update(hidden=99), r"online_network\.hidden"),
])
def test_a_malformed_configuration_is_refused_naming_file_and_key(tmp_path, edit, match):
    path = _config(tmp_path, edit)
    p = E.PARAMS.new()
    with pytest.raises(ParameterError, match=match) as err:
        load_params(p, config_path=path)
    assert "eps_test.toml" in str(err.value) or "override" in match


def test_missing_or_malformed_files_are_refused(tmp_path):
    p = E.PARAMS.new()
    with pytest.raises(ParameterError, match="nowhere.toml"):
        load_params(p, config_path=tmp_path / "nowhere.toml")
    with pytest.raises(ParameterError, match="no_such.json"):
        load_params(p, soe_path=tmp_path / "no_such.json")
    bad = tmp_path / "soe.json"
    bad.write_text(json.dumps({**TABLE, "speed_kn": TABLE["speed_kn"][::-1]}))
    with pytest.raises(ParameterError, match=r"soe\.json: key 'speed_kn': speeds must incr"):
        load_params(p, soe_path=bad)
    rob = TABLE["robust"]
    bad.write_text(json.dumps({**TABLE, "robust": {**rob, "z_max_m": rob["z_max_m"][:-1]}}))
    with pytest.raises(ParameterError, match=r"soe\.json: key 'robust.z_max_m'"):
        load_params(p, soe_path=bad)
    with pytest.raises(ParameterError, match="eps_model_nosuch.json"):
        load_params(p, "nosuch", config_path=eps_data.DATA_DIR / "eps_suboff70.toml")
    with pytest.raises(ParameterError, match="dt"):
        load_params(p, dt=0.0)


def test_a_tampered_prior_is_refused(tmp_path, monkeypatch):
    data = tmp_path / "data"
    shutil.copytree(eps_data.DATA_DIR, data)
    f = data / "nn_suboff70_pitch.json"
    doc = json.loads(f.read_text())
    doc["arrays"]["Vq"]["data"][0] += 1
    f.write_text(json.dumps(doc))
    monkeypatch.setattr(eps_data, "DATA_DIR", data)
    with pytest.raises(WeightsFileError, match="nn_suboff70_pitch.json: checksum"):
        load_params(E.PARAMS.new())
    load_params(E.PARAMS.new(), prior=False)         # without the priors it loads
    (data / "nn_suboff70_pitch.json").write_text(
        (eps_data.DATA_DIR / "nn_suboff70_pitch_float.json").read_text())
    with pytest.raises(WeightsFileError, match="must be a quantised network"):
        load_params(E.PARAMS.new())


def test_the_shipped_files_load():
    p = E.PARAMS.new()[0]
    load_params(p)
    assert p["n_soe"] == 19 and p["depth"]["n_rows"] == 5
    assert p["depth"]["model"]["has_prior"] and p["depth"]["model"]["has_online"]
    assert p["depth"]["delta_limit"] == pytest.approx(0.055)
    assert p["speed"]["relative_degree"] == 1 and p["pitch"]["relative_degree"] == 2
    assert list(p["depth"]["model"]["online"]["input_offset"]) == [150.0, 0.0, 150.0, 5.0]
    assert p["soe_speed_mps"][0] == 2.0 * KNOT_MPS
    shipped = SOE_DIR / "suboff70.json"
    assert p["soe_table_id"] == table_id(shipped) and p["soe_boundary"] == SoeBoundary.ROBUST
    assert p["soe_samples"] == json.loads(shipped.read_text())["provenance"]["samples"] > 0


def test_the_boundary_is_read_ahead_at_the_present_acceleration() -> None:
    """Slowing at 0.05 m/s² from 12.6 kn (a turn's drag): within a few filter time constants the
    deep boundary in force is the table's at the speed 20 s ahead, not at the present one —
    the SOE's deep boundary falls ~6 m per knot there; at a steady speed they are the same."""
    p, s = E.PARAMS.new(), E.STATE.new()
    load_params(p, "suboff70", 0.05)
    p, s = p[0], s[0]
    u0, a = 12.6 * KNOT_MPS, -0.05
    for k in range(800):                                  # 40 s of deceleration
        u = u0 + a * k * 0.05
        E.measure(s, p, k * 0.05, 200.0, 0.0, 0.0, 0.0, u, 0.05)
    assert s["accel_mps2"] == pytest.approx(a, rel=0.2)
    ahead, _ = E.boundary(p, u + s["accel_mps2"] * p["boundary_lead_s"])
    now, _ = E.boundary(p, u)
    assert s["z_max_m"] == ahead and ahead < now - 3.0
    for k in range(800, 2000):                            # then steady
        E.measure(s, p, k * 0.05, 200.0, 0.0, 0.0, 0.0, u, 0.05)
    assert s["z_max_m"] == E.boundary(p, u)[0] and abs(s["accel_mps2"]) < 1e-3
