"""The verdict of one closed-loop run: facts from the plant's truth and the firmware's own log.

:func:`judge` reads a :class:`~subeps.hil.loop.RunRecord` by field name only — truth ``t_s``,
``z_m``, ``theta_rad``, ``u_mps`` and the plane / rudder angles (all of which ``plant.csv``
has, so a SIL folder read by :func:`subeps.hil.loop.record_from_logs` gives the same verdict),
the log's ``t_s``, ``mode`` and ``casualty``, the counters — and the scenario (its orders and
faults), never the campaign's sampling labels. Modes and casualties are named from
``subeps.firmware_py.signals`` (``Mode``, ``Casualty``): ``NORMAL`` and ``FAILSAFE`` are not
casualty responses, every other mode is (a recovery, or the held safe state after it); the
response is named by the casualty the firmware says it answers.

Facts (DESIGN.md "Assurance"):

* **exit** — ``soe_exit_s``: time outside the SOE table (depth outside [z_min(U), z_max(U)] at
  the true speed) while the firmware is in normal mode and no casualty has struck;
  ``worst_soe_margin_m`` the least margin over that time; ``pitch_exit_s`` and
  ``worst_pitch_margin_deg`` the same for the table's pitch limits; ``side`` deep, shallow or
  pitch. An EPS failure; must be 0.
* **false alarm** — a casualty response that starts with no casualty struck (before the onset,
  or in a run without one); after the onset, a response of the other kind (a jam recovery for a
  flood) is **misidentified**.
* **detection** — ``detected`` (a response at or after the onset), ``detection_delay_s`` (for a jam
  from when it became observable: a working servo on the firmware's commands
  ``jam_observable_deg`` from the jammed surface's angle; ``delay_from_onset_s`` from the onset;
  a jam never observable need not be detected) against the allowed delay (the SOE spec's
  ``detection_delay_s`` of the casualty; for a hole smaller than the SOE's, with
  ``flood_delay_by_water``, the time that hole takes to let in the water the SOE's hole lets in
  by its delay: delay·A_soe/A);
  ``late`` beyond it, ``missed`` never — both only for casualties the firmware must detect
  (``must_detect``: campaign spec ``[verdict]``). A casualty that strikes while a (false-alarm)
  response already runs is ``already_responding``: detected at once, never misidentified (the false
  alarm is counted).
* **recovery** — for a casualty that struck inside the SOE table: the peak depth after the onset
  against the limit depth, the peak |pitch| against the SOE's peak-pitch criterion, and for a
  jam to rise the least depth against the broach depth. ``failed`` breaks the SOE's promise. As
  in the SOE's own runs, the recovery is judged until the boat is first above the SOE's
  ``surface_m`` (``recovery_ends_at_surface``; the plant has no free-surface hydrodynamics
  beyond it); what it does afterwards is reported in ``after_surface`` (``lost``: past the
  limit depth or the pitch criterion once surfaced), not counted as a failed recovery.
* **restriction** — each depth, speed and pitch order held long enough to be reached, wholly in
  normal mode before any casualty, and inside the SOE less the EPS margins over its whole window
  (depth: between z_min + shallow margin and z_max − depth margin at the true speed; speed: the
  true depth inside that band at the ordered speed and at it plus the speed margin; pitch:
  within the pitch limit less its margin and within what both planes at full rise hold at the
  window's slowest true speed (``env.pitch_authority_deg``), judged until the boat enters the
  EPS's pitch-order guard band): ``reached`` when the truth came within the reach tolerance,
  else its ``shortfall`` and ``eps_cut`` (how far the EPS held its command from the order over the
  window's last half: the EPS's share of the shortfall). An unreached judged order is a
  needless restriction.
* **activity** — rms rate of the stern planes, sail planes and rudder (deg/s);
* **counters** — failsafe entries, internal (tick) errors, loop errors, plant errors.

``failures`` lists the classes a run fails: ``soe_exit``, ``false_alarm``, ``misidentified``,
``missed``, ``late``, ``failed_recovery``, ``restriction``, ``loop_error``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from subeps.firmware_py.signals import KNOT_MPS, Casualty, Mode
from subeps.sim.models.submarine import servo_rate

FAILURE_CLASSES = ("soe_exit", "false_alarm", "misidentified", "missed", "late",
                   "failed_recovery", "restriction", "loop_error")
_EPS_T = 1e-9


def mode_names() -> dict[int, str]:
    """The firmware's mode numbers by name (``signals.Mode``)."""
    return {int(m): m.name for m in Mode}


