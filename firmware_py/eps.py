"""Envelope protection: estimate → dynamic trim → command limits, per limit parameter.

Three channels, as in the paper: **speed** (limits the speed order), **depth** (limits the depth
order) and **pitch** (limits the pitch command the depth loop asks of the pitch loop). For each:

* limits from the SOE table at the present speed (deep boundary z_max(U), shallow boundary
  z_min(U)); the speed limits at the present depth are the speeds whose boundary lies below it;
* an :mod:`estimator` — linear approximation of the closed loop + linear compensator + model
  error Δ̂ (:mod:`model_error`: quantised prior Δ̂₀ + online network Δ̂₁);
* the dynamic-trim solves (:mod:`dynamic_trim`) for the orders at which the parameter would
  settle on its limits, one channel per tick in turn (all three on the first);
* a :mod:`limiter` clamping the order to those commands with rate limit and hysteresis.

The EPS is a parameter record :data:`PARAMS` (filled once by :func:`load_params` from
``eps_<vehicle>.toml``, ``eps_model_<vehicle>.json``, the prior weights files and the SOE table)
and a state record :data:`STATE`, whose ``status`` is the :data:`~signals.EPS_STATUS` group by
name, with :class:`~signals.EpsLimit` and :class:`~signals.EpsChannel` bits. The firmware's tick
calls, in this order: :func:`measure` (which primes the EPS with :func:`reset` on its first
call), :func:`limit_speed`, :func:`limit_depth`, :func:`guard_pitch_order` (under a pitch order)
and :func:`limit_pitch` (which writes the status bits); all are kernels taking ``(s, p, …)``,
the state and parameter record views. They allocate nothing and never raise.

The SOE-derived limits are *soft*: with the operator's override engaged (:mod:`override`,
:func:`override_request` outside the tick) the limiters hold only the *hard* limits of the
configuration (test depth, ±30° pitch, the speed range) and the status carries
``EpsLimit.OVERRIDE``; the soft limits are still computed and reported.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np

from subeps.firmware_py import dynamic_trim, estimator, limiter, model_error, network, override
from subeps.firmware_py.arith import clip, lerp_table
from subeps.firmware_py.quantised import QuantisedNetwork
from subeps.firmware_py.record import F, ParameterError, Record, fill, kernel
from subeps.firmware_py.signals import (
    CHANNEL_DEPTH,
    CHANNEL_PITCH,
    CHANNEL_SPEED,
    EPS_STATUS,
    KNOT_MPS,
    LIMIT_DEPTH_HI,
    LIMIT_DEPTH_LO,
    LIMIT_OVERRIDE,
    LIMIT_PITCH_HI,
    LIMIT_PITCH_LO,
    LIMIT_SPEED_HI,
    LIMIT_SPEED_LO,
    OVERRIDE_ENGAGED,
)
from subeps.firmware_py.weights import WeightsFileError, load_weights

DATA_DIR = Path(__file__).with_name("data")
CHANNELS = ("depth", "pitch", "speed")
MAX_SOE_ROWS = 64
_DEPTH, _PITCH, _SPEED = 0, 1, 2          # round-robin slots (tick % 3)

STATUS = Record("eps_status", tuple(F(g.name, g.unit, g.doc, g.dtype)
                                    for g in EPS_STATUS.signals), EPS_STATUS.doc)
"""The status as a record type: the fields of :data:`~signals.EPS_STATUS`, in its order."""

_LIMITS = (
    F("pitch_max_rad", "rad", "operational pitch limit", lo=1e-3, hi=1.5),
    F("pitch_cmd_range_rad", "rad", "pitch commands are confined to ±this", lo=1e-3, hi=1.5),
    F("pitch_order_depth_band_m", "m", "a pitch order fades out within this of a depth limit",
      lo=1e-3),
    F("pitch_margin_rad", "rad", "pitch limit command inside the pitch limit by this", lo=0.0),
    F("depth_margin_m", "m", "deep limit above the SOE's deep boundary by this"),
    F("depth_shallow_margin_m", "m", "shallow limit below the SOE's shallow boundary by this"),
    F("depth_cmd_beyond_limit_m", "m", "how far a depth limit command may lie beyond the limit",
      lo=0.0),
    F("depth_order_max_m", "m", "depth orders are confined to [0, this]", lo=1e-3),
    F("speed_order_max_mps", "m/s", "speed orders are confined to [0, this]", lo=1e-3),
    F("speed_margin_mps", "m/s", "upper speed limit below the table's fastest safe speed",
      lo=0.0),
    F("speed_trim_filter_s", "s", "time constant of the speed limits' trim correction",
      lo=1e-3),
    F("hard_depth_min_m", "m", "hard shallow depth limit"),
    F("hard_depth_max_m", "m", "hard deep depth limit"),
    F("hard_pitch_max_rad", "rad", "hard pitch limit", lo=1e-3, hi=1.5),
    F("hard_speed_max_mps", "m/s", "hard speed limit", lo=0.0),
)

PARAMS = Record("eps_params", (
    F("dt_s", "s", "tick period the EPS was configured for (the kernels take each tick's dt)"),
    F("n_soe", "", "rows of the SOE table in use", "i8", init=1),
    F("soe_speed_mps", "m/s", "SOE table speeds (increasing)", shape=(MAX_SOE_ROWS,)),
    F("soe_z_max_m", "m", "deep boundary at each speed (−1: no safe depth)",
      shape=(MAX_SOE_ROWS,)),
    F("soe_z_min_m", "m", "shallow boundary at each speed", shape=(MAX_SOE_ROWS,)),
    *_LIMITS,
    *(F(ch, "", f"{ch} estimator", estimator.PARAMS) for ch in CHANNELS),
    *(F(f"{ch}_limiter", "", f"{ch} order limiter", limiter.PARAMS) for ch in CHANNELS),
    F("override", "", "override procedure timing", override.PARAMS),
), "Everything the EPS of one vehicle is configured with.")

STATE = Record("eps_state", (
    F("primed", "", "the first measurement has been taken", "?"),
    F("tick", "", "measurements since priming (the round robin's clock)", "i8"),
    F("boundary_speed_mps", "m/s", "last finite speed (the SOE boundary is read at it)",
      init=math.nan),
    F("z_max_m", "m", "SOE deep boundary at that speed"),
    F("z_min_m", "m", "SOE shallow boundary at that speed"),
    *(F(ch, "", f"{ch} estimator", estimator.STATE) for ch in CHANNELS),
    *(F(f"{ch}_limiter", "", f"{ch} order limiter", limiter.STATE) for ch in CHANNELS),
    F("override", "", "override procedure", override.STATE),
    F("depth_hi_m", "m", "deep depth limit command in force"),
    F("depth_lo_m", "m", "shallow depth limit command in force"),
    F("pitch_hi_rad", "rad", "bow-up pitch limit command in force"),
    F("pitch_lo_rad", "rad", "bow-down pitch limit command in force"),
    F("speed_hi_mps", "m/s", "upper speed limit command in force"),
    F("speed_lo_mps", "m/s", "lower speed limit command in force"),
    F("speed_up_mps", "m/s", "smoothed dynamic-trim correction of the upper speed limit"),
    F("speed_down_mps", "m/s", "smoothed dynamic-trim correction of the lower speed limit"),
    F("converged", "", "EpsChannel bits: the channel's last limit refresh converged", "i8"),
    F("iterations", "", "largest fixed-point iteration count of this tick's solves", "i8"),
    F("status", "", "what the EPS is doing this tick (signals.EPS_STATUS)", STATUS),
), "State of the EPS of one vehicle.")


# --------------------------------------------------------------------------- kernels
@kernel
def _min(a: float, b: float) -> float:
    """Python's ``min(a, b)``: b only if b < a (so a NaN ``a`` is kept)."""
    return b if b < a else a


