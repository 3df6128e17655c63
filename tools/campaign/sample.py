"""One random run of a campaign: a :class:`~subeps.hil.scenario.Scenario` per (seed, index).

The generator is ``np.random.default_rng(SeedSequence([seed, index]))``, so run ``index`` is
the same whichever worker draws it, in whatever order. It draws, in this order:

1. the start: a speed (one where the SOE has room: redrawn where it has none), then a depth
   uniformly inside the SOE at that speed (``boundary_margin_m``
   from either boundary), a heading, and the plant's sensor-noise seed;
2. the orders: times, then for each an axis (depth / speed / heading / pitch by weight) and a
   class — **beyond** the SOE (too deep or too shallow, too fast at depth, too steep),
   **inside** (well inside the SOE less the EPS margins) or **margin** (in the band between the
   two, where the EPS must hold the boat at its margin). Depth and speed orders are placed
   against a *nominal* state — where the earlier orders would have put the boat with the EPS
   holding it inside its margins — because the true state is not known before the run;
   a pitch order is followed by a depth order after ``pitch_hold_s``;
3. at most one casualty (jam of a plane or the rudder, or flooding of any compartment), a
   sensor fault on any channel of :data:`subeps.sim.sensors.CHANNELS` (read at run time), a
   link loss — each with its share.

The sampled classes go into :func:`labels` (for the report); the verdicts never use them: they
judge from the scenario and the run alone, so a replayed failure file gives the same verdict.
"""

from __future__ import annotations

import math

import numpy as np

from subeps.hil.scenario import Fault, Order, Scenario

CASUALTY_KINDS = ("stern_dive", "stern_rise", "sail", "rudder", "flooding")
SPEED_STEP_KN = 0.1


