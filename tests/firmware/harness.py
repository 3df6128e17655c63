"""Firmware tests fly the one closed-loop runner (subeps.hil.loop) on scenarios built in code."""

from __future__ import annotations

import math

from subeps.hil.loop import RunRecord, run
from subeps.hil.scenario import Fault, Order, Scenario


def scenario(*, depth_m: float = 100.0, speed_kn: float = 10.0, heading_deg: float = 0.0,
             duration_s: float = 300.0, eps: bool = False, orders=(), faults=(),
             seed: int = 0, rate_hz: float = 20.0, name: str = "test") -> Scenario:
    """A scenario from keyword arguments; ``orders``/``faults`` as Order/Fault or dicts."""
    os = tuple(o if isinstance(o, Order) else Order(**o) for o in orders)
    fs = tuple(f if isinstance(f, Fault) else Fault(**f) for f in faults)
    return Scenario(name=name, path=f"<{name}>", duration_s=duration_s, eps=eps, link="inproc",
                    seed=seed, rate_hz=rate_hz, depth_m=depth_m, speed_kn=speed_kn,
                    heading_deg=heading_deg, orders=tuple(sorted(os, key=lambda o: o.t_s)),
                    faults=fs)


def fly(firmware=None, **kw) -> RunRecord:
    """Run :func:`scenario` (same keywords) in process and return its record; ``firmware``: a
    :class:`~subeps.firmware_py.firmware.Firmware` to fly instead of the scenario's."""
    rec = run(scenario(**kw), firmware=firmware)
    assert not rec.plant_stats["error"], rec.plant_stats["error"]
    return rec


def after(rec: RunRecord, t_s: float):
    """Boolean mask of the rows at or after t_s."""
    return rec.truth["t_s"] >= t_s - 1e-9


def deg(rad):
    return rad * 180.0 / math.pi