@kernel
def _max(a: float, b: float) -> float:
    """Python's ``max(a, b)``: b only if b > a."""
    return b if b > a else a


@kernel
def _engaged(s) -> bool:
    return s.override.state == OVERRIDE_ENGAGED


@kernel
def _due(s, slot: int) -> bool:
    """Round robin: each tick re-solves one channel's limits (all three on the first).

    Limits move with speed and Δ̂, both slow against the tick: refreshing each channel at a
    third of the tick rate bounds the worst tick to one channel's two solves.
    """
    return s.tick <= 1 or s.tick % 3 == slot


@kernel
def _solved(s, channel: int, ok: bool, iterations: int) -> None:
    """Record a channel's limit refresh: its convergence bit and the tick's iteration count."""
    s.converged = (s.converged | channel) if ok else (s.converged & ~channel)
    if iterations > s.iterations:
        s.iterations = iterations


@kernel
def reset(s, p, z: float, zd: float, th: float, q: float, u: float) -> None:
    """Start from the present measurement: estimates on it, the online networks at their
    initial weights, the depth and speed limiters' commands at the present depth and speed
    (the pitch limiter's at level), all three channels solved on the next tick. Counters and
    the override are kept. :func:`measure` calls it on its first tick."""
    estimator.reset(s.depth, p.depth, z, zd)
    estimator.reset(s.pitch, p.pitch, th, q)
    estimator.reset(s.speed, p.speed, u, 0.0)
    limiter.reset(s.depth_limiter, p.depth_limiter, z)
    limiter.reset(s.pitch_limiter, p.pitch_limiter, 0.0)
    limiter.reset(s.speed_limiter, p.speed_limiter, u)
    s.depth.command = z
    s.pitch.command = 0.0
    s.speed.command = u
    s.tick = 0
    s.primed = True


