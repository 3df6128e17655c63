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

These limits are *soft*: with the operator's override engaged (:mod:`firmware_py.override`, a
deliberate, signed, timed and logged procedure) the limiters hold only the *hard* limits of the
configuration (test depth, ±30° pitch, the speed range) and ``active_bits`` carries
``ACTIVE_OVERRIDE``; the soft limits are still computed and reported.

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

from subeps.firmware_py.command_limiter import ChannelLimiter
from subeps.firmware_py.estimator import LimitParameterEstimator
from subeps.firmware_py.nn import (
    _N_CFG,
    _N_RES,
    OnlineNetwork,
    QuantisedNetwork,
    WeightsFileError,
    _model_error,
    _prior_pair,
    _solve_trim,
    load_weights,
)
from subeps.firmware_py.override import ENGAGED, OverrideConfig, OverrideProcedure
from subeps.firmware_py.schedule import SpeedSchedule
from subeps.firmware_py.soe_table import load_soe_table as _load_soe

DATA_DIR = Path(__file__).with_name("data")
KNOT = 0.514444

STATUS_FIELDS = ("active_bits", "depth_hi_m", "depth_lo_m", "depth_margin_m", "depth_trim_m",
                 "pitch_hi_rad", "pitch_lo_rad", "pitch_margin_rad", "pitch_trim_rad",
                 "speed_hi_mps", "speed_lo_mps", "speed_margin_mps", "speed_trim_mps",
                 "converged_bits", "iterations", "interventions", "z_max_m", "z_min_m",
                 "depth_order_m", "depth_cmd_m", "pitch_order_rad", "pitch_cmd_rad",
                 "speed_order_mps", "speed_cmd_mps")
"""``*_hi``/``*_lo``: the command limits (dynamic-trim solutions); ``*_order``/``*_cmd``: the
channel's input this tick and what the limiter let through."""
ACTIVE_DEPTH_HI, ACTIVE_DEPTH_LO, ACTIVE_PITCH_HI, ACTIVE_PITCH_LO = 1, 2, 4, 8
ACTIVE_SPEED_HI, ACTIVE_SPEED_LO = 16, 32
ACTIVE_OVERRIDE = 64