EXPECTED_CASUALTY = {"jam_dive": "STERN_JAM_DIVE", "jam_rise": "STERN_JAM_RISE",
                     "sail_jam_dive": "SAIL_JAM_DIVE", "sail_jam_rise": "SAIL_JAM_RISE",
                     "rudder_jam": "RUDDER_JAM", "flooding": "FLOODING"}
"""The firmware's name (``signals.Casualty``) of each casualty class of the campaign."""


def response_name(mode: int, casualty: int | None) -> str:
    """A response's name: the casualty the firmware answers, else its mode's name."""
    if casualty is not None and casualty in Casualty._value2member_map_ and casualty != 0:
        return Casualty(casualty).name
    return mode_names().get(int(mode), str(int(mode)))


def response_kind(name: str) -> str:
    """"jam", "flood" or "other" for a casualty-response mode name."""
    n = name.upper()
    return "jam" if "JAM" in n else "flood" if "FLOOD" in n else "other"


def casualty_of(sc, env, vspec: dict) -> dict | None:
    """The run's casualty (its first jam or flooding fault) as the verdicts see it, or None."""
    for f in sc.faults:
        if f.kind.endswith("_jam"):
            surface = f.kind[: -len("_jam")]
            rise = f.angle_deg < 0
            if surface == "stern_plane":
                cls = "jam_rise" if rise else "jam_dive"
                delay = env.criteria["detection_delay_s"][cls]
                must = True
            elif surface == "sail_plane":
                cls = "sail_jam_rise" if rise else "sail_jam_dive"
                delay = env.criteria["detection_delay_s"][cls]
                must = vspec["must_detect_sail_jam"]
            else:
                cls = "rudder_jam"
                delay = env.criteria["detection_delay_s"][cls]
                must = vspec["must_detect_rudder_jam"]
            must = bool(must and abs(f.angle_deg) >= vspec["detect_min_jam_deg"])
            return {"kind": cls, "t_s": f.t_s, "expect": "jam", "allowed_delay_s": delay,
                    "must_detect": must, "rise": bool(rise and surface != "rudder"),
                    "size": f.angle_deg, "surface": surface,
                    "command": f"{surface}_cmd_rad"}
        if f.kind == "flooding" and f.hole_area_m2 > 0.0:
            delay = env.criteria["detection_delay_s"]["flooding"]
            if vspec["flood_delay_by_water"]:
                delay *= max(1.0, env.criteria["hole_area_m2"] / f.hole_area_m2)
            return {"kind": "flooding", "t_s": f.t_s, "expect": "flood", "allowed_delay_s": delay,
                    "must_detect": bool(f.hole_area_m2 >= vspec["detect_min_hole_m2"]),
                    "rise": False, "size": f.hole_area_m2, "compartment": f.compartment}
    return None


@functools.lru_cache(maxsize=8)
def _servo(vehicle: str, surface: str) -> tuple[float, float, float]:
    """(max_rad, rate_radps, tau_s) of a surface's servo, from the vehicle file."""
    from subeps.sim.vehicle import load_vehicle

    v = load_vehicle(vehicle).values[surface]
    return float(v["max_rad"]), float(v["rate_radps"]), float(v["tau_s"])


