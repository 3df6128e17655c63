"""Envelope protection: estimate → dynamic trim → command limits, per limit parameter.

Three channels, as in the paper: **speed** (limits the speed order), **depth** (limits the depth
order) and **pitch** (limits the pitch command the depth loop asks of the pitch loop). For each:

* limits from the SOE table at the current speed (deep boundary z_max(U), shallow boundary
  z_min(U)); the speed limits at the current depth are the speeds whose boundary lies below it;
* a :class:`LimitParameterEstimator` — linear approximation of the closed loop (identified by
  ``tools/linear_model.py``, scheduled on speed) + linear compensator + model error Δ̂ from a
  :class:`ModelErrorNetwork` (below);
* the dynamic-trim solve (fixed-point iteration) for the order at which the parameter would
  settle on its limit;
* a :class:`ChannelLimiter` clamping the order to those commands with rate limit and
  hysteresis.

``status`` (a preallocated float array, fields in ``STATUS_FIELDS``) reports the active limits,
margins, predicted trim values and convergence every tick. No allocation per tick.

**The model error Δ̂ = Δ̂₀ + Δ̂₁** (design choice). The issue asks for a network that learns Δ
online *and* for a quantised network in the firmware; the update law needs float weights, so the
two roles are split:

* Δ̂₀, the **offline-trained prior**, is the firmware's quantised network
  (``firmware_py/data/nn_<vehicle>_<channel>.json``, made by ``tools/train_nn.py`` from plant
  runs, loaded with its SHA-256 checksum verified): int8 weights, int32 accumulation, stated
  power-of-two scales, fixed (it does not learn). It is *trim-referenced*,
  ``Δ̂₀(y, ẏ, u, U) = ν_q(y, ẏ, u, U) − ν_q(y, 0, y, U)``: at a trim (ẏ = 0, y = u; each loop
  has integral action and settles on its order) the true Δ is 0, and so is Δ̂₀, exactly. It
  therefore corrects the transient model (and the estimate) but never moves a settled
  dynamic-trim solution, only the slope the solver sees. Its quantisation error is at most twice
  the network's stated bound (two evaluations), and its float reference
  (``nn_<vehicle>_<channel>_float.json``) is kept for checks.
* Δ̂₁, the small float :class:`OnlineNetwork`, learns what remains online with the bounded
  (e-modification + norm clip) update law, as before; it sees ξ, the estimation error left
  *after* Δ̂₀.

Each part is clipped to its own limit (``<channel>_prior_limit``, ``<channel>_delta_limit`` in
the EPS configuration), and the estimator's limit on the sum is the sum of the two. Both parts
enter the estimator model and the dynamic-trim solves. ``prior=False`` (or
``nn_prior = false`` in the configuration) runs without Δ̂₀.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from firmware_py.command_limiter import ChannelLimiter
from firmware_py.estimator import LimitParameterEstimator
from firmware_py.nn import OnlineNetwork, QuantisedNetwork, WeightsFileError, load_weights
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


def load_prior(vehicle: str, channel: str, path: str | Path | None = None) -> QuantisedNetwork:
    """The quantised prior network of one channel (checksum verified by ``load_weights``)."""
    p = Path(path) if path else DATA_DIR / f"nn_{vehicle}_{channel}.json"
    net = load_weights(p)
    if not isinstance(net, QuantisedNetwork):
        raise WeightsFileError(f"{p}: the firmware's prior must be a quantised network")
    if net.n_inputs != 4 or net.n_outputs != 1:
        raise WeightsFileError(f"{p}: the prior needs inputs (y, ẏ, u, U) and one output")
    return net


class ModelErrorNetwork:
    """Δ̂(x) = clip(Δ̂₀(x), ±prior_limit) + clip(Δ̂₁(x), ±online_limit) (module docstring).

    ``prior`` is a :class:`QuantisedNetwork` (or None), evaluated trim-referenced:
    Δ̂₀(x) = ν_q(x) − ν_q(x₀) with x₀ = (y, 0, y, U); ``online`` an :class:`OnlineNetwork` (or
    None). It has the interface the estimator uses (``forward``, ``predict``, ``step``,
    ``n_inputs``, ``n_outputs``); learning (``step``) changes Δ̂₁ only. No allocation per call.
    """

    def __init__(self, prior: QuantisedNetwork | None, online: OnlineNetwork | None, *,
                 prior_limit: float, online_limit: float):
        for net in (prior, online):
            if net is not None and (net.n_inputs != 4 or net.n_outputs != 1):
                raise ValueError("model-error network: parts need 4 inputs and one output")
        self.prior = prior
        self.online = online
        self.prior_limit = float(prior_limit)
        self.online_limit = float(online_limit)
        self.n_inputs, self.n_outputs = 4, 1
        self.delta_prior = 0.0       # the parts of the last forward/step, for monitoring
        self.delta_online = 0.0
        self._x0 = np.zeros(4)
        self._trim_y = self._trim_speed = math.nan     # cache of ν_q at the last trim point
        self._trim_value = 0.0

    @staticmethod
    def _clip(d: float, lim: float) -> float:
        if not math.isfinite(d):
            return 0.0
        return d if -lim <= d <= lim else (lim if d > 0.0 else -lim)

    def prior_value(self, x: np.ndarray) -> float:
        """Δ̂₀(x), clipped (quantised, trim-referenced)."""
        q = self.prior
        if q is None:
            return 0.0
        y = x[0]
        speed = x[3]
        if y != self._trim_y or speed != self._trim_speed:   # the solver repeats (y_lim, U)
            x0 = self._x0
            x0[0] = y
            x0[1] = 0.0
            x0[2] = y
            x0[3] = speed
            self._trim_value = q.predict(x0)
            self._trim_y = y
            self._trim_speed = speed
        return self._clip(q.predict(x) - self._trim_value, self.prior_limit)

    def forward(self, x: np.ndarray) -> float:
        d1 = self.online.forward(x) if self.online is not None else 0.0
        self.delta_online = self._clip(d1, self.online_limit)
        self.delta_prior = self.prior_value(x)
        return self.delta_prior + self.delta_online

    def predict(self, x: np.ndarray) -> float:
        d1 = self.online.predict(x) if self.online is not None else 0.0
        return self.prior_value(x) + self._clip(d1, self.online_limit)

    def step(self, x: np.ndarray, xi: float, dt: float) -> float:
        d1 = self.online.step(x, xi, dt) if self.online is not None else 0.0
        self.delta_online = self._clip(d1, self.online_limit)
        self.delta_prior = self.prior_value(x)
        return self.delta_prior + self.delta_online


def _schedule(model: dict, channel: str) -> SpeedSchedule:
    rows = model[channel]
    cols = {k: [r[k] for r in rows] for k in ("a0", "a1", "b0", "c0")}
    return SpeedSchedule([s * KNOT for s in model["speed_kn"]], cols)


class Eps:
    """The EPS of one vehicle. Call ``measure`` once a tick, then the three ``limit_*``."""

    def __init__(self, vehicle: str = "suboff70", dt: float = 0.05, *,
                 soe_path: str | Path | None = None, config_path: str | Path | None = None,
                 learn: bool = True, prior: bool | None = None):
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

        use_prior = c.get("nn_prior", True) if prior is None else prior
        self.priors = {ch: (load_prior(vehicle, ch) if use_prior else None)
                       for ch in ("depth", "pitch", "speed")}

        def net(channel, offset, scale):
            online = OnlineNetwork(4, c["nn_hidden"], 1, input_offset=offset,
                                   input_scale=scale, gamma_w=c["nn_gamma_w"],
                                   gamma_v=c["nn_gamma_v"], kappa=c["nn_kappa"],
                                   taylor_term=False, seed=c["nn_seed"], init_scale=0.1)
            return ModelErrorNetwork(self.priors[channel], online,
                                     prior_limit=c[f"{channel}_prior_limit"],
                                     online_limit=c[f"{channel}_delta_limit"])

        def limit(channel):
            return c[f"{channel}_prior_limit"] + c[f"{channel}_delta_limit"]

        self.depth = LimitParameterEstimator(
            _schedule(model, "depth"), relative_degree=2, gain_y=c["depth_gain_y"],
            gain_rate=c["depth_gain_rate"], rate_weight=c["depth_rate_weight"],
            u_min=0.0, u_max=c["depth_order_max_m"], delta_limit=limit("depth"),
            network=net("depth", [150.0, 0.0, 150.0, 5.0], [100.0, 1.0, 100.0, 5.0]),
            learn=learn, tolerance=c["depth_tolerance_m"], max_iterations=c["max_iterations"])
        self.pitch = LimitParameterEstimator(
            _schedule(model, "pitch"), relative_degree=2, gain_y=c["pitch_gain_y"],
            gain_rate=c["pitch_gain_rate"], rate_weight=c["pitch_rate_weight"],
            u_min=-c["pitch_cmd_range_rad"], u_max=c["pitch_cmd_range_rad"],
            delta_limit=limit("pitch"),
            network=net("pitch", [0.0, 0.0, 0.0, 5.0], [0.3, 0.05, 0.3, 5.0]), learn=learn,
            tolerance=c["pitch_tolerance_rad"], max_iterations=c["max_iterations"])
        self.speed = LimitParameterEstimator(
            _schedule(model, "speed"), relative_degree=1, gain_y=c["speed_gain_y"],
            u_min=0.0, u_max=c["speed_order_max_mps"], delta_limit=limit("speed"),
            network=net("speed", [5.0, 0.0, 5.0, 5.0], [5.0, 0.2, 5.0, 5.0]), learn=learn,
            tolerance=c["speed_tolerance_mps"], max_iterations=c["max_iterations"])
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
        self._tick = 0
        self._depth_hi = self._depth_lo = 0.0
        self._pitch_hi = self._pitch_lo = 0.0
        self._speed_hi = self._speed_lo = 0.0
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
        self._tick += 1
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

    def _due(self, channel: int) -> bool:
        """Round robin: each tick re-solves one channel's limits (all three on the first).

        Limits move with speed and Δ̂, both slow against the tick: refreshing each channel at a
        third of the tick rate bounds the worst tick to one channel's two solves.
        """
        return self._tick <= 1 or self._tick % 3 == channel

    def limit_speed(self, order_mps: float, z: float, u: float, dt: float) -> float:
        lo, hi = self._speed_limits(z)
        if self._due(2):
            self._speed_hi = self.speed.upper_limit_command(hi, hi)
            self._speed_lo = self.speed.lower_limit_command(lo, lo) if lo > 0.0 else 0.0
        u_hi, u_lo = self._speed_hi, self._speed_lo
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
        if self._due(0):
            self._depth_hi = self.depth.upper_limit_command(z_hi, z_hi)
            self._depth_lo = self.depth.lower_limit_command(z_lo, z_lo)
        u_hi, u_lo = self._depth_hi, self._depth_lo
        cmd = self.depth_limiter.update(order_m, u_lo, max(u_hi, u_lo), dt)
        s = self.status
        s[1], s[2] = u_hi, u_lo
        s[3] = z_hi - z
        s[4] = self.depth.dynamic_trim()
        return cmd

    def limit_pitch(self, cmd_rad: float, th: float, u: float, dt: float) -> float:
        lim = self.cfg["pitch_max_rad"] - self.cfg["pitch_margin_rad"]
        if self._due(1):
            self._pitch_hi = self.pitch.upper_limit_command(lim, lim)
            self._pitch_lo = self.pitch.lower_limit_command(-lim, -lim)
        u_hi, u_lo = self._pitch_hi, self._pitch_lo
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
