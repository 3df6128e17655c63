"""Heaviness observer: the flooding detector's estimate of unexplained weight and its growth.

The heave velocity is measured as w = (ż + u·sinθ)/(cosθ·cosφ) (depth rate, log speed and
attitude). The heave model identified by ``tools/heave_model.py``,

    ẇ = φᵀc + d,   φ = (u·q, u·w, w|w|, u²·δs, u²·δb, q|q|),   d = ΔW·g/(m − Z_ẇ),

leaves d, the specific force of a weight ΔW the hydrodynamics do not explain. A flooding
compartment makes ΔW grow at the inflow rate, so d is modelled as a ramp (ḋ = r, ṙ = 0) and
estimated by a third-order Luenberger observer on w,

    dŵ/dt = φ(ŵ)ᵀc + d̂ + 3ω·e,   dd̂/dt = r̂ + 3ω²·e,   dr̂/dt = ω³·e,   e = w − ŵ,

with all three poles at −ω: it tracks a ramp without lag, so the heaviness ΔŴ = d̂(m − Z_ẇ)/g
and its rate are what is in the compartment and how fast it comes in (a constant sensor bias
gives an offset in ΔŴ but no rate). Scalars on preallocated attributes; no allocation.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

DATA_DIR = Path(__file__).with_name("data")


def load_heave_model(vehicle: str = "suboff70", path: str | Path | None = None) -> dict:
    p = Path(path) if path else DATA_DIR / f"heave_model_{vehicle}.json"
    m = json.loads(p.read_text())
    if len(m.get("c", ())) != 6 or not m.get("heave_inertia_kg", 0.0) > 0.0:
        raise ValueError(f"{p}: need 6 coefficients c and a positive heave_inertia_kg")
    return m


class HeavinessObserver:
    """Heaviness ΔŴ [t] and its rate [t/s] from the heave equation (see the module docstring).

    ``bandwidth_radps`` is ω, the observer's triple pole. ``update`` returns False, counts it
    in ``rejected`` and drops the estimate when an input is not finite, a plane angle is beyond
    ±1 rad (no such plane) or the attitude is beyond ±60°; the next good update starts afresh
    (a stored ŵ from before a gap would read the gap's change in w as a step of heaviness).
    ``age_s`` is the time since that start, for the caller's settling time.
    """

    def __init__(self, model: dict, bandwidth_radps: float):
        if not bandwidth_radps > 0.0:
            raise ValueError("heaviness observer: bandwidth_radps must be > 0")
        (self.c_uq, self.c_uw, self.c_ww, self.c_stern, self.c_sail,
         self.c_qq) = (float(a) for a in model["c"])
        self.tonnes_per_mps2 = float(model["heave_inertia_kg"]) / float(model["g_mps2"]) / 1e3
        w = float(bandwidth_radps)
        self.k1, self.k2, self.k3 = 3.0 * w, 3.0 * w * w, w ** 3
        self.w_hat = 0.0
        self.d_hat = 0.0
        self.r_hat = 0.0
        self.started = False
        self.rejected = 0
        self.age_s = 0.0

    def reset(self) -> None:
        self.started = False
        self.d_hat = self.r_hat = 0.0
        self.age_s = 0.0

    @property
    def heaviness_t(self) -> float:
        return self.d_hat * self.tonnes_per_mps2

    @property
    def heaviness_rate_tps(self) -> float:
        return self.r_hat * self.tonnes_per_mps2

    def update(self, dt: float, u: float, depth_rate: float, pitch: float, roll: float,
               q: float, stern_rad: float, sail_rad: float) -> bool:
        cp = math.cos(pitch) * math.cos(roll)
        if not (cp > 0.5 and abs(stern_rad) < 1.0 and abs(sail_rad) < 1.0
                and math.isfinite(u + depth_rate + q + cp)):
            self.rejected += 1
            self.reset()
            return False
        w = (depth_rate + u * math.sin(pitch)) / cp
        if not self.started:
            self.w_hat, self.d_hat, self.r_hat = w, 0.0, 0.0
            self.started = True
            self.age_s = 0.0
            return True
        self.age_s += dt
        wh = self.w_hat
        f = (self.c_uq * u * q + self.c_uw * u * wh + self.c_ww * wh * abs(wh)
             + (self.c_stern * stern_rad + self.c_sail * sail_rad) * u * u
             + self.c_qq * q * abs(q))
        e = w - wh
        self.w_hat = wh + dt * (f + self.d_hat + self.k1 * e)
        self.d_hat += dt * (self.r_hat + self.k2 * e)
        self.r_hat += dt * self.k3 * e
        return True