@kernel
def override_tick(s, p, now_s: float) -> None:
    """Expiry of an engaged override or an unused arm (:func:`measure` runs it too)."""
    override.tick(s.override, p.override, now_s)


@kernel
def measure(s, p, now_s: float, z: float, zd: float, th: float, q: float, u: float,
            dt: float) -> None:
    """Feed the estimators this tick's measurements (their orders are last tick's commands)
    and read the SOE boundary at the present speed."""
    if not s.primed:
        reset(s, p, z, zd, th, q, u)
    s.tick += 1
    s.iterations = 0
    override.tick(s.override, p.override, now_s)
    estimator.update(s.depth, p.depth, z, zd, s.depth_limiter.command, u, dt)
    estimator.update(s.pitch, p.pitch, th, q, s.pitch_limiter.command, u, dt)
    estimator.update(s.speed, p.speed, u, math.nan, s.speed_limiter.command, u, dt)
    if abs(u) < math.inf:
        s.boundary_speed_mps = u
    s.z_max_m = lerp_table(p.soe_speed_mps, p.soe_z_max_m, p.n_soe, s.boundary_speed_mps)
    s.z_min_m = lerp_table(p.soe_speed_mps, p.soe_z_min_m, p.n_soe, s.boundary_speed_mps)
    s.status.z_max_m = s.z_max_m
    s.status.z_min_m = s.z_min_m


@kernel
def speed_limits(s, p, z: float):
    """(lo, hi): the speeds whose deep boundary (less ``depth_margin_m``) lies at or below z,
    around the present speed: the first and the last such row of the table; hi is moved down
    by ``speed_margin_mps`` where it is a boundary of the table's envelope (the deep boundary
    can fall steeply above it: jam to rise at speed); the table's ends mean 0 and the speed
    range. Nowhere safe at this depth: the speed whose boundary is deepest."""
    n = p.n_soe
    sp = p.soe_speed_mps
    zm = p.soe_z_max_m
    margin = p.depth_margin_m
    i = 0
    while i < n and not zm[i] - margin >= z:
        i += 1
    if i == n:
        best = 0
        for k in range(n):
            if zm[k] > zm[best]:
                best = k
        return sp[best], sp[best]
    k = n - 1
    while not zm[k] - margin >= z:
        k -= 1
    lo = sp[i]
    hi = sp[k]
    if hi >= sp[n - 1]:
        hi = p.speed_order_max_mps
    else:
        hi -= p.speed_margin_mps
    if lo <= sp[0]:
        lo = 0.0
    if lo > hi:
        lo = hi
    return lo, hi