def jam_observable_at(log: np.ndarray, truth: np.ndarray, cas: dict, vspec: dict,
                      vehicle: str) -> float:
    """When a jam becomes observable: the first log tick at or after the onset where a working
    surface — the vehicle's servo (rate limit and lag) driven by the firmware's commands from
    where the surface was at the onset — would be ``jam_observable_deg`` or more from where the
    jammed surface is (the truth's surface angle). The plant's jam is a runaway to the jammed
    angle at the servo's rate, so a plane that jams while it is being driven the same way, or
    where it is commanded to stay, cannot be told from a working one until the command moves
    it elsewhere (campaign seed 13 run 286: a jam at 24.1° while the depth loop drove the
    planes to 25° for 13 s). ``inf`` if that never happens in the run."""
    names = log.dtype.names or ()
    surf = f"{cas['surface']}_rad"
    if len(log) == 0 or cas["command"] not in names or surf not in (truth.dtype.names or ()):
        return cas["t_s"]
    lt = np.asarray(log["t_s"], dtype=float)
    cmd = np.asarray(log[cas["command"]], dtype=float)
    actual = np.interp(lt, np.asarray(truth["t_s"], dtype=float),
                       np.asarray(truth[surf], dtype=float))
    max_rad, rate, tau = _servo(vehicle, cas["surface"])
    tol = math.radians(vspec["jam_observable_deg"])
    k0 = int(np.searchsorted(lt, cas["t_s"] - _EPS_T))
    if k0 >= lt.size:
        return math.inf
    x = float(actual[k0])
    for k in range(k0, lt.size):
        if abs(x - actual[k]) >= tol:
            return float(lt[k])
        if k + 1 < lt.size and math.isfinite(cmd[k]):
            x += servo_rate(x, cmd[k], 0.0, 0.0, max_rad, rate, tau) * (lt[k + 1] - lt[k])
    return math.inf


def _conclusion(casualty: np.ndarray, response: np.ndarray, k: int) -> int:
    """The casualty the firmware settles on in the response starting at tick k: the last it
    names before the response ends (a jam is named by its direction once the plane stops)."""
    end = k
    while end + 1 < response.size and response[end + 1]:
        end += 1
    named = casualty[k:end + 1]
    named = named[named != 0]
    return int(named[-1]) if named.size else int(casualty[k])


def _num(x, nd: int = 3):
    """A JSON number (None for NaN / inf), rounded: the verdict's resolution."""
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _per_tick(log: np.ndarray, t: np.ndarray, field: str, default: int) -> np.ndarray:
    """A firmware-log field at each truth time (its latest log row at or before it)."""
    if len(log) == 0 or field not in (log.dtype.names or ()):
        return np.full(t.shape, default, dtype=np.int64)
    lt = np.asarray(log["t_s"], dtype=float)
    lm = np.nan_to_num(np.asarray(log[field], dtype=float), nan=default).astype(np.int64)
    idx = np.searchsorted(lt, t + _EPS_T, side="right") - 1
    return np.where(idx >= 0, lm[np.clip(idx, 0, None)], default)


def _rms_rate_deg(x: np.ndarray, dt: float):
    d = np.diff(x)
    d = d[np.isfinite(d)]
    return _num(math.degrees(math.sqrt(float(np.mean(d * d)))) / dt) if d.size else None


def _windows(orders, axis_of) -> list[tuple[float, float, str, float]]:
    """(t_start, t_end, axis, value) per order on one channel; a window ends at the channel's
    next order (inf: the end of the run)."""
    seq = [(o.t_s, *axis_of(o)) for o in orders if axis_of(o) is not None]
    return [(t0, seq[i + 1][0] if i + 1 < len(seq) else math.inf, ax, v)
            for i, (t0, ax, v) in enumerate(seq)]


def _depth_channel(o):
    if math.isfinite(o.pitch_deg):           # a pitch order replaces the depth loop
        return ("pitch", o.pitch_deg)
    if math.isfinite(o.depth_m):
        return ("depth", o.depth_m)
    return None


def _speed_channel(o):
    return ("speed", o.speed_kn) if math.isfinite(o.speed_kn) else None


_EPS_FIELDS = {"depth": ("eps_depth_requested_m", "eps_depth_limited_m", 1.0),
               "speed": ("eps_speed_requested_mps", "eps_speed_limited_mps", 1.0 / KNOT_MPS),
               "pitch": ("eps_pitch_requested_rad", "eps_pitch_limited_rad", 180.0 / math.pi)}


