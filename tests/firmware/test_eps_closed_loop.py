"""The EPS keeps the boat inside the SOE without over-restricting it (the whole firmware against
the plant in the one closed-loop runner); the override releases the soft limits but not the hard
ones.

The SOE here is a fixed synthetic table shaped like the suboff70 one (deep boundary rising at
high speed for the jam and at low speed for flooding), given to the firmware with ``soe_path``,
so these tests check the protection mechanism independently of the shipped table. Statuses are
read from the firmware's log (the ``eps_*`` columns: the ICD's EPS_STATUS fields).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from harness import fly

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.signals import KNOT_MPS, EpsLimit, Mode

SOE = Path(__file__).with_name("data") / "soe_synthetic.json"
TABLE = json.loads(SOE.read_text())


def z_max(speed_mps):
    return np.interp(speed_mps / KNOT_MPS, TABLE["speed_kn"], TABLE["z_max_m"])


def firmware(eps: bool = True) -> Firmware:
    return Firmware("suboff70", 20.0, eps=eps, soe_path=SOE if eps else None)


def run(kn, orders, eps_on, duration=400.0, z0=100.0):
    return fly(firmware(eps_on), speed_kn=kn, depth_m=z0, duration_s=duration, eps=eps_on,
               orders=orders)


def soe_exceedance(rec, until_s: float = math.inf):
    """Largest depth below the deep boundary at the speed of the moment (m; > 0 = outside)."""
    tr = rec.truth[rec.truth["t_s"] < until_s]
    return float(np.max(tr["z_m"] - z_max(tr["u_mps"])))


def status_at(rec, t_s: float):
    """The firmware's log row (its EPS status among it) at time t_s."""
    return rec.log[int(np.searchsorted(rec.log["t_s"], t_s - 1e-9))]


def never_flooding(rec) -> bool:
    return bool((rec.log["mode"] == int(Mode.NORMAL)).all())


def test_depth_order_beyond_the_boundary_is_limited():
    off = run(15, [dict(t_s=5.0, depth_m=290.0)], eps_on=False)
    on = run(15, [dict(t_s=5.0, depth_m=290.0)], eps_on=True)
    assert soe_exceedance(off) > 20.0            # without the EPS the boat leaves the SOE
    assert soe_exceedance(on) < 0.0              # with it the boat stays inside
    assert on.log["eps_interventions"][-1] >= 1
    assert on.counters["internal_errors"] == 0
    # the status says what was asked and what was let through: the order held at the limit
    # command, whose predicted trim is the deep limit
    st = on.log[-1]
    assert st["eps_depth_requested_m"] == 290.0
    assert st["eps_depth_limited_m"] < 290.0
    assert st["eps_depth_limited_m"] == pytest.approx(st["eps_depth_hi_m"], abs=0.5)
    assert st["eps_active_limits"] & EpsLimit.DEPTH_HI


def test_depth_order_inside_the_envelope_is_reached():
    """Not over-restricted: an order 20 m inside the boundary (beyond the EPS's depth margin) is
    reached and held (mean of the last 200 s within 2 m, every sample within 5 m)."""
    kn = 15
    order = float(z_max(kn * KNOT_MPS)) - 20.0
    rec = run(kn, [dict(t_s=5.0, depth_m=order)], eps_on=True, duration=700.0)
    tail = rec.truth["z_m"][rec.truth["t_s"] >= 500.0]
    assert abs(tail.mean() - order) < 2.0
    assert np.max(np.abs(tail - order)) < 5.0
    assert soe_exceedance(rec) < 0.0


def test_pitch_order_beyond_the_pitch_limit_is_limited():
    lim = math.degrees(firmware().p["eps"]["pitch_max_rad"])
    off = run(10, [dict(t_s=5.0, pitch_deg=-30.0)], eps_on=False, duration=60.0, z0=150.0)
    on = run(10, [dict(t_s=5.0, pitch_deg=-30.0)], eps_on=True, duration=60.0, z0=150.0)
    assert np.degrees(np.abs(off.truth["theta_rad"])).max() > lim + 3.0
    assert np.degrees(np.abs(on.truth["theta_rad"])).max() < lim + 1.0


