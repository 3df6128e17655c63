"""The operator's EPS override procedure: arm + confirm on the signed link, timed, released,
and what it does to the limits (soft limits released, hard limits kept) against the plant."""

from __future__ import annotations

import math

import harness
import numpy as np
import pytest
from test_eps import SOE, soe_exceedance

from subeps.firmware_py.eps import ACTIVE_OVERRIDE, STATUS_FIELDS, Eps
from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.override import (
    ACCEPTED,
    ARMED,
    DENIED,
    ENGAGED,
    IN_PROGRESS,
    OFF,
    REQ_ENGAGE,
    REQ_RELEASE,
    TEMPORARILY_REJECTED,
    OverrideConfig,
    OverrideProcedure,
)
from subeps.sim.trim import trim_level
from subeps.sim.vehicle import load_vehicle

CFG = OverrideConfig(confirm_min_s=1.0, confirm_window_s=10.0, duration_s=600.0)


def test_one_engage_only_arms_and_a_confirm_in_the_window_engages():
    p = OverrideProcedure(CFG)
    assert p.request(REQ_ENGAGE, 100.0, True)[0] == IN_PROGRESS and p.state == ARMED
    assert p.request(REQ_ENGAGE, 100.5, True)[0] == TEMPORARILY_REJECTED and p.state == ARMED
    result, text = p.request(REQ_ENGAGE, 103.0, True)
    assert result == ACCEPTED and p.state == ENGAGED and "ENGAGED" in text
    assert p.until == 703.0 and p.engagements == 1


def test_unauthenticated_requests_are_denied_and_counted():
    p = OverrideProcedure(CFG)
    for t in (0.0, 2.0, 4.0):
        result, text = p.request(REQ_ENGAGE, t, False)
        assert result == DENIED and "signed" in text
    assert p.state == OFF and p.denied == 3 and p.engagements == 0
    assert p.request(99, 5.0, True)[0] == DENIED and p.denied == 4      # unknown request


def test_arm_lapses_override_expires_and_release_restores():
    p = OverrideProcedure(CFG)
    p.request(REQ_ENGAGE, 0.0, True)
    p.tick(10.5)                                   # no confirm within 10 s
    assert p.state == OFF and p.lapsed == 1
    assert p.request(REQ_ENGAGE, 11.0, True)[0] == IN_PROGRESS    # a late confirm arms afresh
    p.request(REQ_ENGAGE, 13.0, True)
    assert p.state == ENGAGED
    p.request(REQ_ENGAGE, 300.0, True)             # renewal moves the expiry
    assert p.renewals == 1 and p.until == 900.0
    p.tick(899.9)
    assert p.state == ENGAGED
    p.tick(900.0)
    assert p.state == OFF and p.expiries == 1
    p.request(REQ_ENGAGE, 901.0, True)
    p.request(REQ_ENGAGE, 903.0, True)
    assert p.request(REQ_RELEASE, 904.0, True)[0] == ACCEPTED
    assert p.state == OFF and p.releases == 1
    p.tick(math.nan)                               # a bad clock never engages anything
    assert p.state == OFF


@pytest.fixture(scope="module")
def v():
    return load_vehicle("suboff70")


def _fly(v, events, duration):
    tr = trim_level(v, 15.0, 100.0)
    fw = Firmware("suboff70", 20, eps=Eps("suboff70", 0.05, soe_path=SOE))
    status = []

    def rec(t):
        return lambda fw, u: status.append((t, fw.eps.status.copy()))
    evs = list(events) + [(t, rec(t)) for t in np.arange(1.0, duration, 1.0)]
    _, h = harness.run(v, fw, tr.x, tr.u, duration, evs)
    return fw, h, status


def _engage(t):
    def ev(fw, u):
        fw.request_override(REQ_ENGAGE, t, True)
    return ev


def test_override_releases_the_soft_limits_but_not_the_hard_ones(v):
    """15 kn, ordered to 400 m: with the EPS the boat stays inside the SOE; with the override
    engaged (arm at 5 s, confirm at 7 s) it leaves the SOE (the operator's choice), but the
    depth order is held at the hard limit (290 m: test depth 300 m less the loop's overshoot),
    and after RELEASE at 200 s the
    EPS brings the order back to its soft limit."""
    order = [(4.0, lambda fw, u: fw.set_orders(depth_m=400.0))]
    fw0, h0, _ = _fly(v, order, 180.0)
    assert soe_exceedance(h0) < 0.0
    release = (200.0, lambda fw, u: fw.request_override(REQ_RELEASE, 200.0, True))
    fw, h, status = _fly(v, order + [(5.0, _engage(5.0)), (7.0, _engage(7.0)), release], 320.0)
    st = {t: dict(zip(STATUS_FIELDS, s.tolist(), strict=True)) for t, s in status}
    assert int(st[6.0]["active_bits"]) & ACTIVE_OVERRIDE == 0     # armed only
    assert int(st[8.0]["active_bits"]) & ACTIVE_OVERRIDE
    assert st[150.0]["depth_cmd_m"] == pytest.approx(290.0)      # the hard limit
    assert st[150.0]["depth_hi_m"] < 290.0                        # the soft one, still reported
    during = h[h[:, 0] < 200.0]
    assert soe_exceedance(during) > 5.0
    assert during[:, 9].max() < 300.0                              # never below test depth
    assert not int(st[260.0]["active_bits"]) & ACTIVE_OVERRIDE
    assert st[260.0]["depth_cmd_m"] == pytest.approx(st[260.0]["depth_hi_m"], abs=1.0)
    c = fw.counters()["eps_override"]
    assert c["engagements"] == 1 and c["releases"] == 1 and c["state"] == "off"


def test_a_pitch_order_under_the_override_still_respects_the_test_depth(v):
    """Override engaged, then a -20° pitch order at 15 kn from 100 m: the boat leaves the SOE
    (the operator's choice) but the pitch guard holds it above the test depth (300 m)."""
    events = [(4.0, _engage(4.0)), (6.0, _engage(6.0)),
              (7.0, lambda fw, u: fw.set_orders(pitch_deg=-20.0))]
    fw, h, _ = _fly(v, events, 300.0)
    assert fw.eps.override.engaged and (h[:, 25] == 0).all()
    assert soe_exceedance(h) > 5.0
    assert 250.0 < h[:, 9].max() < 300.0