@kernel
def limit_speed(s, p, order_mps: float, z: float, u: float, dt: float) -> float:
    """The speed order after limiting."""
    lo, hi = speed_limits(s, p, z)
    if _due(s, _SPEED):
        # the dynamic-trim correction of the table's speed limits, smoothed: the speed loop
        # is slow (a₀ ≈ −0.05/s), so Δ̂ reaches the solution magnified by 1/|a₀| (a
        # 0.025 m/s² swing is 1 kn); never beyond the limit (the loop settles on its order)
        k = _min(1.0, 3.0 * dt / p.speed_trim_filter_s)
        up = _min(estimator.upper_limit_command(s.speed, p.speed, hi, hi) - hi, 0.0)
        n_it = s.speed.upper.iterations
        ok = s.speed.upper.converged
        down = 0.0
        if lo > 0.0:
            down = _max(estimator.lower_limit_command(s.speed, p.speed, lo, lo) - lo, 0.0)
            n_it = _max(n_it, s.speed.lower.iterations)
            ok = ok and s.speed.lower.converged
        _solved(s, CHANNEL_SPEED, ok, n_it)
        s.speed_up_mps += k * (up - s.speed_up_mps)
        s.speed_down_mps += k * (down - s.speed_down_mps)
        s.speed_hi_mps = hi + s.speed_up_mps
        s.speed_lo_mps = lo + s.speed_down_mps if lo > 0.0 else 0.0
    u_hi = s.speed_hi_mps
    u_lo = s.speed_lo_mps
    if _engaged(s):
        u_hi = p.hard_speed_max_mps
        u_lo = 0.0
    cmd = limiter.update(s.speed_limiter, p.speed_limiter, order_mps, u_lo, _max(u_hi, u_lo),
                         dt, False)
    st = s.status
    st.speed_hi_mps = s.speed_hi_mps
    st.speed_lo_mps = s.speed_lo_mps
    st.speed_margin_mps = s.speed_limiter.margin
    st.trim_speed_mps = estimator.predicted_trim(s.speed)
    st.speed_requested_mps = order_mps
    st.speed_limited_mps = cmd
    return cmd


@kernel
def _depth_band(s, p):
    """(z_lo, z_hi): the shallow and deep depth limits at the present speed (soft ones)."""
    return s.z_min_m + p.depth_shallow_margin_m, s.z_max_m - p.depth_margin_m


@kernel
def limit_depth(s, p, order_m: float, z: float, u: float, dt: float) -> float:
    """The depth order after limiting (never beyond the depth limit by more than
    ``depth_cmd_beyond_limit_m``)."""
    z_lo, z_hi = _depth_band(s, p)
    if z_hi < z_lo:
        z_hi = z_lo
    if _due(s, _DEPTH):
        beyond = p.depth_cmd_beyond_limit_m
        s.depth_hi_m = _min(estimator.upper_limit_command(s.depth, p.depth, z_hi, z_hi),
                            z_hi + beyond)
        s.depth_lo_m = _max(estimator.lower_limit_command(s.depth, p.depth, z_lo, z_lo),
                            z_lo - beyond)
        up, lw = s.depth.upper, s.depth.lower
        _solved(s, CHANNEL_DEPTH, up.converged and lw.converged,
                _max(up.iterations, lw.iterations))
    u_hi = s.depth_hi_m
    u_lo = s.depth_lo_m
    if _engaged(s):
        u_hi = p.hard_depth_max_m
        u_lo = p.hard_depth_min_m
    cmd = limiter.update(s.depth_limiter, p.depth_limiter, order_m, u_lo, _max(u_hi, u_lo), dt,
                         False)
    st = s.status
    st.depth_hi_m = s.depth_hi_m
    st.depth_lo_m = s.depth_lo_m
    st.depth_margin_m = z_hi - z
    st.trim_depth_m = estimator.predicted_trim(s.depth)
    st.depth_requested_m = order_m
    st.depth_limited_m = cmd
    return cmd


@kernel
def guard_pitch_order(s, p, order_rad: float, z: float) -> float:
    """A pitch order replaces the depth loop, but the depth limits still hold: within
    ``pitch_order_depth_band_m`` of the deep (shallow) limit the bow-down (bow-up) part of
    the order fades out linearly, and beyond the limit the guard asks for the opposite
    angle. The limits are the soft ones, or the hard ones with the override engaged."""
    if _engaged(s):
        z_lo = p.hard_depth_min_m
        z_hi = p.hard_depth_max_m
    else:
        z_lo, z_hi = _depth_band(s, p)
    pmax = p.pitch_max_rad
    band = p.pitch_order_depth_band_m
    lo = clip(-pmax * (z_hi - z) / band, -pmax, pmax)
    hi = clip(pmax * (z - z_lo) / band, -pmax, pmax)
    if lo > hi:
        lo = hi = 0.5 * (lo + hi)
    if not abs(order_rad) < math.inf:
        return 0.5 * (lo + hi) if abs(lo + hi) < math.inf else 0.0
    return clip(order_rad, lo, hi)