def test_a_pitch_order_cannot_take_the_boat_out_of_the_soe():
    """A pitch order replaces the depth loop; -12° held at 15 kn from 150 m: without the EPS the
    boat dives through the deep boundary, with it the order fades out before the limit."""
    off = run(15, [dict(t_s=5.0, pitch_deg=-12.0)], eps_on=False, duration=200.0, z0=150.0)
    on = run(15, [dict(t_s=5.0, pitch_deg=-12.0)], eps_on=True, duration=200.0, z0=150.0)
    assert soe_exceedance(off) > 20.0
    assert soe_exceedance(on) < 0.0
    assert on.truth["z_m"].max() > 150.0 + 50.0             # it did dive on the order
    assert never_flooding(off) and never_flooding(on)       # and nothing was called flooding


def test_speed_order_beyond_the_speed_limit_at_depth():
    """At 270 m the synthetic table allows about 6-10 kn: a 20 kn order is held below the speed
    where the boundary passes 270 m, and not far below it (not slowed below what is safe)."""
    orders = [dict(t_s=5.0, speed_kn=20.0, depth_m=270.0)]
    off = run(10, orders, eps_on=False, z0=270.0)
    on = run(10, orders, eps_on=True, z0=270.0)
    assert soe_exceedance(off) > 10.0
    assert soe_exceedance(on) < 0.5
    assert on.truth["u_mps"][-1] / KNOT_MPS > 8.5


def test_reruns_are_bit_identical():
    a, b = (run(12, [dict(t_s=5.0, depth_m=200.0)], eps_on=True, duration=60.0, z0=150.0)
            for _ in range(2))
    assert a.truth.tobytes() == b.truth.tobytes()
    assert a.log.tobytes() == b.log.tobytes()


def test_override_releases_the_soft_limits_but_not_the_hard_ones():
    """15 kn, ordered to 400 m: with the EPS the boat stays inside the SOE; with the override
    engaged (arm at 5 s, confirm at 7 s) it leaves the SOE (the operator's choice), but the
    depth order is held at the hard limit (290 m: test depth 300 m less the loop's overshoot),
    and after RELEASE at 200 s the EPS brings the order back to its soft limit."""
    order = [dict(t_s=4.0, depth_m=400.0)]
    plain = run(15, order, eps_on=True, duration=180.0)
    assert soe_exceedance(plain) < 0.0
    rec = run(15, order + [dict(t_s=5.0, eps_override="engage"),
                           dict(t_s=7.0, eps_override="engage"),
                           dict(t_s=200.0, eps_override="release")], eps_on=True, duration=320.0)
    assert not status_at(rec, 6.0)["eps_active_limits"] & EpsLimit.OVERRIDE      # armed only
    assert status_at(rec, 8.0)["eps_active_limits"] & EpsLimit.OVERRIDE
    st = status_at(rec, 150.0)
    assert st["eps_depth_limited_m"] == pytest.approx(290.0)       # the hard limit
    assert st["eps_depth_hi_m"] < 290.0                             # the soft one, still reported
    assert soe_exceedance(rec, until_s=200.0) > 5.0
    assert rec.truth["z_m"][rec.truth["t_s"] < 200.0].max() < 300.0   # never below test depth
    st = status_at(rec, 260.0)
    assert not st["eps_active_limits"] & EpsLimit.OVERRIDE
    assert st["eps_depth_limited_m"] == pytest.approx(st["eps_depth_hi_m"], abs=1.0)
    c = rec.counters["eps_override"]
    assert c["engagements"] == 1 and c["releases"] == 1 and c["state"] == "idle"


def test_a_pitch_order_under_the_override_still_respects_the_test_depth():
    """Override engaged, then a -20° pitch order at 15 kn from 100 m: the boat leaves the SOE
    (the operator's choice) but the pitch guard holds it above the test depth (300 m)."""
    rec = run(15, [dict(t_s=4.0, eps_override="engage"), dict(t_s=6.0, eps_override="engage"),
                   dict(t_s=7.0, pitch_deg=-20.0)], eps_on=True, duration=300.0)
    assert status_at(rec, 299.0)["eps_active_limits"] & EpsLimit.OVERRIDE
    assert never_flooding(rec)
    assert soe_exceedance(rec) > 5.0
    assert 250.0 < rec.truth["z_m"].max() < 300.0
