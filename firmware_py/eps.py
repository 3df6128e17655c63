"""Envelope protection: estimate → dynamic trim → command limits, per limit parameter.

Three channels, as in the paper: **speed** (limits the speed order), **depth** (limits the depth
order) and **pitch** (limits the pitch command the depth loop asks of the pitch loop). For each:

* limits from the SOE table at the current speed (deep boundary z_max(U), shallow boundary
  z_min(U)); the speed limits at the current depth are the speeds whose boundary lies below it;
* a :class:`LimitParameterEstimator` — linear approximation of the closed loop (identified by
  ``tools/linear_model.py``, scheduled on speed) + linear compensator + online network Δ̂;
* the dynamic-trim solve (fixed-point iteration) for the order at which the parameter would
  settle on its limit;
* a :class:`ChannelLimiter` clamping the order to those commands with rate limit and
  hysteresis.

``status`` (a preallocated float array, fields in ``STATUS_FIELDS``) reports the active limits,
margins, predicted trim values and convergence every tick. No allocation per tick.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from firmware_py.command_limiter import ChannelLimiter
from firmware_py.estimator import LimitParameterEstimator
from firmware_py.nn import OnlineNetwork
from firmware_py.schedule import SpeedSchedule

DATA_DIR = Path(__file__).with_name("data")
KNOT = 0.514444

STATUS_FIELDS = ("active_bits", "depth_hi_m", "depth_lo_m", "depth_margin_m", "depth_trim_m",
                 "pitch_hi_rad", "pitch_lo_rad", "pitch_margin_rad", "pitch_trim_rad",
                 "speed_hi_mps", "speed_lo_mps", "speed_margin_mps", "speed_trim_mps",
                 "converged_bits", "iterations", "interventions", "z_max_m", "z_min_m")
ACTIVE_DEPTH_HI, ACTIVE_DEPTH_LO, ACTIVE_PITCH_HI, ACTIVE_PITCH_LO = 1, 2, 4, 8
ACTIVE_SPEED_HI, ACTIVE_SPEED_LO = 16, 32


def load_soe_table(vehicle: str = "suboff70", path: str | Path | None = None) -> dict:
    """The SOE table built by ``subeps soe`` (speed_kn, z_max_m, z_min_m arrays)."""
    p = Path(path) if path else DATA_DIR / "soe" / f"{vehicle}.json"
    d = json.loads(p.read_text())
    speed = [float(s) for s in d["speed_kn"]]
    z_max = [(-1.0 if z is None else float(z)) for z in d["z_max_m"]]   # no safe depth: -1
    z_min = [(0.0 if z is None else float(z)) for z in d["z_min_m"]]
    return {"path": str(p), "speed_kn": speed, "z_max_m": z_max, "z_min_m": z_min,
            "sha256_vehicle": d.get("vehicle_sha256")}


def load_config(vehicle: str = "suboff70", path: str | Path | None = None) -> dict:
    p = Path(path) if path else DATA_DIR / f"eps_{vehicle}.toml"
    return tomllib.loads(p.read_text())


def _schedule(model: dict, channel: str) -> SpeedSchedule:
    rows = model[channel]
    cols = {k: [r[k] for r in rows] for k in ("a0", "a1", "b0", "c0")}
    return SpeedSchedule([s * KNOT for s in model["speed_kn"]], cols)


class Eps:
    """The EPS of one vehicle. Call ``measure`` once a tick, then the three ``limit_*``."""

    def __init__(self, vehicle: str = "suboff70", dt: float = 0.05, *,
                 soe_path: str | Path | None = None, config_path: str | Path | None = None,
                 learn: bool = True):
        cfg = load_config(vehicle, config_path)
        self.cfg = cfg
        self.dt = dt
        soe = load_soe_table(vehicle, soe_path)
        self.soe = soe
        self.boundary = SpeedSchedule([s * KNOT for s in soe["speed_kn"]],
                                      {"z_max": soe["z_max_m"], "z_min": soe["z_min_m"]})
        self._speeds = tuple(s * KNOT for s in soe["speed_kn"])
        self._zmax = tuple(soe["z_max_m"])
        model = json.loads((DATA_DIR / f"eps_model_{vehicle}.json").read_text())
        self.model = model
        c = cfg

        def net(offset, scale):
            return OnlineNetwork(4, c["nn_hidden"], 1, input_offset=offset, input_scale=scale,
                                 gamma_w=c["nn_gamma_w"], gamma_v=c["nn_gamma_v"],
                                 kappa=c["nn_kappa"], taylor_term=False, seed=c["nn_seed"],
                                 init_scale=0.1)

        self.depth = LimitParameterEstimator(
            _schedule(model, "depth"), relative_degree=2, gain_y=c["depth_gain_y"],
            gain_rate=c["depth_gain_rate"], rate_weight=c["depth_rate_weight"],
            u_min=0.0, u_max=c["depth_order_max_m"], delta_limit=c["depth_delta_limit"],
            network=net([150.0, 0.0, 150.0, 5.0], [100.0, 1.0, 100.0, 5.0]), learn=learn)
        self.pitch = LimitParameterEstimator(
            _schedule(model, "pitch"), relative_degree=2, gain_y=c["pitch_gain_y"],
            gain_rate=c["pitch_gain_rate"], rate_weight=c["pitch_rate_weight"],
            u_min=-c["pitch_cmd_range_rad"], u_max=c["pitch_cmd_range_rad"],
            delta_limit=c["pitch_delta_limit"],
            network=net([0.0, 0.0, 0.0, 5.0], [0.3, 0.05, 0.3, 5.0]), learn=learn)
        self.speed = LimitParameterEstimator(
            _schedule(model, "speed"), relative_degree=1, gain_y=c["speed_gain_y"],
            u_min=0.0, u_max=c["speed_order_max_mps"], delta_limit=c["speed_delta_limit"],
            network=net([5.0, 0.0, 5.0, 5.0], [5.0, 0.2, 5.0, 5.0]), learn=learn)
        self.depth_limiter = ChannelLimiter(
            "depth", u_min=0.0, u_max=c["depth_order_max_m"], rate_limit=c["depth_rate_limit"],
            hysteresis=c["depth_hysteresis_m"], advisory_margin=c["depth_advisory_m"])
        self.pitch_limiter = ChannelLimiter(
            "pitch", u_min=-c["pitch_cmd_range_rad"], u_max=c["pitch_cmd_range_rad"],
            rate_limit=c["pitch_rate_limit"], hysteresis=c["pitch_hysteresis_rad"],
            advisory_margin=c["pitch_advisory_rad"], initial=0.0)
        self.speed_limiter = ChannelLimiter(
            "speed", u_min=0.0, u_max=c["speed_order_max_mps"], rate_limit=c["speed_rate_limit"],
            hysteresis=c["speed_hysteresis_mps"], advisory_margin=c["speed_advisory_mps"])
        self.status = np.zeros(len(STATUS_FIELDS))
        self._primed = False

    # ---- per tick ----------------------------------------------------------------------------
    def measure(self, now_s: float, z: float, zd: float, th: float, q: float, u: float,
                dt: float) -> None:
        """Feed the estimators this tick's measurements (their orders are last tick's)."""
        if not self._primed:
            self.depth.reset(z, zd)
            self.pitch.reset(th, q)
            self.speed.reset(u)
            self.depth_limiter.command = z
            self.speed_limiter.command = u
            self.depth.command = z
            self.speed.command = u
            self._primed = True
        self.depth.update(z, zd, self.depth_limiter.command, u, dt)
        self.pitch.update(th, q, self.pitch_limiter.command, u, dt)
        self.speed.update(u, math.nan, self.speed_limiter.command, u, dt)
        self.boundary.at(u)
        self.status[16] = self.boundary.values[0]
        self.status[17] = self.boundary.values[1]

    def _speed_limits(self, z: float) -> tuple[float, float]:
        """Speeds whose deep boundary lies at or below z: [lo, hi] around the present speed."""
        sp, zm = self._speeds, self._zmax
        margin = self.cfg["depth_margin_m"]
        lo, hi = math.inf, -math.inf
        for i in range(len(sp)):
            if zm[i] - margin >= z:
                lo = sp[i] if sp[i] < lo else lo
                hi = sp[i] if sp[i] > hi else hi
        if hi < lo:      # nowhere safe at this depth: hold the speed whose boundary is deepest
            best = 0
            for i in range(len(sp)):
                if zm[i] > zm[best]:
                    best = i
            return sp[best], sp[best]
        if hi >= sp[-1]:
            hi = self.cfg["speed_order_max_mps"]
        if lo <= sp[0]:
            lo = 0.0
        return lo, hi

    def limit_speed(self, order_mps: float, z: float, u: float, dt: float) -> float:
        lo, hi = self._speed_limits(z)
        u_hi = self.speed.upper_limit_command(hi, hi)
        u_lo = self.speed.lower_limit_command(lo, lo) if lo > 0.0 else 0.0
        cmd = self.speed_limiter.update(order_mps, u_lo, max(u_hi, u_lo), dt)
        s = self.status
        s[9], s[10] = u_hi, u_lo
        s[11] = self.speed_limiter.margin
        s[12] = self.speed.dynamic_trim()
        return cmd

    def limit_depth(self, order_m: float, z: float, u: float, dt: float) -> float:
        b = self.boundary.values
        z_hi = b[0] - self.cfg["depth_margin_m"]
        z_lo = b[1] + self.cfg["depth_shallow_margin_m"]
        if z_hi < z_lo:
            z_hi = z_lo
        u_hi = self.depth.upper_limit_command(z_hi, z_hi)
        u_lo = self.depth.lower_limit_command(z_lo, z_lo)
        cmd = self.depth_limiter.update(order_m, u_lo, max(u_hi, u_lo), dt)
        s = self.status
        s[1], s[2] = u_hi, u_lo
        s[3] = z_hi - z
        s[4] = self.depth.dynamic_trim()
        return cmd

    def limit_pitch(self, cmd_rad: float, th: float, u: float, dt: float) -> float:
        lim = self.cfg["pitch_max_rad"] - self.cfg["pitch_margin_rad"]
        u_hi = self.pitch.upper_limit_command(lim, lim)
        u_lo = self.pitch.lower_limit_command(-lim, -lim)
        out = self.pitch_limiter.update(cmd_rad, u_lo, max(u_hi, u_lo), dt)
        s = self.status
        s[5], s[6] = u_hi, u_lo
        s[7] = self.cfg["pitch_max_rad"] - abs(th)
        s[8] = self.pitch.dynamic_trim()
        bits = 0
        for k, lim_ in enumerate((self.depth_limiter, self.pitch_limiter, self.speed_limiter)):
            if lim_.active:
                bits |= (1 << (2 * k)) if lim_.side > 0 else (2 << (2 * k))
        s[0] = bits
        conv = 0
        its = 0
        for k, est in enumerate((self.depth, self.pitch, self.speed)):
            if est.upper.converged and est.lower.converged:
                conv |= 1 << k
            its += est.upper.iterations + est.lower.iterations
        s[13] = conv
        s[14] = its
        s[15] = (self.depth_limiter.interventions + self.pitch_limiter.interventions
                 + self.speed_limiter.interventions)
        return out

    def interventions(self) -> int:
        return int(self.status[15])


def build_eps(vehicle: str = "suboff70", dt: float = 0.05, **kw) -> Eps:
    """The EPS the firmware process builds when a scenario says ``eps = true``."""
    return Eps(vehicle, dt, **kw)