def load_soe_table(vehicle: str = "suboff70", path: str | Path | None = None,
                   boundary: str = "robust") -> dict:
    """The SOE table built by ``subeps soe`` (speed_kn, z_max_m, z_min_m arrays; no safe depth:
    z_max −1, z_min 0), through the one loader ``firmware_py.soe_table`` (robust boundary by
    default), with its ``provenance``."""
    t = _load_soe(vehicle, path, boundary)
    return {"path": t.path, "speed_kn": list(t.speed_kn),
            "z_max_m": [z if ok else -1.0 for z, ok in zip(t.z_max_m, t.safe, strict=True)],
            "z_min_m": [z if ok else 0.0 for z, ok in zip(t.z_min_m, t.safe, strict=True)],
            "sha256_vehicle": t.provenance.vehicle_sha256, "boundary": t.boundary,
            "provenance": t.provenance}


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

    Each call is one compiled kernel (``nn._model_error``: both quantised evaluations of the
    prior and the online part), and ``solve_trim`` runs a whole dynamic-trim solve in one
    compiled call (``nn._solve_trim``); both are bit-identical to the Python definitions
    (tests/firmware/test_compiled_eps.py).
    """

    def __init__(self, prior: QuantisedNetwork | None, online: OnlineNetwork | None, *,
                 prior_limit: float, online_limit: float):
        for net in (prior, online):
            if net is not None and (net.n_inputs != 4 or net.n_outputs != 1):
                raise ValueError("model-error network: parts need 4 inputs and one output")
        self.prior = prior
        self.online = online
        self._lims = np.zeros(2)     # prior_limit, online_limit (read by the kernels)
        self._parts = np.zeros(2)    # Δ̂₀, Δ̂₁ of the last forward/step
        self.prior_limit = float(prior_limit)
        self.online_limit = float(online_limit)
        self.n_inputs, self.n_outputs = 4, 1
        self._x0 = np.zeros(4)
        self._xs = np.zeros(4)                          # the compiled solve's trim input
        self._has_prior = prior is not None
        self._has_online = online is not None
        # buffers handed to the compiled kernels (dummies for a missing part: never read)
        if prior is not None:
            self._q = (prior._f64, prior._i8, prior._i32, prior._i16,
                       np.array([prior.n_inputs, prior.n_hidden, prior.n_outputs],
                                dtype=np.int64), int(prior.shift1), float(prior.out_scale))
        else:
            self._q = (np.zeros(1), np.zeros(1, np.int8), np.zeros(1, np.int32),
                       np.zeros(1, np.int16), np.array([4, 1, 1], dtype=np.int64), 0, 0.0)
        if online is not None:
            self._o = (online._buf, np.array([online._n_in, online._n_h, online._n_out],
                                             dtype=np.int64))
        else:
            self._o = (np.zeros(1), np.array([4, 1, 1], dtype=np.int64))
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from cache) the kernels on scratch copies of the buffers, so that
        the first tick is not a compile and no state changes."""
        qf, q8, q32, q16, qd, shift1, out_scale = self._q
        qf, q8, q32, q16 = qf.copy(), q8.copy(), q32.copy(), q16.copy()
        ob, od = self._o[0].copy(), self._o[1]
        x = np.zeros(4)
        for mode in (0, 1, 2):
            _model_error(x, np.zeros(4), qf, q8, q32, q16, qd, shift1, out_scale,
                         self._has_prior, ob, od, self._has_online, self._lims.copy(),
                         np.zeros(2), mode, math.nan, 0.0)
        cfg = np.zeros(_N_CFG)
        cfg[:] = (1.0, -1.0, 1.0, 1e-3, 4.0, 0.05, 3.0, 1e-12)
        _solve_trim(np.zeros(4), np.zeros(4), qf, q8, q32, q16, qd, shift1, out_scale,
                    self._has_prior, ob, od, self._has_online, self._lims.copy(), cfg,
                    np.zeros(_N_RES), 0.0, -1.0, 1.0, 0.0, 1.0, 0.0, 0.0)

    @property
    def prior_limit(self) -> float:
        return float(self._lims[0])

    @prior_limit.setter
    def prior_limit(self, v: float) -> None:
        self._lims[0] = v

    @property
    def online_limit(self) -> float:
        return float(self._lims[1])

    @online_limit.setter
    def online_limit(self, v: float) -> None:
        self._lims[1] = v

    @property
    def delta_prior(self) -> float:
        """Δ̂₀ of the last forward/step, for monitoring."""
        return float(self._parts[0])

    @property
    def delta_online(self) -> float:
        """Δ̂₁ of the last forward/step, for monitoring."""
        return float(self._parts[1])

    @staticmethod
    def _clip(d: float, lim: float) -> float:
        if not math.isfinite(d):
            return 0.0
        return d if -lim <= d <= lim else (lim if d > 0.0 else -lim)

    def prior_value(self, x: np.ndarray) -> float:
        """Δ̂₀(x), clipped (quantised, trim-referenced; both evaluations in one compiled call)."""
        if self.prior is None:
            return 0.0
        qf, q8, q32, q16, qd, shift1, out_scale = self._q
        return self._clip(_prior_pair(x, self._x0, qf, q8, q32, q16, qd, shift1, out_scale),
                          self.prior_limit)

    def solver_buffers(self, solver, delta_limit: float) -> tuple[np.ndarray, np.ndarray]:
        """(cfg, res) for :meth:`solve_trim` with ``solver``'s constants (set-up time)."""
        cfg = np.zeros(_N_CFG)
        cfg[:] = (delta_limit, solver.u_min, solver.u_max,
                  solver.tolerance, solver.max_iterations, solver.min_relaxation,
                  solver.patience, solver._min_du)
        return cfg, np.zeros(_N_RES)

    def solve_trim(self, solver, cfg: np.ndarray, res: np.ndarray, y_lim: float, a0: float,
                   b0: float, c0: float, speed: float, u_start: float, u_safe: float) -> float:
        """``solver.solve`` with Δ̂ = clip(this network at (y_lim, 0, u, U), delta_limit), in
        one compiled call (same arithmetic, bit-identical); the status goes into ``solver``."""
        qf, q8, q32, q16, qd, shift1, out_scale = self._q
        ob, od = self._o
        _solve_trim(self._xs, self._x0, qf, q8, q32, q16, qd, shift1, out_scale,
                    self._has_prior, ob, od, self._has_online, self._lims, cfg, res, y_lim, a0,
                    b0, c0, speed, u_start, u_safe)
        u = float(res[0])
        solver.u_lim = u
        solver.converged = bool(res[1] != 0.0)
        solver.status = int(res[2])
        solver.iterations = int(res[3])
        solver.residual = float(res[4])
        solver.slope = float(res[5])
        solver.relaxation = float(res[6])
        if res[7] != 0.0:
            solver.failures += 1
        return u

    def forward(self, x: np.ndarray) -> float:
        qf, q8, q32, q16, qd, shift1, out_scale = self._q
        ob, od = self._o
        return _model_error(x, self._x0, qf, q8, q32, q16, qd, shift1, out_scale,
                            self._has_prior, ob, od, self._has_online, self._lims, self._parts,
                            0, 0.0, 0.0)

    def predict(self, x: np.ndarray) -> float:
        qf, q8, q32, q16, qd, shift1, out_scale = self._q
        ob, od = self._o
        return _model_error(x, self._x0, qf, q8, q32, q16, qd, shift1, out_scale,
                            self._has_prior, ob, od, self._has_online, self._lims, self._parts,
                            1, 0.0, 0.0)

    def step(self, x: np.ndarray, xi: float, dt: float) -> float:
        qf, q8, q32, q16, qd, shift1, out_scale = self._q
        ob, od = self._o
        return _model_error(x, self._x0, qf, q8, q32, q16, qd, shift1, out_scale,
                            self._has_prior, ob, od, self._has_online, self._lims, self._parts,
                            2, xi, dt)