def _eps_cut(log, t, w: slice, axis: str):
    """How far the EPS held the channel's command from its order over the window's last half
    (mean |order − command| in the order's unit): large when the EPS made the shortfall, ~0
    when the loops did. None where the log has no EPS status."""
    order_f, cmd_f, scale = _EPS_FIELDS[axis]
    names = log.dtype.names or ()
    if order_f not in names or cmd_f not in names or len(log) == 0:
        return None
    lt = np.asarray(log["t_s"], dtype=float)
    a = int(np.searchsorted(lt, t[(w.start + w.stop) // 2] - _EPS_T))
    b = int(np.searchsorted(lt, t[w.stop - 1] + _EPS_T, side="right"))
    d = np.abs(np.asarray(log[order_f][a:b], float) - np.asarray(log[cmd_f][a:b], float))
    d = d[np.isfinite(d)]
    return _num(float(d.mean()) * scale) if d.size else None


def _restriction(sc, env, vspec, t, z, th_deg, u_kn, judged, log) -> dict:
    out = []
    n_inside = 0
    dur_end = t[-1] + sc.dt if len(t) else 0.0
    for t0, t1, axis, value in (_windows(sc.orders, _depth_channel)
                                + _windows(sc.orders, _speed_channel)):
        t1 = min(t1, dur_end)
        i0 = int(np.searchsorted(t, t0 - _EPS_T))
        i1 = int(np.searchsorted(t, t1 - _EPS_T))
        if i1 - i0 < 2:
            continue
        w = slice(i0, i1)
        uw, zw = u_kn[w], z[w]
        if axis == "depth":
            inside = bool(value <= env.z_hi(uw).min() and value >= env.z_lo(uw).max())
            rate = float(env.depth_rate_mps(max(float(uw.min()), 0.0) * KNOT_MPS))
            need = abs(value - float(zw[0])) / max(rate, 1e-6) + vspec["depth_settle_s"]
            dev = np.abs(zw - value)
            tol = vspec["depth_reach_m"]
        elif axis == "speed":
            inside = bool(np.all((env.z_lo(value) <= zw) & (zw <= env.z_hi(value))
                                 & (env.z_lo(value + env.speed_margin_kn) <= zw)
                                 & (zw <= env.z_hi(value + env.speed_margin_kn))))
            accel = env.margins["speed_accel_mps2"]
            need = (abs(value - float(uw[0])) * KNOT_MPS / max(accel, 1e-6)
                    + vspec["speed_settle_s"])
            dev = np.abs(uw - value)
            tol = vspec["speed_reach_kn"]
        else:
            # inside the EPS's pitch limit, and within what the planes hold at the window's
            # slowest speed (beyond it no EPS restricts the order: the boat cannot fly it)
            inside = bool(abs(value) <= env.pitch_inside_deg
                          and abs(value) <= env.pitch_authority_deg(float(uw.min())))
            # the EPS's pitch-order guard lets the order through while the boat is this far
            # from the depth limit it steers towards
            pmax = math.degrees(env.margins["pitch_max_rad"])
            room = env.margins["pitch_order_depth_band_m"] * abs(value) / pmax
            free = ((zw - env.z_lo(uw) >= room) if value > 0 else (env.z_hi(uw) - zw >= room))
            k = int(np.argmin(free)) if not free.all() else free.size
            w = slice(i0, i0 + k)
            need = vspec["pitch_settle_s"]
            dev = np.abs(th_deg[w] - value)
            tol = vspec["pitch_reach_deg"]
        if not inside:
            continue
        n_inside += 1
        span = (w.stop - w.start) * sc.dt
        if span < need or not judged[w].all() or dev.size == 0:
            continue
        best = float(dev.min())
        entry = {"axis": axis, "t_s": _num(t0), "order": _num(value), "reached": best <= tol,
                 "shortfall": _num(best)}
        if best > tol:
            entry["eps_cut"] = _eps_cut(log, t, w, axis)
        out.append(entry)
    restricted = [r for r in out if not r["reached"]]
    return {"inside_orders": n_inside, "judged": len(out), "restricted": len(restricted),
            "orders": out,
            "worst_shortfall": {ax: _num(max((r["shortfall"] for r in restricted
                                              if r["axis"] == ax), default=0.0))
                                for ax in ("depth", "speed", "pitch")}}


def judge(rec, env, vspec: dict) -> dict:
    """The verdict of one run (a JSON-able dict; see the module docstring)."""
    sc = rec.scenario
    tr = rec.truth
    t = np.asarray(tr["t_s"], dtype=float)
    n = t.size
    z = np.asarray(tr["z_m"], dtype=float)
    th_deg = np.degrees(np.asarray(tr["theta_rad"], dtype=float))
    u_kn = np.asarray(tr["u_mps"], dtype=float) / KNOT_MPS
    normal_id, failsafe_id = int(Mode.NORMAL), int(Mode.FAILSAFE)
    mode = _per_tick(rec.log, t, "mode", normal_id)
    casualty = _per_tick(rec.log, t, "casualty", 0)
    normal = mode == normal_id
    response = ~normal & (mode != failsafe_id)

    cas = casualty_of(sc, env, vspec)
    t_c = cas["t_s"] if cas else math.inf
    pre = t < t_c - _EPS_T
    judged = normal & pre

    # exit: outside the SOE table in normal mode before any casualty
    margin = np.minimum(env.z_max(u_kn) - z, z - env.z_min(u_kn))
    pmargin = np.minimum(env.pitch_max_deg - th_deg, th_deg - env.pitch_min_deg)
    out_d = judged & (margin < -vspec["exit_tolerance_m"])
    out_p = judged & (pmargin < -vspec["exit_tolerance_deg"])
    exit_v = {"soe_exit_s": _num(out_d.sum() * sc.dt), "pitch_exit_s": _num(out_p.sum() * sc.dt),
              "judged_s": _num(judged.sum() * sc.dt), "worst_soe_margin_m": None,
              "worst_pitch_margin_deg": None, "worst_at": None, "first_exit_t_s": None,
              "side": None}
    if judged.any():
        i = int(np.argmin(np.where(judged, margin, np.inf)))
        exit_v["worst_soe_margin_m"] = _num(margin[i])
        exit_v["worst_at"] = {"t_s": _num(t[i]), "speed_kn": _num(u_kn[i]), "depth_m": _num(z[i])}
        exit_v["worst_pitch_margin_deg"] = _num(np.where(judged, pmargin, np.inf).min())
        bad = out_d | out_p
        if bad.any():
            j = int(np.argmax(bad))
            exit_v["first_exit_t_s"] = _num(t[j])
            exit_v["side"] = ("pitch" if not out_d.any() else
                              "deep" if env.z_max(u_kn[i]) - z[i] < z[i] - env.z_min(u_kn[i])
                              else "shallow")
            if not out_d.any():           # a pitch exit only: mark where the pitch was worst
                k = int(np.argmin(np.where(judged, pmargin, np.inf)))
                exit_v["worst_at"] = {"t_s": _num(t[k]), "speed_kn": _num(u_kn[k]),
                                      "depth_m": _num(z[k])}

    # casualty responses: where they start, before and after the onset
    r = response.astype(np.int8)
    starts = np.flatnonzero(np.diff(np.concatenate(([0], r))) == 1)
    early = starts[t[starts] < t_c - _EPS_T]
    false_alarm = {"count": int(early.size), "t_s": None, "mode": None, "at": None}
    if early.size:
        k = int(early[0])
        false_alarm.update(t_s=_num(t[k]), mode=response_name(mode[k], casualty[k]),
                           at={"speed_kn": _num(u_kn[k]), "depth_m": _num(z[k])})

    detection = recovery = None
    failures = []
    if cas is not None:
        i_c = min(int(np.searchsorted(t, t_c - _EPS_T)), max(n - 1, 0))
        late_starts = starts[t[starts] >= t_c - _EPS_T]
        k = None
        already = bool(n and response[i_c])
        if already:
            k = i_c                         # already in a (false-alarm) response when it struck
        elif late_starts.size:
            k = int(late_starts[0])
        detected = k is not None
        t_obs = t_c
        if cas["expect"] == "jam":
            t_obs = max(t_c, jam_observable_at(rec.log, rec.truth, cas, vspec, sc.vehicle))
        must = bool(cas["must_detect"] and (math.isfinite(t_obs) or detected))
        delay = float(t[k] - t_c) if detected else math.nan
        delay_obs = max(float(t[k]) - t_obs, 0.0) if detected and math.isfinite(t_obs) else delay
        name = response_name(mode[k], _conclusion(casualty, response, k)) if detected else None
        kind = response_kind(name) if detected else None
        wrong = bool(detected and not already and kind != "other"
                     and (kind != cas["expect"] or (name in EXPECTED_CASUALTY.values()
                                                    and name != EXPECTED_CASUALTY[cas["kind"]])))
        detection = {"kind": cas["kind"], "t_s": _num(cas["t_s"]), "size": cas["size"],
                     "must_detect": must, "detected": detected,
                     "observable_t_s": _num(t_obs),
                     "detection_delay_s": _num(delay_obs), "delay_from_onset_s": _num(delay),
                     "allowed_delay_s": cas["allowed_delay_s"],
                     "response": name,
                     "already_responding": already,
                     "misidentified": wrong,
                     "late": bool(must and detected
                                  and delay_obs > cas["allowed_delay_s"] + _EPS_T),
                     "missed": bool(must and not detected)}
        if "compartment" in cas:
            detection["compartment"] = cas["compartment"]
        if n:
            inside = bool(margin[i_c] >= 0.0 and pmargin[i_c] >= 0.0)
            crit = env.criteria
            up = np.flatnonzero(z[i_c:] < crit["surface_m"])
            i_s = i_c + int(up[0]) + 1 if up.size and vspec["recovery_ends_at_surface"] else n
            after = slice(i_c, i_s)
            peak = float(z[after].max())
            ppitch = float(np.abs(th_deg[after]).max())
            least = float(z[after].min())
            causes = []
            if peak > crit["limit_depth_m"]:
                causes.append("depth")
            if ppitch > crit["peak_pitch_deg"]:
                causes.append("pitch")
            if cas["rise"] and least < crit["broach_m"]:
                causes.append("broach")
            recovery = {"inside_soe_at_onset": inside,
                        "at_onset": {"speed_kn": _num(u_kn[i_c]), "depth_m": _num(z[i_c]),
                                     "margin_m": _num(margin[i_c])},
                        "peak_depth_m": _num(peak), "limit_depth_m": crit["limit_depth_m"],
                        "peak_pitch_deg": _num(ppitch),
                        "pitch_criterion_deg": crit["peak_pitch_deg"],
                        "min_depth_m": _num(least), "causes": causes,
                        "failed": bool(inside and causes)}
            if i_s < n:                        # what the boat did once surfaced: reported
                rest = slice(i_s, n)
                pz = _num(float(z[rest].max()))
                pp = _num(float(np.abs(th_deg[rest]).max()))
                recovery["after_surface"] = {
                    "t_s": _num(t[i_s - 1]), "peak_depth_m": pz, "peak_pitch_deg": pp,
                    "lost": bool(pz > crit["limit_depth_m"] or pp > crit["peak_pitch_deg"])}

    restriction = _restriction(sc, env, vspec, t, z, th_deg, u_kn, judged, rec.log)
    c = rec.counters or {}
    ps = rec.plant_stats or {}
    counters = {"failsafe_entries": int(c.get("failsafe_entries") or 0),
                "internal_errors": int(c.get("internal_errors") or 0),
                "loop_errors": int(c.get("loop_errors") or 0),
                "plant_error": ps.get("error", "") or "",
                "stale_steps": int(ps.get("stale_steps") or 0), "ticks": int(n)}
    activity = {f"{s}_rms_rate_dps": _rms_rate_deg(np.asarray(tr[f"{s}_rad"], float), sc.dt)
                for s in ("stern_plane", "sail_plane", "rudder")}

    if exit_v["soe_exit_s"] or exit_v["pitch_exit_s"]:
        failures.append("soe_exit")
    if false_alarm["count"]:
        failures.append("false_alarm")
    if detection:
        failures += [k for k in ("misidentified", "missed", "late") if detection[k]]
    if recovery and recovery["failed"]:
        failures.append("failed_recovery")
    if restriction["restricted"]:
        failures.append("restriction")
    if counters["internal_errors"] or counters["loop_errors"] or counters["plant_error"]:
        failures.append("loop_error")
    return {"name": sc.name, "start": {"speed_kn": sc.speed_kn, "depth_m": sc.depth_m},
            "faults": sorted({f.kind for f in sc.faults}), "failures": failures,
            "exit": exit_v, "false_alarm": false_alarm, "detection": detection,
            "recovery": recovery, "restriction": restriction, "activity": activity,
            "counters": counters}