@kernel
def limit_pitch(s, p, cmd_rad: float, th: float, u: float, dt: float) -> float:
    """The pitch command after limiting; then the status bits of the tick (active limits,
    convergence, iterations, interventions)."""
    lim = p.pitch_max_rad - p.pitch_margin_rad
    if _due(s, _PITCH):
        s.pitch_hi_rad = estimator.upper_limit_command(s.pitch, p.pitch, lim, lim)
        s.pitch_lo_rad = estimator.lower_limit_command(s.pitch, p.pitch, -lim, -lim)
        up, lw = s.pitch.upper, s.pitch.lower
        _solved(s, CHANNEL_PITCH, up.converged and lw.converged,
                _max(up.iterations, lw.iterations))
    u_hi = s.pitch_hi_rad
    u_lo = s.pitch_lo_rad
    if _engaged(s):
        u_hi = p.hard_pitch_max_rad
        u_lo = -p.hard_pitch_max_rad
    out = limiter.update(s.pitch_limiter, p.pitch_limiter, cmd_rad, u_lo, _max(u_hi, u_lo), dt,
                         False)
    st = s.status
    st.pitch_hi_rad = s.pitch_hi_rad
    st.pitch_lo_rad = s.pitch_lo_rad
    st.pitch_margin_rad = p.pitch_max_rad - abs(th)
    st.trim_pitch_rad = estimator.predicted_trim(s.pitch)
    st.pitch_requested_rad = cmd_rad
    st.pitch_limited_rad = out
    dl, pl, sl = s.depth_limiter, s.pitch_limiter, s.speed_limiter
    bits = 0
    if sl.active:
        bits |= LIMIT_SPEED_HI if sl.side > 0 else LIMIT_SPEED_LO
    if dl.active:
        bits |= LIMIT_DEPTH_HI if dl.side > 0 else LIMIT_DEPTH_LO
    if pl.active:
        bits |= LIMIT_PITCH_HI if pl.side > 0 else LIMIT_PITCH_LO
    if _engaged(s):
        bits |= LIMIT_OVERRIDE
    st.active_limits = bits
    st.converged = s.converged
    st.iterations = s.iterations
    st.interventions = dl.interventions + pl.interventions + sl.interventions
    return out