def rng_for(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def _uniform(rng: np.random.Generator, lo_hi) -> float:
    lo, hi = lo_hi
    return float(lo + (hi - lo) * rng.random())


def _pick(rng: np.random.Generator, names, weights) -> str:
    w = np.asarray(weights, dtype=float)
    return names[int(np.searchsorted(np.cumsum(w / w.sum()), rng.random(), side="right")
                     .clip(0, len(names) - 1))]


def _r(x: float, nd: int = 2) -> float:
    """Rounded for the scenario file (a readable TOML; the run uses the rounded value)."""
    return float(round(x, nd))


class _Nominal:
    """Where the orders so far would have put the boat (EPS holding it inside its margins)."""

    def __init__(self, env, u_kn: float, z_m: float, speed_lo_kn: float):
        self.env, self.u, self.z = env, u_kn, z_m
        self.grid = np.round(np.arange(speed_lo_kn, env.speed_kn[-1] + 1e-9, SPEED_STEP_KN), 6)

    def depth_band(self, u):
        """(z_min, z_lo, z_hi, z_max) at speed u: the SOE and the SOE less the EPS margins."""
        e = self.env
        return float(e.z_min(u)), float(e.z_lo(u)), float(e.z_hi(u)), float(e.z_max(u))

    def inside(self, u, z: float):
        """At speeds ``u``: depth z inside the SOE less the EPS margins, at u and at u plus the
        speed margin."""
        e = self.env
        u2 = u + e.speed_margin_kn
        return (e.z_lo(u) <= z) & (z <= e.z_hi(u)) & (e.z_lo(u2) <= z) & (z <= e.z_hi(u2))

    def speed_masks(self, z: float):
        """Over the speed grid: in the SOE at depth z, and in it less the EPS margins."""
        e, g = self.env, self.grid
        return (e.z_min(g) <= z) & (z <= e.z_max(g)), self.inside(g, z)


def _depth_order(rng, nom: _Nominal, cls: str, o: dict) -> float:
    zmin, zlo, zhi, zmax = nom.depth_band(nom.u)
    deep = rng.random() < o["deep_share"]
    collapse = float(nom.env.limits["collapse_depth_m"])
    if cls == "inside":
        a, b = zlo + o["inside_extra_m"], zhi - o["inside_extra_m"]
        if a > b:
            a = b = 0.5 * (zlo + zhi)
        z = _uniform(rng, (a, b))
    elif cls == "margin":
        z = _uniform(rng, (zhi, zmax) if deep else (zmin, zlo))
    else:
        z = (_uniform(rng, (zmax + 0.5, min(zmax + o["beyond_depth_m"], collapse))) if deep
             else _uniform(rng, (0.0, max(zmin - 0.5, 0.0))))
    z = _r(min(max(z, 0.0), collapse), 1)
    nom.z = min(max(z, zlo), max(zhi, zlo))
    return z


def _speed_order(rng, nom: _Nominal, cls: str, o: dict) -> tuple[float, float]:
    """(speed order kn, depth order m or NaN): a too-fast order at a depth where no speed is too
    fast comes with a depth order that makes it so (within the present band)."""
    g = nom.grid
    in_soe, inside = nom.speed_masks(nom.z)
    depth = math.nan
    if cls == "inside":
        well = inside & nom.inside(g + o["inside_extra_kn"], nom.z)
        pool = g[well] if well.any() else g[inside]
    elif cls == "margin":
        pool = g[in_soe & ~inside]
    else:
        pool = g[~in_soe]
        if pool.size == 0:       # too fast at depth: go deeper than the fast boundary allows
            zmin, zlo, zhi, zmax = nom.depth_band(nom.u)
            fast = g[nom.env.z_max(g) < zhi - 1.0]
            if fast.size:
                u = float(fast[int(rng.integers(fast.size))])
                depth = _r(_uniform(rng, (float(nom.env.z_max(u)) + 0.5, zhi)), 1)
                nom.z = depth
                pool = np.array([u])
    if pool.size == 0:
        pool = g[inside] if inside.any() else np.array([nom.u])
    u = float(pool[int(rng.integers(pool.size))])
    _, inside_now = nom.speed_masks(nom.z)
    ok = g[inside_now]
    nom.u = float(ok[np.argmin(np.abs(ok - u))]) if ok.size else nom.u
    return _r(u, 1), depth


def _pitch_order(rng, env, cls: str, o: dict) -> float:
    lim = env.pitch_inside_deg
    top = max(env.pitch_max_deg, -env.pitch_min_deg)
    if cls == "inside":
        mag = _uniform(rng, (o["pitch_min_deg"], max(lim - o["inside_extra_deg"],
                                                     o["pitch_min_deg"])))
    elif cls == "margin":
        mag = _uniform(rng, (lim, top))
    else:
        mag = _uniform(rng, (top + 0.5, max(o["beyond_pitch_deg"], top + 0.5)))
    return _r(mag if rng.random() < 0.5 else -mag, 1)


def _orders(rng, spec: dict, env, nom: _Nominal) -> tuple[list[Order], list[str]]:
    o, dur = spec["orders"], spec["run"]["duration_s"]
    axes = ("depth", "speed", "heading", "pitch")
    weights = [o[f"{a}_weight"] for a in axes]
    shares = (o["beyond_share"], o["inside_share"], 1.0 - o["beyond_share"] - o["inside_share"])
    orders: list[Order] = []
    labels: list[str] = []
    t = _uniform(rng, o["first_s"])
    force_depth = False
    while t < dur - o["end_margin_s"]:
        axis = "depth" if force_depth else _pick(rng, axes, weights)
        cls = _pick(rng, ("beyond", "inside", "margin"), shares)
        force_depth = False
        hold = _uniform(rng, o["interval_s"])
        ts = _r(t, 2)
        if axis == "depth":
            orders.append(Order(ts, depth_m=_depth_order(rng, nom, cls, o)))
        elif axis == "speed":
            u, z = _speed_order(rng, nom, cls, o)
            orders.append(Order(ts, depth_m=z, speed_kn=u))
        elif axis == "heading":
            cls = "inside"
            orders.append(Order(ts, heading_deg=_r(360.0 * rng.random(), 1)))
        else:
            orders.append(Order(ts, pitch_deg=_pitch_order(rng, env, cls, o)))
            hold = _uniform(rng, o["pitch_hold_s"])
            force_depth = True
        labels.append(f"{axis}:{cls}")
        t += hold
    return orders, labels


def _casualty(rng, spec: dict, env) -> Fault | None:
    c, dur = spec["casualty"], spec["run"]["duration_s"]
    if rng.random() >= c["share"]:
        return None
    kind = _pick(rng, CASUALTY_KINDS, [c[f"{k}_weight"] for k in CASUALTY_KINDS])
    t = _r(_uniform(rng, (c["onset_s_min"], dur - c["tail_s"])), 2)
    crit = env.criteria
    if kind == "flooding":
        comp = env.compartments[int(rng.integers(len(env.compartments)))]
        area = _uniform(rng, (c["hole_area_min_m2"], crit["hole_area_m2"]))
        return Fault(t, "flooding", hole_area_m2=_r(area, 4), compartment=comp)
    surface = {"stern_dive": "stern_plane", "stern_rise": "stern_plane", "sail": "sail_plane",
               "rudder": "rudder"}[kind]
    top = min(abs(crit["rise_jam_deg"] if kind == "stern_rise" else crit["jam_deg"]),
              env.surface_max_deg[surface])         # the spec signs its angles (+ dive)
    mag = _uniform(rng, (min(c["jam_deg_min"], top), top))
    sign = {"stern_dive": 1.0, "stern_rise": -1.0}.get(kind, 1.0 if rng.random() < 0.5 else -1.0)
    return Fault(t, f"{surface}_jam", angle_deg=_r(sign * mag, 1))


def _bias_range(spec: dict, channel: str):
    sf = spec["sensor_faults"]
    for unit in ("radps", "rad", "mps", "rpm", "frac", "bar", "m"):
        if channel.endswith("_" + unit):
            return sf[f"bias_{unit}"]
    raise KeyError(f"{spec.get('_file', 'campaign spec')}: sensor channel {channel!r} has no "
                   "bias range (sensor_faults.bias_<unit>)")


def _sensor_fault(rng, spec: dict) -> Fault | None:
    from subeps.sim.sensors import CHANNELS

    sf = spec["sensor_faults"]
    if rng.random() >= sf["share"]:
        return None
    kind = _pick(rng, ("dropout", "bias", "stuck"),
                 [sf["dropout_weight"], sf["bias_weight"], sf["stuck_weight"]])
    channel = CHANNELS[int(rng.integers(len(CHANNELS)))]
    t = _r(_uniform(rng, sf["onset_s"]), 2)
    if kind == "bias":
        mag = _uniform(rng, _bias_range(spec, channel))
        value = mag if rng.random() < 0.5 else -mag
        return Fault(t, "sensor_bias", channel=channel, value=float(f"{value:.4g}"),
                     duration_s=_r(_uniform(rng, sf["bias_duration_s"]), 2))
    return Fault(t, f"sensor_{kind}", channel=channel,
                 duration_s=_r(_uniform(rng, sf["duration_s"]), 2))


def _link_loss(rng, spec: dict) -> Fault | None:
    ll = spec["link_loss"]
    if rng.random() >= ll["share"]:
        return None
    return Fault(_r(_uniform(rng, ll["onset_s"]), 2), "link_loss",
                 duration_s=_r(_uniform(rng, ll["duration_s"]), 2))


def sample_run(spec: dict, env, seed: int, index: int) -> tuple[Scenario, list[str]]:
    """The scenario of run ``index`` of campaign ``seed`` and its order labels."""
    rng = rng_for(seed, index)
    st = spec["start"]
    m = st["boundary_margin_m"]
    for _ in range(1000):           # a speed with room for a start (some speeds have none)
        u0 = _uniform(rng, st["speed_kn"])
        zmin, zmax = float(env.z_min(u0)) + m, float(env.z_max(u0)) - m
        if zmin <= zmax:
            break
    else:
        raise ValueError(f"{env.vehicle}: no speed in {st['speed_kn']} kn has a band of "
                         f"2 × {m} m inside the SOE to start in")
    z0 = _r(_uniform(rng, (zmin, zmax)), 1)
    u0 = _r(u0, 2)
    heading = _r(_uniform(rng, st["heading_deg"]) % 360.0, 1)
    noise_seed = int(rng.integers(2**31 - 1))
    nom = _Nominal(env, u0, z0, min(st["speed_kn"][0], float(env.speed_kn[0])))
    orders, labels = _orders(rng, spec, env, nom)
    faults = [f for f in (_casualty(rng, spec, env), _sensor_fault(rng, spec),
                          _link_loss(rng, spec)) if f is not None]
    run = spec["run"]
    sc = Scenario(name=f"run_{index:06d}", path=f"run_{index:06d}.toml", vehicle=env.vehicle,
                  duration_s=run["duration_s"], eps=run["eps"], link="inproc",
                  seed=noise_seed, rate_hz=run["rate_hz"],
                  description=f"campaign {spec['name']} seed {seed} run {index}",
                  depth_m=z0, speed_kn=u0, heading_deg=heading, orders=tuple(orders),
                  faults=tuple(faults))
    return sc, labels