def _schedule(model: dict, channel: str) -> SpeedSchedule:
    rows = model[channel]
    cols = {k: [r[k] for r in rows] for k in ("a0", "a1", "b0", "c0")}
    return SpeedSchedule([s * KNOT for s in model["speed_kn"]], cols)


def _shared_schedule(model: dict) -> SpeedSchedule:
    """One schedule of all three channels' models (columns ``<channel>_a0`` …): the channels
    are scheduled on the same speed, so it is interpolated once per tick, not once per
    channel."""
    cols = {f"{ch}_{k}": [r[k] for r in model[ch]]
            for ch in ("depth", "pitch", "speed") for k in ("a0", "a1", "b0", "c0")}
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
        best = 0                     # the row whose deep boundary is deepest (first of ties)
        for i in range(len(self._zmax)):
            if self._zmax[i] > self._zmax[best]:
                best = i
        self._sl_deepest = self._speeds[best]
        self._sl_margin = math.nan   # _speed_limits' thresholds z_max − margin, made on first use
        self._sl_th: tuple[float, ...] = ()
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

        self.model_schedule = _shared_schedule(model)

        def limit(channel):
            return c[f"{channel}_prior_limit"] + c[f"{channel}_delta_limit"]

        self.depth = LimitParameterEstimator(
            self.model_schedule, columns="depth_", relative_degree=2, gain_y=c["depth_gain_y"],
            gain_rate=c["depth_gain_rate"], rate_weight=c["depth_rate_weight"],
            u_min=0.0, u_max=c["depth_order_max_m"], delta_limit=limit("depth"),
            network=net("depth", [150.0, 0.0, 150.0, 5.0], [100.0, 1.0, 100.0, 5.0]),
            learn=learn, tolerance=c["depth_tolerance_m"], max_iterations=c["max_iterations"])
        self.pitch = LimitParameterEstimator(
            self.model_schedule, columns="pitch_", relative_degree=2, gain_y=c["pitch_gain_y"],
            gain_rate=c["pitch_gain_rate"], rate_weight=c["pitch_rate_weight"],
            u_min=-c["pitch_cmd_range_rad"], u_max=c["pitch_cmd_range_rad"],
            delta_limit=limit("pitch"),
            network=net("pitch", [0.0, 0.0, 0.0, 5.0], [0.3, 0.05, 0.3, 5.0]), learn=learn,
            tolerance=c["pitch_tolerance_rad"], max_iterations=c["max_iterations"])
        self.speed = LimitParameterEstimator(
            self.model_schedule, columns="speed_", relative_degree=1, gain_y=c["speed_gain_y"],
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
        self.override = OverrideProcedure(OverrideConfig(
            c["override_confirm_min_s"], c["override_confirm_window_s"], c["override_duration_s"]))
        self._hard = (c["hard_depth_min_m"], c["hard_depth_max_m"], c["hard_pitch_max_rad"],
                      c["hard_speed_max_mps"])
        self.status = np.zeros(len(STATUS_FIELDS))
        self._tick = 0
        self._depth_hi = self._depth_lo = 0.0
        self._pitch_hi = self._pitch_lo = 0.0
        self._speed_hi = self._speed_lo = 0.0
        self._speed_up = self._speed_down = 0.0      # smoothed dynamic-trim corrections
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
        self.override.tick(now_s)
        self.depth.update(z, zd, self.depth_limiter.command, u, dt)
        self.pitch.update(th, q, self.pitch_limiter.command, u, dt)
        self.speed.update(u, math.nan, self.speed_limiter.command, u, dt)
        self.boundary.at(u)
        self.status[16] = self.boundary.values[0]
        self.status[17] = self.boundary.values[1]

    def _speed_limits(self, z: float) -> tuple[float, float]:
        """Speeds whose deep boundary lies at or below z: [lo, hi] around the present speed.

        The table's speeds increase strictly, so lo and hi are the speeds of the first and the
        last row with z_max − margin ≥ z (thresholds precomputed: the same floats); hi is moved
        down by ``speed_margin_mps`` where it is a boundary of the table's envelope (the deep
        boundary can fall steeply above it: jam to rise at speed).
        """
        margin = self.cfg["depth_margin_m"]
        if margin != self._sl_margin:
            self._sl_margin = margin
            self._sl_th = tuple(zm - margin for zm in self._zmax)
        th = self._sl_th
        sp = self._speeds
        n = len(th)
        i = 0
        while i < n and not th[i] >= z:
            i += 1
        if i == n:       # nowhere safe at this depth: hold the speed whose boundary is deepest
            v = self._sl_deepest
            return v, v
        k = n - 1
        while not th[k] >= z:
            k -= 1
        lo = sp[i]
        hi = sp[k]
        if hi >= sp[-1]:
            hi = self.cfg["speed_order_max_mps"]
        else:
            hi -= self.cfg["speed_margin_mps"]
        if lo <= sp[0]:
            lo = 0.0
        if lo > hi:
            lo = hi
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
            # the dynamic-trim correction of the table's speed limits, smoothed: the speed loop
            # is slow (a₀ ≈ −0.05/s), so Δ̂ reaches the solution magnified by 1/|a₀| (a
            # 0.025 m/s² swing is 1 kn); never beyond the limit (the loop settles on its order)
            k = min(1.0, 3.0 * dt / self.cfg["speed_trim_filter_s"])
            up = min(self.speed.upper_limit_command(hi, hi) - hi, 0.0)
            down = max(self.speed.lower_limit_command(lo, lo) - lo, 0.0) if lo > 0.0 else 0.0
            self._speed_up += k * (up - self._speed_up)
            self._speed_down += k * (down - self._speed_down)
            self._speed_hi = hi + self._speed_up
            self._speed_lo = lo + self._speed_down if lo > 0.0 else 0.0
        u_hi, u_lo = self._speed_hi, self._speed_lo
        if self.override.state == ENGAGED:
            u_hi, u_lo = self._hard[3], 0.0
        cmd = self.speed_limiter.update(order_mps, u_lo, max(u_hi, u_lo), dt)
        s = self.status
        s[9], s[10] = self._speed_hi, self._speed_lo
        s[11] = self.speed_limiter.margin
        s[12] = self.speed.dynamic_trim()
        s[22], s[23] = order_mps, cmd
        return cmd

    def limit_depth(self, order_m: float, z: float, u: float, dt: float) -> float:
        b = self.boundary.values
        z_hi = b[0] - self.cfg["depth_margin_m"]
        z_lo = b[1] + self.cfg["depth_shallow_margin_m"]
        if z_hi < z_lo:
            z_hi = z_lo
        if self._due(0):
            beyond = self.cfg["depth_cmd_beyond_limit_m"]
            self._depth_hi = min(self.depth.upper_limit_command(z_hi, z_hi), z_hi + beyond)
            self._depth_lo = max(self.depth.lower_limit_command(z_lo, z_lo), z_lo - beyond)
        u_hi, u_lo = self._depth_hi, self._depth_lo
        if self.override.state == ENGAGED:
            u_hi, u_lo = self._hard[1], self._hard[0]
        cmd = self.depth_limiter.update(order_m, u_lo, max(u_hi, u_lo), dt)
        s = self.status
        s[1], s[2] = self._depth_hi, self._depth_lo
        s[3] = z_hi - z
        s[4] = self.depth.dynamic_trim()
        s[18], s[19] = order_m, cmd
        return cmd

    def guard_pitch_order(self, order_rad: float, z: float) -> float:
        """A pitch order replaces the depth loop, but the depth limits still hold: within
        ``pitch_order_depth_band_m`` of the deep (shallow) limit the bow-down (bow-up) part of
        the order fades out linearly, and beyond the limit the guard asks for the opposite
        angle. The limits are the soft ones, or the hard ones with the override engaged."""
        c = self.cfg
        if self.override.state == ENGAGED:
            z_lo, z_hi = self._hard[0], self._hard[1]
        else:
            b = self.boundary.values
            z_hi = b[0] - c["depth_margin_m"]
            z_lo = b[1] + c["depth_shallow_margin_m"]
        pmax, band = c["pitch_max_rad"], c["pitch_order_depth_band_m"]
        lo = -pmax * (z_hi - z) / band
        hi = pmax * (z - z_lo) / band
        lo = min(max(lo, -pmax), pmax)
        hi = min(max(hi, -pmax), pmax)
        if lo > hi:
            lo = hi = 0.5 * (lo + hi)
        if not math.isfinite(order_rad):
            return 0.5 * (lo + hi) if math.isfinite(lo + hi) else 0.0
        return min(max(order_rad, lo), hi)

    def limit_pitch(self, cmd_rad: float, th: float, u: float, dt: float) -> float:
        lim = self.cfg["pitch_max_rad"] - self.cfg["pitch_margin_rad"]
        if self._due(1):
            self._pitch_hi = self.pitch.upper_limit_command(lim, lim)
            self._pitch_lo = self.pitch.lower_limit_command(-lim, -lim)
        u_hi, u_lo = self._pitch_hi, self._pitch_lo
        if self.override.state == ENGAGED:
            u_hi, u_lo = self._hard[2], -self._hard[2]
        out = self.pitch_limiter.update(cmd_rad, u_lo, max(u_hi, u_lo), dt)
        s = self.status
        s[5], s[6] = self._pitch_hi, self._pitch_lo
        s[7] = self.cfg["pitch_max_rad"] - abs(th)
        s[8] = self.pitch.dynamic_trim()
        s[20], s[21] = cmd_rad, out
        dl, pl, sl = self.depth_limiter, self.pitch_limiter, self.speed_limiter
        bits = 0
        if dl.active:
            bits |= 1 if dl.side > 0 else 2
        if pl.active:
            bits |= 4 if pl.side > 0 else 8
        if sl.active:
            bits |= 16 if sl.side > 0 else 32
        if self.override.state == ENGAGED:
            bits |= ACTIVE_OVERRIDE
        s[0] = bits
        du, dlo = self.depth.upper, self.depth.lower
        pu, plo = self.pitch.upper, self.pitch.lower
        su, slo = self.speed.upper, self.speed.lower
        conv = 0
        if du.converged and dlo.converged:
            conv |= 1
        if pu.converged and plo.converged:
            conv |= 2
        if su.converged and slo.converged:
            conv |= 4
        s[13] = conv
        s[14] = (du.iterations + dlo.iterations + pu.iterations + plo.iterations
                 + su.iterations + slo.iterations)
        s[15] = dl.interventions + pl.interventions + sl.interventions
        return out

    def interventions(self) -> int:
        return int(self.status[15])


def build_eps(vehicle: str = "suboff70", dt: float = 0.05, **kw) -> Eps:
    """The EPS the firmware process builds when a scenario says ``eps = true``."""
    return Eps(vehicle, dt, **kw)
