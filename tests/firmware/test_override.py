"""The operator's EPS override procedure: arm + confirm on the signed link, timed, released,
counted; on its record, with the expiry as a kernel and the request in Python."""

from __future__ import annotations

import math

import pytest

from subeps.firmware_py import override
from subeps.firmware_py.override import (
    ACCEPTED,
    DENIED,
    IN_PROGRESS,
    TEMPORARILY_REJECTED,
    counters,
    request,
    tick,
)
from subeps.firmware_py.record import fill
from subeps.firmware_py.signals import OVERRIDE_ARMED, OVERRIDE_ENGAGED, OVERRIDE_IDLE, EpsOverride

ENGAGE, RELEASE = EpsOverride.ENGAGE, EpsOverride.RELEASE


def procedure():
    p, s = override.PARAMS.new()[0], override.STATE.new()[0]
    fill(override.PARAMS, p, dict(confirm_min_s=1.0, confirm_window_s=10.0, duration_s=600.0),
         "test")
    return s, p


def test_one_engage_only_arms_and_a_confirm_in_the_window_engages():
    s, p = procedure()
    assert request(s, p, ENGAGE, 100.0, True)[0] == IN_PROGRESS and s["state"] == OVERRIDE_ARMED
    assert request(s, p, ENGAGE, 100.5, True)[0] == TEMPORARILY_REJECTED
    assert s["state"] == OVERRIDE_ARMED
    result, text = request(s, p, ENGAGE, 103.0, True)
    assert result == ACCEPTED and s["state"] == OVERRIDE_ENGAGED and "ENGAGED" in text
    assert s["until"] == 703.0 and s["engagements"] == 1 and s["requests"] == 3


def test_unauthenticated_requests_are_denied_and_counted():
    s, p = procedure()
    for t in (0.0, 2.0, 4.0):
        result, text = request(s, p, ENGAGE, t, False)
        assert result == DENIED and "signed" in text
    assert s["state"] == OVERRIDE_IDLE and s["denied"] == 3 and s["engagements"] == 0
    assert request(s, p, 99, 5.0, True)[0] == DENIED and s["denied"] == 4      # unknown request
    assert request(s, p, ENGAGE, math.nan, True)[0] == DENIED and s["denied"] == 5
    assert request(s, p, EpsOverride.UNCHANGED, 6.0, True) == (ACCEPTED, "")
    assert s["state"] == OVERRIDE_IDLE and s["requests"] == 6


def test_arm_lapses_override_expires_and_release_restores():
    s, p = procedure()
    request(s, p, ENGAGE, 0.0, True)
    tick(s, p, 10.5)                                  # no confirm within 10 s
    assert s["state"] == OVERRIDE_IDLE and s["lapsed"] == 1
    assert request(s, p, ENGAGE, 11.0, True)[0] == IN_PROGRESS    # a late confirm arms afresh
    request(s, p, ENGAGE, 13.0, True)
    assert s["state"] == OVERRIDE_ENGAGED
    request(s, p, ENGAGE, 300.0, True)                # renewal moves the expiry
    assert s["renewals"] == 1 and s["until"] == 900.0
    tick(s, p, 899.9)
    assert s["state"] == OVERRIDE_ENGAGED
    tick(s, p, 900.0)
    assert s["state"] == OVERRIDE_IDLE and s["expiries"] == 1
    request(s, p, ENGAGE, 901.0, True)
    request(s, p, ENGAGE, 903.0, True)
    assert request(s, p, RELEASE, 904.0, True)[0] == ACCEPTED
    assert s["state"] == OVERRIDE_IDLE and s["releases"] == 1
    tick(s, p, math.nan)                              # a bad clock never engages anything
    assert s["state"] == OVERRIDE_IDLE
    assert request(s, p, RELEASE, 905.0, True) == (ACCEPTED,
                                                   "EPS override release: was not engaged")
    assert s["releases"] == 1


def test_a_request_sees_an_expiry_the_tick_has_not_run_yet():
    s, p = procedure()
    request(s, p, ENGAGE, 0.0, True)
    request(s, p, ENGAGE, 2.0, True)
    assert request(s, p, ENGAGE, 700.0, True)[0] == IN_PROGRESS   # expired at 602 s: re-arm
    assert s["expiries"] == 1 and s["renewals"] == 0 and s["state"] == OVERRIDE_ARMED


def test_counters_and_timing_checks():
    s, p = procedure()
    request(s, p, ENGAGE, 0.0, True)
    assert counters(s) == {"state": "armed", "requests": 1, "denied": 0, "engagements": 0,
                           "renewals": 0, "releases": 0, "expiries": 0, "lapsed": 0}
    p["confirm_min_s"] = 20.0
    with pytest.raises(ValueError, match="confirm_min_s < confirm_window_s"):
        override.check(p, "eps_test.toml")
