"""The autopilot flies the suboff70 plant (in one process): depth changes, heading, speed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from subeps.firmware_py.autopilot import Autopilot, load_gains
from subeps.sim.trim import KNOT, trim_level
from subeps.sim.vehicle import load_vehicle

DT = 0.05


@pytest.fixture(scope="module")
def v():
    return load_vehicle("suboff70")


def fly(v, kn, depth_order, heading_order=0.0, speed_order_kn=None, duration=400.0):
    t = trim_level(v, kn, 100.0)
    x, u = t.x.copy(), t.u.copy()
    ap = Autopilot(load_gains("suboff70"), DT)
    ap.reset(100.0, x[0])
    speed_order = (speed_order_kn if speed_order_kn is not None else kn) * KNOT
    zs, th = [], []
    for _ in range(int(duration / DT)):
        zd = (-x[0] * math.sin(x[10]) + x[1] * math.cos(x[10]) * math.sin(x[9])
              + x[2] * math.cos(x[10]) * math.cos(x[9]))
        ap.attitude_stage(ap.depth_stage(depth_order, x[8], zd, x[0]), x[10], x[4], zd, x[0])
        ap.heading_stage(heading_order, x[11], x[5], x[0])
        ap.speed_stage(speed_order, x[0])
        u[:4] = ap.stern_cmd, ap.sail_cmd, ap.rudder_cmd, ap.rpm_cmd
        v.step_inplace(x, u, DT, 1)
        zs.append(x[8])
        th.append(x[10])
    return x, np.array(zs), np.array(th)


@pytest.mark.parametrize("kn,order", [(5, 125.0), (15, 200.0), (20, 40.0)])
def test_depth_change_settles_on_the_order(v, kn, order):
    """At 5 kn the planes are weak (lift ∝ U²): the change is slower and is given 600 s."""
    x, zs, th = fly(v, kn, order, duration=600.0 if kn < 8 else 400.0)
    assert abs(zs[-1] - order) < 2.0
    assert np.max(np.abs(zs[-400:] - order)) < 2.0          # held over the last 20 s
    overshoot = (zs.max() - order) if order > 100 else (order - zs.min())
    assert overshoot < 15.0
    assert abs(x[0] - kn * KNOT) < 0.05 * kn * KNOT


def test_heading_and_speed_orders(v):
    x, zs, _ = fly(v, 10, 100.0, heading_order=math.radians(30.0), speed_order_kn=14.0,
                   duration=300.0)
    assert abs(math.degrees(x[11]) - 30.0) < 1.0
    assert abs(x[0] / KNOT - 14.0) < 0.3
    assert np.max(np.abs(zs - 100.0)) < 5.0                 # turning does not lose depth


@pytest.mark.parametrize("kn", [10.0, 12.0, 14.0])
def test_depth_hold_after_a_change_has_no_limit_cycle(v, kn):
    """A 10 m change at 10-14 kn settles and stays settled: with one depth-loop gain for all
    speeds (0.02 rad/m, 0.2 rad/(m/s)) it grew into a limit cycle (10 kn: pitch 8.5° and
    depth 5.6 m peak to peak at 300-400 s, 14.5° and 9.5 m at 800-900 s)."""
    _, zs, th = fly(v, kn, 110.0, duration=600.0)
    tail = slice(int(450.0 / DT), None)
    assert np.ptp(zs[tail]) < 0.5 and abs(zs[tail].mean() - 110.0) < 1.0
    assert np.degrees(np.ptp(th[tail])) < 1.0