def override_request(s, p, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
    """An operator's override request (outside the tick) on the EPS record views (or their
    1-element arrays): (MAV_RESULT, event text). See :mod:`override`."""
    if isinstance(s, np.ndarray):
        s, p = s[0], p[0]
    return override.request(s["override"], p["override"], kind, now_s, authenticated)


# --------------------------------------------------------------------------- loading
def load_soe_table(vehicle: str = "suboff70", path: str | Path | None = None) -> dict:
    """The SOE table built by ``subeps soe``: speed_kn, z_max_m (None → −1: no safe depth) and
    z_min_m (None → 0) lists, and the path read."""
    p = Path(path) if path else DATA_DIR / "soe" / f"{vehicle}.json"
    d = json.loads(p.read_text())
    return {"path": str(p), "speed_kn": d["speed_kn"],
            "z_max_m": [-1.0 if z is None else z for z in d["z_max_m"]],
            "z_min_m": [0.0 if z is None else z for z in d["z_min_m"]]}


def _table(doc: dict, key: str, file: str, keys: set[str] | None = None) -> dict:
    t = doc.get(key)
    if not isinstance(t, dict):
        raise ParameterError(f"{file}: missing table [{key}]")
    if keys is not None and set(t) != keys:
        raise ParameterError(f"{file}: [{key}]: unknown keys {sorted(set(t) - keys)}, "
                             f"missing keys {sorted(keys - set(t))}")
    return t


def _integer(v, file: str, key: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise ParameterError(f"{file}: {key} = {v!r}: expected an integer in [{lo}, {hi}]")
    return v


def _row(v, n: int, file: str, key: str, increasing: bool = False) -> np.ndarray:
    """``n`` finite numbers (strictly increasing if asked)."""
    try:
        a = np.array(v, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{file}: {key}: expected {n} numbers ({exc})") from exc
    if a.shape != (n,) or not np.all(np.isfinite(a)) or any(isinstance(x, bool) for x in v):
        raise ParameterError(f"{file}: {key}: expected {n} finite numbers, got {v!r}")
    if increasing and np.any(np.diff(a) <= 0.0):
        raise ParameterError(f"{file}: {key}: must increase strictly, got {v!r}")
    return a


def _load_soe(p, vehicle: str, path) -> None:
    try:
        soe = load_soe_table(vehicle, path)
        file = soe["path"]
        n = len(soe["speed_kn"])
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ParameterError(f"SOE table of {vehicle} ({path or 'default'}): cannot read: "
                             f"{exc!r}") from exc
    if not 1 <= n <= MAX_SOE_ROWS:
        raise ParameterError(f"{file}: speed_kn: 1 to {MAX_SOE_ROWS} rows, got {n}")
    p["n_soe"] = n
    p["soe_speed_mps"][:n] = _row(soe["speed_kn"], n, file, "speed_kn", True) * KNOT_MPS
    p["soe_z_max_m"][:n] = _row(soe["z_max_m"], n, file, "z_max_m")
    p["soe_z_min_m"][:n] = _row(soe["z_min_m"], n, file, "z_min_m")


def _load_model(pe, model: dict, channel: str, file: str) -> None:
    try:
        speeds = model["speed_kn"]
        rows = model[channel]
        n = len(speeds)
        cols = {k: [r[k] for r in rows] for k in ("a0", "a1", "b0", "c0")}
    except (KeyError, TypeError) as exc:
        raise ParameterError(f"{file}: {channel}: missing or malformed {exc!r}") from exc
    if not 1 <= n <= estimator.MAX_ROWS or len(rows) != n:
        raise ParameterError(f"{file}: {channel}: need one row per speed_kn entry "
                             f"(1 to {estimator.MAX_ROWS}), got {len(rows)} for {n}")
    pe["n_rows"] = n
    pe["speed_mps"][:n] = _row(speeds, n, file, "speed_kn", True) * KNOT_MPS
    for k, v in cols.items():
        pe[k][:n] = _row(v, n, file, f"{channel}.{k}")


def load_params(p, vehicle: str = "suboff70", dt: float = 0.05, *,
                soe_path: str | Path | None = None, config_path: str | Path | None = None,
                prior: bool | None = None, learn: bool = True) -> None:
    """Fill the EPS parameter record view ``p`` (or its 1-element array) for ``vehicle``.

    From ``eps_<vehicle>.toml`` (or ``config_path``), ``eps_model_<vehicle>.json``, the prior
    weights files ``nn_<vehicle>_<channel>.json`` (checksums verified) and the SOE table (or
    ``soe_path``). ``prior``: use the quantised priors Δ̂₀ (None: the file's ``nn_prior``);
    ``learn``: the online parts Δ̂₁ learn. Anything missing or malformed raises
    :class:`~record.ParameterError` (or :class:`~weights.WeightsFileError`) naming the file
    and the key: the firmware does not start without its EPS.
    """
    if isinstance(p, np.ndarray):
        p = p[0]
    cfg_path = Path(config_path) if config_path else DATA_DIR / f"eps_{vehicle}.toml"
    file = str(cfg_path)
    try:
        cfg = tomllib.loads(cfg_path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"{file}: cannot read: {exc}") from exc
    top = {"source", "nn_prior", "limits", "solver", "online_network", "override", *CHANNELS}
    if set(cfg) != top:
        raise ParameterError(f"{file}: unknown keys {sorted(set(cfg) - top)}, "
                             f"missing keys {sorted(top - set(cfg))}")
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ParameterError(f"eps: dt = {dt!r}: must be a positive number of seconds")
    PARAMS.initialise(p)
    p["dt_s"] = dt
    fill(PARAMS, p, _table(cfg, "limits", file), file, "limits.", skip=("dt_s", "n_soe"))
    if not 0.0 <= p["pitch_margin_rad"] < p["pitch_max_rad"] <= p["pitch_cmd_range_rad"]:
        raise ParameterError(f"{file}: limits: need 0 ≤ pitch_margin_rad < pitch_max_rad ≤ "
                             "pitch_cmd_range_rad")
    if not p["hard_depth_min_m"] < p["hard_depth_max_m"]:
        raise ParameterError(f"{file}: limits: need hard_depth_min_m < hard_depth_max_m")
    use_prior = cfg["nn_prior"] if prior is None else prior
    if not isinstance(use_prior, bool):
        raise ParameterError(f"{file}: nn_prior = {use_prior!r}: expected true or false")

    solver = dict(_table(cfg, "solver", file, {"max_iterations", "min_relaxation", "patience"}))
    _integer(solver["max_iterations"], file, "solver.max_iterations", 1, 1000)
    _integer(solver["patience"], file, "solver.patience", 1, 1000)
    keys = {"hidden", "gamma_w", "gamma_v", "kappa", "w_max", "v_max", "bias_v", "bias_w",
            "init_scale", "taylor_term", "seed"}
    nn = _table(cfg, "online_network", file, keys)
    hidden = _integer(nn["hidden"], file, "online_network.hidden", 1, network.MAX_HIDDEN)
    seed = _integer(nn["seed"], file, "online_network.seed", 0, 2**63 - 1)
    if not isinstance(nn["taylor_term"], bool):
        raise ParameterError(f"{file}: online_network.taylor_term: expected true or false")
    for k in keys - {"hidden", "seed", "taylor_term"}:
        v = nn[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ParameterError(f"{file}: online_network.{k} = {v!r}: expected a number")

    model_file = DATA_DIR / f"eps_model_{vehicle}.json"
    try:
        model = json.loads(model_file.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ParameterError(f"{model_file}: cannot read: {exc}") from exc

    ranges = {"depth": (0.0, float(p["depth_order_max_m"])),
              "pitch": (-float(p["pitch_cmd_range_rad"]), float(p["pitch_cmd_range_rad"])),
              "speed": (0.0, float(p["speed_order_max_mps"]))}
    channel_keys = {"gain_y", "gain_rate", "rate_weight", "online_limit", "prior_limit",
                    "tolerance", "input_offset", "input_scale", "limiter"}
    for ch in CHANNELS:
        t = _table(cfg, ch, file, channel_keys)
        pe = p[ch]
        fill(estimator.PARAMS, pe, {k: t[k] for k in ("gain_y", "gain_rate", "rate_weight")},
             file, f"{ch}.", skip=("relative_degree", "delta_limit", "learn", "n_rows"))
        pe["relative_degree"] = 1 if ch == "speed" else 2
        pe["learn"] = bool(learn)
        _load_model(pe, model, ch, str(model_file))
        pm = pe["model"]
        fill(model_error.PARAMS, pm, {k: t[k] for k in ("prior_limit", "online_limit")},
             file, f"{ch}.", skip=("has_prior", "has_online"))
        pe["delta_limit"] = pm["prior_limit"] + pm["online_limit"]
        u_min, u_max = ranges[ch]
        fill(dynamic_trim.PARAMS, pe["solver"],
             {**solver, "tolerance": t["tolerance"]}, file, f"{ch}.", skip=("u_min", "u_max"))
        pe["solver"]["u_min"], pe["solver"]["u_max"] = u_min, u_max
        try:
            network.configure(
                pm["online"], 4, hidden, input_offset=_row(t["input_offset"], 4, file,
                                                           f"{ch}.input_offset"),
                input_scale=_row(t["input_scale"], 4, file, f"{ch}.input_scale"),
                bias_v=nn["bias_v"], bias_w=nn["bias_w"], gamma_w=nn["gamma_w"],
                gamma_v=nn["gamma_v"], kappa=nn["kappa"], w_max=nn["w_max"], v_max=nn["v_max"],
                taylor_term=nn["taylor_term"], seed=seed, init_scale=nn["init_scale"])
        except ValueError as exc:
            raise ParameterError(f"{file}: [online_network] / [{ch}]: {exc}") from exc
        pm["has_online"] = True
        pm["has_prior"] = use_prior
        if use_prior:
            path = DATA_DIR / f"nn_{vehicle}_{ch}.json"
            q = load_weights(path)
            if not isinstance(q, QuantisedNetwork):
                raise WeightsFileError(f"{path}: the firmware's prior must be a quantised network")
            if q.n_inputs != len(model_error.INPUTS):
                raise WeightsFileError(f"{path}: the prior needs inputs "
                                       f"{model_error.INPUTS}, it has {q.n_inputs}")
            pm["prior"] = q.p
        pl = p[f"{ch}_limiter"]
        fill(limiter.PARAMS, pl, _table(t, "limiter", f"{file}: [{ch}]"), file, f"{ch}.limiter.",
             skip=("u_min", "u_max", "hard"))
        pl["u_min"], pl["u_max"], pl["hard"] = u_min, u_max, True
    fill(override.PARAMS, p["override"], _table(cfg, "override", file), file, "override.")
    override.check(p["override"], file)
    _load_soe(p, vehicle, soe_path)


# --------------------------------------------------------------------------- Python front end
class Eps:
    """The EPS of one vehicle with its own records, for tests and tools: the kernels behind
    the same method names (the firmware's tick calls the kernels on its records).

    ``params``/``state`` are the 1-element record arrays, ``p``/``s`` their views; ``status``
    is the status record view (fields of :data:`~signals.EPS_STATUS`).
    """

    def __init__(self, vehicle: str = "suboff70", dt: float = 0.05, **kw):
        self.params = PARAMS.new()
        self.state = STATE.new()
        self.p = self.params[0]
        self.s = self.state[0]
        load_params(self.p, vehicle, dt, **kw)
        self.dt = dt
        _warm_up(self.params)

    @property
    def status(self):
        return self.s["status"]

    def status_dict(self) -> dict:
        return STATUS.as_dict(self.s["status"])

    def reset(self, z: float, zd: float, th: float, q: float, u: float) -> None:
        _reset_a(self.state, self.params, z, zd, th, q, u)

    def measure(self, now_s: float, z: float, zd: float, th: float, q: float, u: float,
                dt: float) -> None:
        _measure_a(self.state, self.params, now_s, z, zd, th, q, u, dt)

    def limit_speed(self, order_mps: float, z: float, u: float, dt: float) -> float:
        return _limit_speed_a(self.state, self.params, order_mps, z, u, dt)

    def limit_depth(self, order_m: float, z: float, u: float, dt: float) -> float:
        return _limit_depth_a(self.state, self.params, order_m, z, u, dt)

    def guard_pitch_order(self, order_rad: float, z: float) -> float:
        return _guard_a(self.state, self.params, order_rad, z)

    def limit_pitch(self, cmd_rad: float, th: float, u: float, dt: float) -> float:
        return _limit_pitch_a(self.state, self.params, cmd_rad, th, u, dt)

    def override_tick(self, now_s: float) -> None:
        _override_tick_a(self.state, self.params, now_s)

    def override_request(self, kind: int, now_s: float, authenticated: bool) -> tuple[int, str]:
        return override_request(self.s, self.p, kind, now_s, authenticated)

    def override_counters(self) -> dict:
        return override.counters(self.s["override"])

    @property
    def override_engaged(self) -> bool:
        return int(self.s["override"]["state"]) == OVERRIDE_ENGAGED

    def interventions(self) -> int:
        return int(self.s["status"]["interventions"])


@kernel
def _reset_a(s, p, z, zd, th, q, u):
    reset(s[0], p[0], z, zd, th, q, u)


@kernel
def _measure_a(s, p, now_s, z, zd, th, q, u, dt):
    measure(s[0], p[0], now_s, z, zd, th, q, u, dt)


@kernel
def _limit_speed_a(s, p, order, z, u, dt):
    return limit_speed(s[0], p[0], order, z, u, dt)


@kernel
def _limit_depth_a(s, p, order, z, u, dt):
    return limit_depth(s[0], p[0], order, z, u, dt)


@kernel
def _guard_a(s, p, order, z):
    return guard_pitch_order(s[0], p[0], order, z)


@kernel
def _limit_pitch_a(s, p, cmd, th, u, dt):
    return limit_pitch(s[0], p[0], cmd, th, u, dt)


@kernel
def _override_tick_a(s, p, now_s):
    override_tick(s[0], p[0], now_s)


def _warm_up(params: np.ndarray) -> None:
    """Compile (or load from the cache) the front end's kernels on scratch records, so that
    the first tick is not a compile and no state changes."""
    s = STATE.new()
    p = params.copy()
    _reset_a(s, p, 100.0, 0.0, 0.0, 0.0, 5.0)
    _measure_a(s, p, 0.0, 100.0, 0.0, 0.0, 0.0, 5.0, 0.05)
    _limit_speed_a(s, p, 5.0, 100.0, 5.0, 0.05)
    _limit_depth_a(s, p, 100.0, 100.0, 5.0, 0.05)
    _guard_a(s, p, 0.0, 100.0)
    _limit_pitch_a(s, p, 0.0, 0.0, 5.0, 0.05)
    _override_tick_a(s, p, 0.0)
