"""Pieces the campaign tests share (a module of its own: each test folder has a conftest, and
the test modules of several folders import in one process)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from subeps.firmware_py.signals import KNOT_MPS, Casualty, Mode
from subeps.hil.loop import RunRecord
from subeps.hil.scenario import Scenario
from subeps.tools.campaign.spec import DEFAULT_CAMPAIGN


def write_spec(path: Path, **changes) -> Path:
    """The default campaign spec with ``section__key=value`` changes, written to ``path``."""
    raw = tomllib.loads(DEFAULT_CAMPAIGN.read_text())
    for k, v in changes.items():
        sec, key = k.split("__")
        raw[sec][key] = v
    path.write_bytes(tomli_w.dumps(raw).encode())
    return path


SHORT = {"run__duration_s": 45.0, "casualty__onset_s_min": 10.0, "casualty__tail_s": 25.0,
         "sensor_faults__onset_s": [5.0, 35.0], "link_loss__onset_s": [5.0, 35.0],
         "orders__first_s": [2.0, 10.0], "orders__interval_s": [15.0, 30.0],
         "orders__end_margin_s": 10.0}
"""A campaign of 45 s runs (the default suite's; the default spec flies 300 s)."""


def make_record(duration_s: float = 300.0, depth=100.0, speed_kn=10.0, pitch_deg=0.0,
                mode=None, orders=(), faults=(), counters=None, dt: float = 0.05,
                casualty=None,
                start_depth: float | None = None, start_speed: float | None = None,
                log_extra: dict | None = None) -> RunRecord:
    """A run built by hand: each signal a constant, an array over the ticks, or a function of
    time; ``mode`` an array of firmware mode numbers (default NORMAL throughout), where the
    markers :data:`JAM` and :data:`FLOOD` stand for a recovery of a stern-plane jam to dive
    and of flooding (mode RECOVERY with that casualty), unless ``casualty`` is given;
    ``log_extra`` more firmware-log fields (e.g. ``eps_depth_limited_m``) the same way."""
    n = int(round(duration_s / dt))
    t = np.arange(n) * dt

    def sig(x):
        if callable(x):
            return np.asarray(x(t), dtype=float)
        return np.broadcast_to(np.asarray(x, dtype=float), t.shape).copy()

    z, u, th = sig(depth), sig(speed_kn) * KNOT_MPS, np.radians(sig(pitch_deg))
    names = ("t_s", "z_m", "theta_rad", "phi_rad", "psi_rad", "u_mps", "stern_plane_rad",
             "sail_plane_rad", "rudder_rad")
    truth = np.zeros(n, dtype=[(k, "f8") for k in names])
    truth["t_s"], truth["z_m"], truth["theta_rad"], truth["u_mps"] = t, z, th, u
    truth["stern_plane_rad"] = 0.01 * np.sin(0.1 * t)
    extra = log_extra or {}
    log = np.zeros(n, dtype=[("t_s", "f8"), ("mode", "f8"), ("casualty", "f8"),
                             ("failsafe", "f8"), *[(k, "f8") for k in extra]])
    log["t_s"] = t
    for k, x in extra.items():
        log[k] = sig(x)
    m = np.full(n, float(Mode.NORMAL)) if mode is None else sig(mode)
    cas = np.where(m == JAM, float(Casualty.STERN_JAM_DIVE),
                   np.where(m == FLOOD, float(Casualty.FLOODING), 0.0))
    log["mode"] = np.where((m == JAM) | (m == FLOOD), float(Mode.RECOVERY), m)
    log["casualty"] = cas if casualty is None else sig(casualty)
    sc = Scenario(name="hand", path="hand.toml", duration_s=duration_s, eps=True,
                  link="inproc", depth_m=float(z[0] if start_depth is None else start_depth),
                  speed_kn=float(u[0] / KNOT_MPS if start_speed is None else start_speed),
                  orders=tuple(orders), faults=tuple(faults))
    c = {"failsafe_entries": 0, "internal_errors": 0, "jam_detected_at_s": math.nan}
    c.update(counters or {})
    return RunRecord(sc, truth, log, [], c, {"error": "", "stale_steps": 0})


JAM, FLOOD = -2.0, -3.0
"""make_record markers: a stern-plane jam-to-dive recovery, a flooding recovery."""


def step(t0: float, before: float, after: float):
    """A signal that is ``before`` until t0 and ``after`` from then on."""
    return lambda t: np.where(t < t0, before, after)
