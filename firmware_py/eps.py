"""PLACEHOLDER (lead's branch only): the interface of the compiled EPS, pass-through limits.

Replaced by the compiled EPS port before this branch is merged; it exists so the new tick can
be compiled and tested while the EPS is ported on its own branch.
"""

from __future__ import annotations

from subeps.firmware_py.record import F, Record, kernel
from subeps.firmware_py.signals import EPS_STATUS, OVERRIDE_IDLE

STATUS = Record("eps_status", tuple(F(s.name, s.unit, s.doc, s.dtype) for s in EPS_STATUS.signals))
PARAMS = Record("eps_params", (F("dt_s", "s"),))
STATE = Record("eps_state", (F("status", dtype=STATUS), F("override_state", "", "", "i8")))


def load_params(p, vehicle="suboff70", dt=0.05, **kw):
    p["dt_s"] = dt


@kernel
def reset(s, p, z, zd, th, q, u):
    s.override_state = OVERRIDE_IDLE


@kernel
def measure(s, p, now_s, z, zd, th, q, u, dt):
    pass


@kernel
def limit_speed(s, p, order_mps, z, u, dt):
    return order_mps


@kernel
def limit_depth(s, p, order_m, z, u, dt):
    return order_m


@kernel
def guard_pitch_order(s, p, order_rad, z):
    return order_rad


@kernel
def limit_pitch(s, p, cmd_rad, th, u, dt):
    return cmd_rad


def override_request(s, p, kind, now_s, authenticated):
    return 3, "EPS override: placeholder EPS"
