"""The EPS keeps the boat inside the SOE without over-restricting it (in-process, vs the plant);
the override releases the soft limits but not the hard ones.

These fly the whole firmware (``Firmware(..., eps=Eps(...))``, the EPS front end forwarding to
the kernels; ``fw.eps.status`` by EPS_STATUS name). The SOE here is a fixed synthetic table
shaped like the suboff70 one (deep boundary rising at high speed for the jam and at low speed
for flooding), so these tests check the protection mechanism independently of the shipped
table.
"""

from __future__ import annotations

import json
import math
import tracemalloc
from pathlib import Path

import harness
import numpy as np
import pytest
from eps_blocks import Eps

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.signals import EpsLimit, EpsOverride
from subeps.sim.trim import KNOT, trim_level
from subeps.sim.vehicle import load_vehicle

SOE = Path(__file__).with_name("data") / "soe_synthetic.json"
TABLE = json.loads(SOE.read_text())


def z_max(speed_mps):
    return np.interp(speed_mps / KNOT, TABLE["speed_kn"], TABLE["z_max_m"])


@pytest.fixture(scope="module")
def v():
    return load_vehicle("suboff70")


def fly(v, kn, order, eps_on, duration=400.0, z0=100.0, events=()):
    t = trim_level(v, kn, z0)
    eps = Eps("suboff70", 0.05, soe_path=SOE) if eps_on else None
    fw = Firmware("suboff70", 20, eps=eps)
    evs = [(5.0, lambda fw, u: fw.set_orders(**order))] if order else []
    x, h = harness.run(v, fw, t.x, t.u, duration, evs + list(events))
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
    st = fw.eps.status
    assert st["depth_requested_m"] == 290.0
    assert st["depth_limited_m"] < 290.0
    assert st["depth_limited_m"] == pytest.approx(st["depth_hi_m"], abs=0.5)
    assert st["active_limits"] & EpsLimit.DEPTH_HI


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
    lim = math.degrees(Eps("suboff70", 0.05, soe_path=SOE).p["pitch_max_rad"])
    _, _, h_off = fly(v, 10, {"pitch_deg": -30.0}, eps_on=False, duration=60.0, z0=150.0)
    fw, _, h_on = fly(v, 10, {"pitch_deg": -30.0}, eps_on=True, duration=60.0, z0=150.0)
    assert np.degrees(np.abs(h_off[:, 11])).max() > lim + 3.0
    assert np.degrees(np.abs(h_on[:, 11])).max() < lim + 1.0


def test_a_pitch_order_cannot_take_the_boat_out_of_the_soe(v):
    """A pitch order replaces the depth loop; -12° held at 15 kn from 150 m: without the EPS the
    boat dives through the deep boundary, with it the order fades out before the limit."""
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


def _engage(t):
    def ev(fw, u):
        fw.request_override(EpsOverride.ENGAGE, t, True)
    return ev


def _fly_recording(v, events, duration):
    tr = trim_level(v, 15.0, 100.0)
    fw = Firmware("suboff70", 20, eps=Eps("suboff70", 0.05, soe_path=SOE))
    status = []

    def rec(t):
        return lambda fw, u: status.append((t, fw.eps.status.copy()))
    evs = list(events) + [(t, rec(t)) for t in np.arange(1.0, duration, 1.0)]
    _, h = harness.run(v, fw, tr.x, tr.u, duration, evs)
    return fw, h, dict(status)


def test_override_releases_the_soft_limits_but_not_the_hard_ones(v):
    """15 kn, ordered to 400 m: with the EPS the boat stays inside the SOE; with the override
    engaged (arm at 5 s, confirm at 7 s) it leaves the SOE (the operator's choice), but the
    depth order is held at the hard limit (290 m: test depth 300 m less the loop's overshoot),
    and after RELEASE at 200 s the EPS brings the order back to its soft limit."""
    order = [(4.0, lambda fw, u: fw.set_orders(depth_m=400.0))]
    fw0, h0, _ = _fly_recording(v, order, 180.0)
    assert soe_exceedance(h0) < 0.0
    release = (200.0, lambda fw, u: fw.request_override(EpsOverride.RELEASE, 200.0, True))
    fw, h, st = _fly_recording(v, order + [(5.0, _engage(5.0)), (7.0, _engage(7.0)), release],
                               320.0)
    assert not st[6.0]["active_limits"] & EpsLimit.OVERRIDE        # armed only
    assert st[8.0]["active_limits"] & EpsLimit.OVERRIDE
    assert st[150.0]["depth_limited_m"] == pytest.approx(290.0)    # the hard limit
    assert st[150.0]["depth_hi_m"] < 290.0                          # the soft one, still reported
    during = h[h[:, 0] < 200.0]
    assert soe_exceedance(during) > 5.0
    assert during[:, 9].max() < 300.0                              # never below test depth
    assert not st[260.0]["active_limits"] & EpsLimit.OVERRIDE
    assert st[260.0]["depth_limited_m"] == pytest.approx(st[260.0]["depth_hi_m"], abs=1.0)
    c = fw.eps.override_counters()
    assert c["engagements"] == 1 and c["releases"] == 1 and c["state"] == "off"


def test_a_pitch_order_under_the_override_still_respects_the_test_depth(v):
    """Override engaged, then a -20° pitch order at 15 kn from 100 m: the boat leaves the SOE
    (the operator's choice) but the pitch guard holds it above the test depth (300 m)."""
    events = [(4.0, _engage(4.0)), (6.0, _engage(6.0)),
              (7.0, lambda fw, u: fw.set_orders(pitch_deg=-20.0))]
    fw, h, _ = _fly_recording(v, events, 300.0)
    assert fw.eps.override_engaged and (h[:, 25] == 0).all()
    assert soe_exceedance(h) > 5.0
    assert 250.0 < h[:, 9].max() < 300.0
