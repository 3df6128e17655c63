"""Worst paths of the firmware tick: a WCET-style driver that forces each expensive branch.

A measurement-based worst case is only as good as the inputs that drive it: the ordinary flight
rarely takes the tick's most expensive branches. Each :class:`TimingPath` here flies the real
firmware on the real plant, tick by tick as the firmware process does (``Plant.sensor_frame`` →
:class:`~subeps.hil.firmware_node.FirmwareIO` → the compiled tick → ``Plant.command``), with
the probe on and a :class:`~subeps.firmware_py.timing.Monitor` counting against the budget;
where no flight reaches a branch, a ``force`` step preloads the tick's state before it runs
(the state is an input of the tick as much as the sensor frame is). After each tick a ``watch``
step counts the facts that show the branch was taken (iteration counts at the cap, EpsLimit
bits, failsafe entries, override transitions …); :attr:`TimingPath.reaches` names the facts
that must be non-zero — the tests check them, so the driver cannot silently miss a branch.

The paths (:data:`PATHS`) beside the ordinary flight (:data:`ORDINARY`):

* ``trim_at_cap`` — every tick all three EPS channels re-solve their limits (the first-tick
  case, ``eps.tick`` preloaded to 0) and every dynamic-trim solve runs to its iteration cap
  without converging: each channel's online network is preloaded with one hidden unit whose
  slope in the order makes the fixed-point map's slope :data:`TRIM_SLOPE` at the solve's fixed
  point (the iteration takes off only 30 % of the distance a step), centred on the fixed points
  of the upper and lower solves, each solve warm-started where it takes the most iterations;
  the learning step of the same tick is compensated beforehand;
* ``all_limits`` — speed, depth and pitch limiters all holding at once (too fast for the depth,
  an order below the deep limit, a steep bow-down pitch order);
* ``network_projection`` — every tick all three online networks learn and both of their norm
  projections run (weights preloaded 1.5× beyond their balls);
* ``jams_all_surfaces`` — stern, sail and rudder jammed at once: all three jam detectors
  disagreeing, detecting, settling; crash-stop recovery, hold, acknowledgements;
* ``flooding`` — heaviness observer and flood detector armed, emergency rise with the blow /
  vent steering, hold with re-blow;
* ``blind_jam`` — a stern-plane jam inside a dropout of its own feedback: the response rule
  judging the heaviness change every tick, then finding and naming the jam;
* ``failsafe`` — link losses: stale-sensor failsafe entries and exits (the restart of every
  loop), one during a recovery (the recovery runs on the failsafe path);
* ``override`` — the EPS override procedure: arm, confirm, renew, release, a lapsed arm, an
  expiry (its ``until`` preloaded short), the hard limits in force;
* ``sensor_faults`` — jumps, dropouts and stuck values on the validator's channels.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from subeps.firmware_py import estimator, model_error
from subeps.firmware_py.eps import CHANNELS
from subeps.firmware_py.firmware import LOG, Firmware, log_row, tick
from subeps.firmware_py.signals import (
    CMD,
    FS_EPS_OVERRIDDEN,
    FS_SENSOR_STALE,
    LIMIT_DEPTH_HI,
    LIMIT_DEPTH_LO,
    LIMIT_OVERRIDE,
    LIMIT_PITCH_HI,
    LIMIT_PITCH_LO,
    LIMIT_SPEED_HI,
    LIMIT_SPEED_LO,
    MODE_FAILSAFE,
    MODE_HOLD,
    MODE_NORMAL,
    MODE_RECOVERY,
    N_SENSOR,
    OVERRIDE_ARMED,
    OVERRIDE_ENGAGED,
)
from subeps.firmware_py.timing import Budget, Monitor
from subeps.firmware_py.validate import REASONS
from subeps.hil.scenario import Fault, Order, Scenario

TRIM_SLOPE = -0.7
"""Slope of the dynamic-trim fixed-point map the trim path sets up: |s| < 1, so no relaxation,
and each step takes off only 30 % of the distance, so from the far end of the range a solve
reaches its cap (the upper and lower solves' priors differ by up to ±0.25 in it: still inside
0.4 < |s| < 1)."""
ONLINE_SHARE = 0.9
"""The preloaded online unit's amplitude, as a share of the bound on the channel's online part
at the present speed (``online_bound``: online_limit, or less at low speed)."""
PROJECTION_OVER = 1.5
"""The network path preloads the weights this far beyond their norm balls."""


@dataclass(frozen=True)
class TimingPath:
    """One flight of the tick: the scenario, the state it forces before each tick, the facts
    it counts after each tick and the facts that must be non-zero (the branches reached)."""

    name: str
    doc: str
    duration_s: float
    depth_m: float
    speed_kn: float
    orders: tuple[Order, ...] = ()
    faults: tuple[Fault, ...] = ()
    force: Callable | None = None
    """``force(fw, sensor, t)`` before the tick at time t."""
    watch: Callable | None = None
    """``watch(fw, facts)`` after each tick: counts into the dict ``facts``."""
    reaches: tuple[str, ...] = ()

    def scenario(self, rate_hz: float) -> Scenario:
        return Scenario(name=self.name, path=f"<timing path {self.name}>",
                        duration_s=self.duration_s, eps=True, link="inproc", rate_hz=rate_hz,
                        depth_m=self.depth_m, speed_kn=self.speed_kn,
                        orders=tuple(sorted(self.orders, key=lambda o: o.t_s)),
                        faults=self.faults)


@dataclass
class Flight:
    """What one path's flight gives: the monitor (counts, histograms, per-tick trace), the
    coverage facts, the firmware's log (one row per tick), the sensor vectors it ticked on
    (rows: ticks, signals.SENSOR layout) with their times, its counters and events."""

    path: str
    rate_hz: float
    monitor: Monitor | None
    facts: dict[str, int]
    log: np.ndarray
    frames: np.ndarray
    times: np.ndarray
    counters: dict
    events: list[dict] = field(default_factory=list)

    def missed(self, reaches: tuple[str, ...]) -> list[str]:
        """The facts of ``reaches`` this flight did not reach."""
        return [f for f in reaches if self.facts.get(f, 0) <= 0]


def fly(path: TimingPath, rate_hz: float = 20.0, budget: Budget | None = None,
        cycles_per_us: float | None = None, *, vehicle: str = "suboff70",
        trace: bool = True) -> Flight:
    """Fly ``path`` at ``rate_hz``; with ``budget`` the probe is on and a monitor counts (and
    traces, with ``trace``) every tick; without, the probe stays off (the default tick)."""
    from subeps.hil.firmware_node import FirmwareIO
    from subeps.hil.loop import _apply_order
    from subeps.hil.plant import Plant

    sc = path.scenario(rate_hz)
    plant = Plant(sc)
    fw = Firmware(vehicle, rate_hz, eps=True)
    io = FirmwareIO(fw)
    n = sc.steps
    mon = (Monitor(budget, fw.s["probe"], cycles_per_us, trace=n if trace else 0)
           if budget is not None else None)
    log = np.zeros(n, dtype=LOG.dtype)
    frames = np.zeros((n, N_SENSOR))
    times = np.zeros(n)
    facts: dict[str, int] = {}
    events: list[dict] = []
    orders: dict[int, list[Order]] = {}
    for o in sc.orders:
        orders.setdefault(plant.first_step_at(o.t_s), []).append(o)
    for k in range(n):
        t = plant.time_s(k)
        for o in orders.get(k, ()):
            _apply_order(fw, o, t, events)
        plant.apply_faults(t)
        frame = plant.sensor_frame(k)
        frames[k] = io.sensor_vector(frame)
        times[k] = t
        if path.force is not None:
            path.force(fw, frames[k].copy(), t)
        act = io.tick(frame, t, True)
        if mon is not None:
            mon.account()
        if path.watch is not None:
            path.watch(fw, facts)
        log_row(fw.state, log[k], t)
        plant.command(k, act)
        plant.step()
    facts.pop("_stale", None)
    return Flight(path.name, rate_hz, mon, facts, log, frames, times, fw.counters(), events)


def _leaves(r, skip: tuple[str, ...], prefix: str = ""):
    """(path, bytes) of every leaf field of a record view, less the ``skip`` fields."""
    for name in r.dtype.names:
        if name in skip:
            continue
        v = r[name]
        if v.dtype.names:
            yield from _leaves(v, skip, f"{prefix}{name}.")
        else:
            yield prefix + name, np.ascontiguousarray(v).tobytes()


def same_state(a: np.ndarray, b: np.ndarray, skip: tuple[str, ...] = ("probe",)) -> bool:
    """Two firmware states (1-element STATE arrays) equal bit for bit, field by field (the
    records' padding bytes are not state: compiled code may leave anything there), less the
    ``skip`` fields."""
    return dict(_leaves(a[0], skip)) == dict(_leaves(b[0], skip))


def _count(facts: dict[str, int], name: str, hit: bool) -> None:
    facts[name] = facts.get(name, 0) + (1 if hit else 0)


# ------------------------------------------------------------------- dynamic trim at its cap
@nb.njit(nogil=True, error_model="numpy")
def _delta_at_trim(es, ep, y: float, u: float) -> float:
    """The estimator's Δ̂ at the trim probe (y, 0, u, U), as the solver sees it."""
    x = es.x_trim
    x[0] = y
    x[1] = 0.0
    x[2] = u
    x[3] = es.speed
    return model_error.at_trim(es.model, ep.model, x, ep.delta_limit)


@nb.njit(nogil=True, error_model="numpy")
def _settle_kernel(es, ep, y_lim: float) -> float:
    return estimator.upper_limit_command(es, ep, y_lim, y_lim)


@nb.njit(nogil=True, error_model="numpy")
def _solve_from(es, ep, y_lim: float, start: float, lower: bool) -> int:
    """The upper (lower) solve of ``y_lim`` warm-started at ``start`` on a scratch estimator
    state, scored by its cost: twice its iteration count, plus 1 if it did not converge."""
    sv = es.lower if lower else es.upper
    sv.u_lim = start
    sv.converged = True
    if lower:
        estimator.lower_limit_command(es, ep, y_lim, y_lim)
    else:
        estimator.upper_limit_command(es, ep, y_lim, y_lim)
    return 2 * sv.iterations + (0 if sv.converged else 1)


def _settle(es, ep, y_lim: float) -> float:
    """The order at which the channel settles on ``y_lim`` (a solve on the scratch state)."""
    return float(_settle_kernel(es, ep, y_lim))


def _ran(sv) -> bool:
    return int(sv["iterations"]) >= 0


def _solves(e, ch: str) -> tuple[str, ...]:
    return ("upper",) if ch == "speed" and not e["speed_lo_mps"] > 0.0 else ("upper", "lower")


def _design_unit(es, ep, solves: list[tuple[float, float]]) -> None:
    """Online weights of one channel: one hidden unit A·tanh(k·(x_u − line(x_y))) whose centre
    follows the line through the solves' (y_lim, u*) points (normalised inputs), with the slope
    in the order that makes the fixed-point map's slope :data:`TRIM_SLOPE` there. A is
    :data:`ONLINE_SHARE` of the online part's bound where k inside the update law's norm ball
    ‖V‖ ≤ v_max gives that slope; where it does not (the bound is small at low speed), k is the
    ball's and A as large as the slope needs (‖W‖ ≤ w_max): Δ̂₁ is then clipped at its bound
    outside a narrower sloped band, which still spans many solver tolerances (the projection
    would undo any larger k)."""
    on = ep["model"]["online"]
    off, inv = on["input_offset"], on["inv_scale"]
    m = es["model"]["online"]
    b0 = float(es["b0"])
    amp = ONLINE_SHARE * float(es["model"]["online_bound"])
    h = 0.05 * amp / max(abs(b0), 1e-12)
    prior = np.mean([(_delta_at_trim(es, ep, y, u + h) - _delta_at_trim(es, ep, y, u - h))
                     / (2 * h) for y, u in solves])
    slope = -TRIM_SLOPE * b0 - prior            # dΔ̂₁/du that gives g′ = TRIM_SLOPE
    xy = [(y - off[0]) * inv[0] for y, _ in solves]
    xu = [(u - off[2]) * inv[2] for _, u in solves]
    line = (xu[1] - xu[0]) / (xy[1] - xy[0]) if len(solves) == 2 and xy[1] != xy[0] else 0.0
    q = (xu[0] - line * xy[0]) / float(on["bias_v"])
    k_max = 0.99 * float(on["v_max"]) / math.sqrt(1.0 + line * line + q * q)
    k = min(max(slope / (amp * inv[2]), 0.0), k_max)
    if k == k_max:
        amp = min(slope / (k * inv[2]), 0.99 * float(on["w_max"]))
    m["V"][:] = 0.0
    m["W"][:] = 0.0
    m["V"][3, 0] = k
    m["V"][1, 0] = -k * line
    m["V"][0, 0] = -k * q
    m["W"][1] = amp


def _force_trim(fw: Firmware, sensor: np.ndarray, t: float) -> None:
    """All three channels due, every solve held at its cap (see the module docstring)."""
    S, P = fw.state, fw.params
    e = S[0]["eps"]
    if not e["primed"]:
        return
    probe_on = bool(S[0]["probe"]["enabled"])
    scratch = S.copy()
    scratch[0]["probe"]["enabled"] = False
    se = scratch[0]["eps"]
    se["tick"] = 0
    tick(scratch, P, sensor, t, t)              # this tick's coefficients and limits
    for ch in CHANNELS:
        es, ep = se[ch], fw.p["eps"][ch]
        es["model"]["online"]["V"][:] = 0.0
        es["model"]["online"]["W"][:] = 0.0
        pts = []
        for sol in _solves(se, ch):
            y_lim = (float(es[sol]["base"]) - float(es["c0"])) / float(es["a0"])
            pts.append((y_lim, _settle(es, ep, y_lim)))   # where it settles without Δ̂₁
        _design_unit(es, ep, pts)
        for w in ("V", "W"):
            e[ch]["model"]["online"][w][:] = es["model"]["online"][w]
    scratch = S.copy()                            # the tick's learning step, compensated
    scratch[0]["probe"]["enabled"] = False
    scratch[0]["eps"]["tick"] = 0
    tick(scratch, P, sensor, t, t)
    for ch in CHANNELS:
        mine, after = e[ch]["model"]["online"], scratch[0]["eps"][ch]["model"]["online"]
        for w in ("V", "W"):
            mine[w][:] = 2.0 * mine[w] - after[w]
        es, ep = scratch[0]["eps"][ch], fw.p["eps"][ch]
        for sol in ("upper", "lower"):
            sv = e[ch][sol]
            y_lim = (float(es[sol]["base"]) - float(es["c0"])) / float(es["a0"])
            sv["u_lim"] = _far_start(es, ep, y_lim, sol == "lower")
            sv["converged"] = True               # warm start from there
            sv["iterations"] = -1               # so the watch sees which solves ran
    e["tick"] = 0
    S[0]["probe"]["enabled"] = probe_on


def _far_start(es, ep, y_lim: float, lower: bool) -> float:
    """The warm start, among the range's ends and 2–4 tanh widths either side of the fixed
    point, from which the solve takes the most iterations (tried on the scratch state)."""
    lo, hi = float(ep["solver"]["u_min"]), float(ep["solver"]["u_max"])
    on, m = ep["model"]["online"], es["model"]["online"]
    width = 1.0 / max(abs(float(m["V"][3, 0]) * float(on["inv_scale"][2])), 1e-12)
    centre = _settle(es.copy(), ep, y_lim)
    starts = [lo, hi, *(min(max(centre + f * width, lo), hi) for f in (-4, -3, -2, 2, 3, 4))]
    scores = [_solve_from(es.copy(), ep, y_lim, u, lower) for u in starts]
    return starts[int(np.argmax(scores))]


def _watch_trim(fw: Firmware, facts: dict[str, int]) -> None:
    e = fw.s["eps"]
    every = True
    for ch in CHANNELS:
        cap = int(fw.p["eps"][ch]["solver"]["max_iterations"])
        for sol in _solves(e, ch):
            sv = e[ch][sol]
            at_cap = _ran(sv) and int(sv["iterations"]) == cap
            _count(facts, "solves_at_cap", at_cap)
            _count(facts, "solves_not_converged", _ran(sv) and not sv["converged"])
            every = every and at_cap
    _count(facts, "ticks_every_solve_at_cap", every)


# ------------------------------------------------------------------- the other paths
def _limit_bits(e) -> int:
    return int(e["status"]["active_limits"])


def _watch_limits(fw: Firmware, facts: dict[str, int]) -> None:
    bits = _limit_bits(fw.s["eps"])
    speed = bits & (LIMIT_SPEED_HI | LIMIT_SPEED_LO)
    depth = bits & (LIMIT_DEPTH_HI | LIMIT_DEPTH_LO)
    pitch = bits & (LIMIT_PITCH_HI | LIMIT_PITCH_LO)
    _count(facts, "ticks_speed_limiting", speed)
    _count(facts, "ticks_depth_limiting", depth)
    _count(facts, "ticks_pitch_limiting", pitch)
    _count(facts, "ticks_all_channels_limiting", speed and depth and pitch)


def _norms(net) -> tuple[float, float]:
    return float(np.linalg.norm(net["W"])), float(np.linalg.norm(net["V"]))


def _force_projection(fw: Firmware, sensor: np.ndarray, t: float) -> None:
    """Every channel's weights 1.5× beyond their norm balls, so both projections run."""
    for ch in CHANNELS:
        net, pn = fw.s["eps"][ch]["model"]["online"], fw.p["eps"][ch]["model"]["online"]
        nw, nv = _norms(net)
        net["W"][:] *= PROJECTION_OVER * float(pn["w_max"]) / max(nw, 1e-300)
        net["V"][:] *= PROJECTION_OVER * float(pn["v_max"]) / max(nv, 1e-300)
        net["error"] = math.nan                 # set again only if the update law runs


def _watch_projection(fw: Firmware, facts: dict[str, int]) -> None:
    every = True
    for ch in CHANNELS:
        net, pn = fw.s["eps"][ch]["model"]["online"], fw.p["eps"][ch]["model"]["online"]
        nw, nv = _norms(net)
        learned = math.isfinite(float(net["error"]))
        projected = (learned and abs(nw - float(pn["w_max"])) <= 1e-9 * float(pn["w_max"])
                     and abs(nv - float(pn["v_max"])) <= 1e-9 * float(pn["v_max"]))
        _count(facts, f"{ch}_projections", projected)
        every = every and projected
    _count(facts, "ticks_all_networks_projected", every)


def _watch_jams(fw: Firmware, facts: dict[str, int]) -> None:
    s = fw.s
    jams = [s[n] for n in ("stern_jam", "sail_jam", "rudder_jam")]
    _count(facts, "ticks_all_jam_timers", all(j["timer_s"] > 0.0 for j in jams))
    _count(facts, "ticks_all_jams_detected", all(j["detected"] for j in jams))
    _count(facts, "ticks_all_jams_settled", all(j["settled"] for j in jams))
    _count(facts, "ticks_recovery", fw.mode == MODE_RECOVERY)
    _count(facts, "ticks_hold", fw.mode == MODE_HOLD)
    facts["acknowledgements"] = int(s["acks"])


def _watch_blind_jam(fw: Firmware, facts: dict[str, int]) -> None:
    j = fw.s["stern_jam"]
    _count(facts, "ticks_blind_judged", bool(np.isfinite(j["blind_ref_t"])))
    _count(facts, "ticks_blind_timer", j["blind_timer_s"] > 0.0)
    _count(facts, "ticks_blind_found", bool(j["blind_found"]))
    _count(facts, "ticks_recovery", fw.mode == MODE_RECOVERY)


def _watch_flooding(fw: Firmware, facts: dict[str, int]) -> None:
    s = fw.s
    _count(facts, "ticks_flood_timer", s["flood"]["timer_s"] > 0.0)
    _count(facts, "ticks_sinking_timer", s["sinking"]["timer_s"] > 0.0)
    _count(facts, "ticks_flood_detected", bool(s["flood"]["detected"]))
    _count(facts, "ticks_recovery", fw.mode == MODE_RECOVERY)
    _count(facts, "ticks_hold", fw.mode == MODE_HOLD)
    _count(facts, "ticks_blowing", fw.mode != MODE_NORMAL and (fw.cmd[CMD.blow_fwd] > 0
                                                             or fw.cmd[CMD.blow_aft] > 0))


def _watch_failsafe(fw: Firmware, facts: dict[str, int]) -> None:
    s = fw.s
    stale = bool(s["failsafe"] & FS_SENSOR_STALE)
    was = facts.get("_stale", 0)
    _count(facts, "failsafe_exits", was and not stale)
    facts["_stale"] = int(stale)
    facts["failsafe_entries"] = int(s["failsafe_entries"])
    _count(facts, "ticks_failsafe", fw.mode == MODE_FAILSAFE)
    _count(facts, "ticks_stale_in_recovery", stale and fw.mode in (MODE_RECOVERY, MODE_HOLD))


def _force_override_expiry(fw: Firmware, sensor: np.ndarray, t: float) -> None:
    """The second engagement expires 2 s after it began (instead of after 10 min)."""
    ov = fw.s["eps"]["override"]
    if int(ov["engagements"]) >= 2 and int(ov["state"]) == OVERRIDE_ENGAGED \
            and float(ov["until"]) > t + 2.0:
        ov["until"] = t + 2.0


def _watch_override(fw: Firmware, facts: dict[str, int]) -> None:
    ov = fw.s["eps"]["override"]
    for k in ("engagements", "renewals", "releases", "lapsed", "expiries"):
        facts[k] = int(ov[k])
    _count(facts, "ticks_armed", int(ov["state"]) == OVERRIDE_ARMED)
    _count(facts, "ticks_override_bit", _limit_bits(fw.s["eps"]) & LIMIT_OVERRIDE)
    _count(facts, "ticks_overridden_flag", fw.failsafe & FS_EPS_OVERRIDDEN)


def _watch_sensors(fw: Firmware, facts: dict[str, int]) -> None:
    fc = np.asarray(fw.s["validator"]["field_counts"]).sum(axis=0)
    for k, name in enumerate(REASONS):
        facts[name] = int(fc[k])
    _count(facts, "ticks_invalid", fw.mode == MODE_NORMAL and fw.failsafe != 0)


ORDINARY = TimingPath(
    "ordinary", "a campaign-like flight: depth, speed and heading orders inside the SOE and one "
    "beyond it (the EPS limits a while), no casualty", 300.0, 100.0, 10.0,
    orders=(Order(5.0, depth_m=180.0), Order(60.0, speed_kn=15.0),
            Order(100.0, heading_deg=90.0), Order(140.0, depth_m=320.0),
            Order(200.0, depth_m=60.0, speed_kn=8.0), Order(250.0, heading_deg=0.0)),
    watch=_watch_limits)

PATHS = (
    TimingPath("trim_at_cap", "all three EPS channels re-solved every tick, every dynamic-trim "
               "solve at its iteration cap, not converging", 30.0, 150.0, 6.0,
               orders=(Order(1.0, depth_m=200.0),), force=_force_trim, watch=_watch_trim,
               reaches=("ticks_every_solve_at_cap", "solves_not_converged")),
    TimingPath("all_limits", "the speed, depth and pitch limiters holding at once", 40.0,
               250.0, 14.0, orders=(Order(1.0, depth_m=400.0, speed_kn=20.0, pitch_deg=-25.0),),
               watch=_watch_limits, reaches=("ticks_all_channels_limiting",)),
    TimingPath("network_projection", "all three online networks learning with both norm "
               "projections every tick", 30.0, 150.0, 10.0,
               orders=(Order(1.0, depth_m=200.0, speed_kn=13.0),), force=_force_projection,
               watch=_watch_projection, reaches=("ticks_all_networks_projected",)),
    TimingPath("jams_all_surfaces", "stern, sail and rudder jammed at once: every jam detector "
               "disagreeing, detecting and settling; the crash stop", 60.0, 150.0, 12.0,
               orders=(Order(2.0, heading_deg=30.0),),
               faults=(Fault(5.0, "stern_plane_jam", angle_deg=20.0),
                       Fault(5.0, "sail_plane_jam", angle_deg=-15.0),
                       Fault(5.0, "rudder_jam", angle_deg=20.0)),
               watch=_watch_jams,
               reaches=("ticks_all_jam_timers", "ticks_all_jams_detected",
                        "ticks_all_jams_settled", "ticks_recovery")),
    TimingPath("jam_recovery", "a stern-plane jam to dive: crash stop, blow, hold, the "
               "operator's acknowledgement and the restart of the loops", 150.0, 150.0, 12.0,
               orders=tuple(Order(t, acknowledge=True) for t in (60.0, 90.0, 120.0)),
               faults=(Fault(5.0, "stern_plane_jam", angle_deg=25.0),),
               watch=_watch_jams, reaches=("ticks_recovery", "ticks_hold", "acknowledgements")),
    TimingPath("flooding", "heaviness observer and flood detector armed, emergency rise, hold",
               150.0, 150.0, 6.0, faults=(Fault(5.0, "flooding", hole_area_m2=0.05,
                                                compartment="mid"),),
               watch=_watch_flooding,
               reaches=("ticks_flood_timer", "ticks_flood_detected", "ticks_recovery",
                        "ticks_blowing")),
    TimingPath("blind_jam", "a stern-plane jam to dive inside a dropout of its own feedback: "
               "the response rule judging every tick, finding and naming the jam", 40.0,
               150.0, 12.0,
               faults=(Fault(15.0, "sensor_dropout", channel="stern_plane_rad",
                             duration_s=20.0),
                       Fault(20.0, "stern_plane_jam", angle_deg=20.0)),
               watch=_watch_blind_jam,
               reaches=("ticks_blind_judged", "ticks_blind_timer", "ticks_blind_found",
                        "ticks_recovery")),
    TimingPath("failsafe", "stale-sensor failsafe entries and exits, one during a recovery",
               60.0, 120.0, 10.0, orders=(Order(1.0, depth_m=140.0),),
               faults=(Fault(5.0, "link_loss", duration_s=1.5),
                       Fault(15.0, "link_loss", duration_s=1.5),
                       Fault(25.0, "link_loss", duration_s=1.5),
                       Fault(35.0, "stern_plane_jam", angle_deg=-20.0),
                       Fault(42.0, "link_loss", duration_s=2.0)),
               watch=_watch_failsafe,
               reaches=("failsafe_entries", "failsafe_exits", "ticks_failsafe",
                        "ticks_stale_in_recovery")),
    TimingPath("override", "the EPS override procedure: arm, confirm, renew, release, lapse, "
               "expiry", 60.0, 200.0, 12.0,
               orders=(Order(2.0, eps_override="engage"), Order(4.0, eps_override="engage"),
                       Order(5.0, depth_m=289.0), Order(10.0, eps_override="engage"),
                       Order(15.0, eps_override="release"), Order(17.0, eps_override="engage"),
                       Order(35.0, eps_override="engage"), Order(37.0, eps_override="engage")),
               force=_force_override_expiry, watch=_watch_override,
               reaches=("engagements", "renewals", "releases", "lapsed", "expiries",
                        "ticks_armed", "ticks_override_bit", "ticks_overridden_flag")),
    TimingPath("sensor_faults", "the validator's jump, dropout and stuck branches", 40.0,
               120.0, 10.0, orders=(Order(1.0, depth_m=150.0),),
               faults=(Fault(5.0, "sensor_bias", channel="depth_m", value=8.0, duration_s=3.0),
                       Fault(10.0, "sensor_dropout", channel="pitch_rad", duration_s=2.0),
                       Fault(15.0, "sensor_stuck", channel="speed_mps", duration_s=3.0),
                       Fault(20.0, "sensor_bias", channel="q_radps", value=0.2,
                             duration_s=2.0),
                       Fault(25.0, "sensor_dropout", channel="stern_plane_rad",
                             duration_s=2.0)),
               watch=_watch_sensors, reaches=("nonfinite", "jump", "stale", "stuck")),
)
"""The worst paths (see the module docstring)."""
