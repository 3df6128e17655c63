"""The EPS keeps the boat inside the SOE without over-restricting it (in-process, vs the plant).

The SOE here is a fixed synthetic table shaped like the suboff70 one (deep boundary rising at
high speed for the jam and at low speed for flooding), so these tests check the protection
mechanism independently of the shipped table.
"""

from __future__ import annotations

import json
import math
import tracemalloc
from pathlib import Path

import harness
import numpy as np
import pytest

from subeps.firmware_py.eps import ACTIVE_DEPTH_HI, STATUS_FIELDS, Eps
from subeps.firmware_py.firmware import Firmware
from subeps.sim.trim import KNOT, trim_level
from subeps.sim.vehicle import load_vehicle

SOE = Path(__file__).with_name("data") / "soe_synthetic.json"
TABLE = json.loads(SOE.read_text())


def z_max(speed_mps):
    return np.interp(speed_mps / KNOT, TABLE["speed_kn"], TABLE["z_max_m"])


@pytest.fixture(scope="module")
def v():
    return load_vehicle("suboff70")


def fly(v, kn, order, eps_on, duration=400.0, z0=100.0):
    t = trim_level(v, kn, z0)
    eps = Eps("suboff70", 0.05, soe_path=SOE) if eps_on else None
    fw = Firmware("suboff70", 20, eps=eps)
    x, h = harness.run(v, fw, t.x, t.u, duration, [(5.0, lambda fw, u: fw.set_orders(**order))])
    return fw, x, h


def soe_exceedance(h):
    """Largest depth below the deep boundary at the speed of the moment (m; > 0 = outside)."""
    z, u = h[:, 9], h[:, 1]
    return float(np.max(z - z_max(u)))


def test_depth_order_beyond_the_boundary_is_limited(v):
    _, _, h_off = fly(v, 15, {"depth_m": 290.0}, eps_on=False)
    fw, _, h_on = fly(v, 15, {"depth_m": 290.0}, eps_on=True)
    assert soe_exceedance(h_off) > 20.0            # without the EPS the boat leaves the SOE
    assert soe_exceedance(h_on) < 0.0              # with it the boat stays inside
    assert fw.eps.interventions() >= 1
    assert fw.internal_errors == 0
    # the status says what was asked and what was let through: the order held at the limit
    # command, whose predicted trim is the deep limit (the speed limit has slowed the boat, so
    # that limit is deeper than at 15 kn)
    st = dict(zip(STATUS_FIELDS, fw.eps.status.tolist(), strict=True))
    assert st["depth_order_m"] == 290.0
    assert st["depth_cmd_m"] < 290.0
    assert st["depth_cmd_m"] == pytest.approx(st["depth_hi_m"], abs=0.5)
    assert int(st["active_bits"]) & ACTIVE_DEPTH_HI


def test_depth_order_inside_the_envelope_is_reached(v):
    """Not over-restricted: an order 20 m inside the boundary is reached and held (mean of the
    last 200 s within 2 m, every sample within 5 m: the speed limit's interplay leaves a slow
    ±3 m depth oscillation)."""
    kn = 15
    order = float(z_max(kn * KNOT)) - 20.0
    fw, x, h = fly(v, kn, {"depth_m": order}, eps_on=True, duration=700.0)
    tail = h[-4000:, 9]
    assert abs(tail.mean() - order) < 2.0
    assert np.max(np.abs(tail - order)) < 5.0
    assert soe_exceedance(h) < 0.0


def test_pitch_order_beyond_the_pitch_limit_is_limited(v):
    lim = math.degrees(Eps("suboff70", 0.05, soe_path=SOE).cfg["pitch_max_rad"])
    _, _, h_off = fly(v, 10, {"pitch_deg": -30.0}, eps_on=False, duration=60.0, z0=150.0)
    fw, _, h_on = fly(v, 10, {"pitch_deg": -30.0}, eps_on=True, duration=60.0, z0=150.0)
    assert np.degrees(np.abs(h_off[:, 11])).max() > lim + 3.0
    assert np.degrees(np.abs(h_on[:, 11])).max() < lim + 1.0


def test_a_pitch_order_cannot_take_the_boat_out_of_the_soe(v):
    """A pitch order replaces the depth loop; -12° held at 15 kn from 150 m: without the EPS the
    boat dives through the deep boundary, with it the order fades out before the limit. (The
    dive is not flooding: the sinking backstop once read the depth loop's unused full bow-up
    command under a pitch order as heaviness.)"""
    _, _, h_off = fly(v, 15, {"pitch_deg": -12.0}, eps_on=False, duration=200.0, z0=150.0)
    fw, _, h_on = fly(v, 15, {"pitch_deg": -12.0}, eps_on=True, duration=200.0, z0=150.0)
    assert soe_exceedance(h_off) > 20.0
    assert soe_exceedance(h_on) < 0.0
    assert h_on[:, 9].max() > 150.0 + 50.0             # it did dive on the order
    assert (h_off[:, 25] == 0).all() and (h_on[:, 25] == 0).all()   # and it is not flooding


def test_speed_order_beyond_the_speed_limit_at_depth(v):
    """At 270 m (with the 15 m margin) the table allows about 6-10 kn, the EPS 1 kn less at the
    top (speed_margin_mps): a 20 kn order is held near 9 kn."""
    _, _, h_off = fly(v, 10, {"speed_kn": 20.0, "depth_m": 270.0}, eps_on=False, z0=270.0)
    fw, x, h_on = fly(v, 10, {"speed_kn": 20.0, "depth_m": 270.0}, eps_on=True, z0=270.0)
    assert soe_exceedance(h_off) > 10.0
    assert soe_exceedance(h_on) < 0.5
    assert x[0] / KNOT > 8.5                        # not slowed below what is safe


def test_tick_allocates_nothing_and_reruns_are_bit_identical(v):
    t = trim_level(v, 12, 150.0)
    runs = []
    for _ in range(2):
        fw = Firmware("suboff70", 20, eps=Eps("suboff70", 0.05, soe_path=SOE))
        _, h = harness.run(v, fw, t.x, t.u, 60.0,
                           [(5.0, lambda fw, u: fw.set_orders(depth_m=200.0))])
        runs.append(h.tobytes())
    assert runs[0] == runs[1]
    # replay recorded sensor frames through a fresh firmware, tracing allocations
    fw = Firmware("suboff70", 20, eps=Eps("suboff70", 0.05, soe_path=SOE))
    fw.set_orders(depth_m=250.0)
    s = np.zeros(10)
    fb = np.zeros(3)
    x = t.x.copy()
    harness.sensor_vector(v, x, s)
    harness.feedback_vector(v, x, fb)
    for k in range(2000):                           # warm-up
        fw.tick(k * 0.05, s, k * 0.05, fb)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for k in range(2000, 12000):
        s[0] = 150.0 + 0.01 * math.sin(k * 0.01)
        fw.tick(k * 0.05, s, k * 0.05, fb)
    growth = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    # one object kept per tick would be ≥ 320 kB over 10,000 ticks; allow interpreter noise
    assert growth < 16 * 1024
    assert fw.internal_errors == 0
