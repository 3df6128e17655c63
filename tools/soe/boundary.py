"""The SOE boundaries: per casualty a coarse batch grid over start depth, then batched bisection.

For each casualty, every start (speed U, depth z0) gets a verdict: *safe* when the run stays
within the criteria: peak depth ≤ the limit depth; |pitch| ≤ the peak-pitch limit and |heel|
≤ the peak-heel limit (unless the spec switches them off for the casualty); no broach (rising
above the broach depth) where the spec says so; and, where the spec says so, the run reaches
the surface within its duration and, with ``flooding.afloat_hold_s``, then stays afloat for
that long, the emergency rise still at work (not back below ``afloat_depth_m``: cause
``sank``; the pitch and heel criteria apply to the hold too). Whatever the criteria, a run
whose |pitch| passes 85° has left the range of the plant's Euler angles and is unsafe (cause
"attitude").

The coarse grid runs from the periscope-depth floor to the limit depth, every speed in one
batch. The **safe band** at a speed is the first run of safe grid points from the shallow end;
each of its edges that borders an unsafe grid point is refined by batched bisection (each
round runs ``points_per_round`` starts evenly inside every open bracket of every speed, all in
one batch) until the bracket is no wider than the tolerance; the edge is the safe side of the
final bracket. Safe grid points beyond the band are reported (``nonmonotone_safe_m``), never
silently used.

**Depth shift.** A casualty without an MBT blow and without flooding, whose crew acts on depth
differences only (no absolute depth in its laws), has the same motion from every start depth as
long as the hull stays fully submerged: nothing in the plant then depends on the depth (the
hydrostatics of the emerging hull, the MBT air and the flooding inflow are the only terms that
do). For such a casualty one reference run per speed, from the limit depth, gives every deep
start's verdict: the depth excursion shifts with the start depth, pitch and heel do not. The
shortcut is checked, not assumed: at the slowest and the fastest speed a second reference 100 m
shallower must give the same motion
(pitch and heel extrema within 1 nrad, depth excursions within 1 µm: the crew's depth error
rounds differently at another depth), else the casualty is run start by start; and a start
whose shifted run would bring the hull within 1 m of the surface (axis depth −
|x|_max·sin|θ|_max < largest hull radius + 1 m) is always run directly.

Combined at a speed: z_max = the shallowest bottom edge over the casualties (and the limit
depth), z_min = the deepest of the operating floor and the top edges. No band for some
casualty, or z_min > z_max, means no safe depth at that speed (z_max = z_min = None with the
reason).

:func:`compute_casualty` is the unit of work of a sweep: a pure function of (spec, vehicle
file, casualty) returning plain JSON-ready data for every speed, so every executor computes
the same numbers.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from subeps.sim import casualty
from subeps.sim.vehicle import Vehicle, load_vehicle
from subeps.tools.soe.spec import Resolved, resolve, speed_grid

# The plant's Euler angles are singular at |θ| = 90°: a run past this pitch has left the
# model's range, whatever the spec's criteria, and counts as unsafe ("attitude").
MODEL_PITCH_RAD = math.radians(85.0)


@lru_cache(maxsize=8)
def _vehicle(path: str, sha256: str) -> Vehicle:
    v = load_vehicle(path)
    if v.sha256 != sha256:
        raise RuntimeError(f"{path}: vehicle file changed during the sweep "
                           f"(sha256 {v.sha256[:12]}…, expected {sha256[:12]}…)")
    return v


Start = tuple[float, float]          # (speed kn, start depth m)


def depth_invariant(vehicle: Vehicle, scenario: casualty.Scenario) -> bool:
    """Whether the scenario's motion does not depend on the start depth while the hull is fully
    submerged: no MBT blow, no flooding, no crew law on absolute depth, and a model family
    whose only depth dependences are those (the ``submarine`` family)."""
    coeffs = vehicle.params[0]
    return (vehicle.values.get("model") == "submarine"
            and hasattr(coeffs, "strip_r_max") and hasattr(coeffs, "strip_x_max")
            and not any(k.startswith("blow_") and v > 0 for k, v in scenario.recovery.items())
            and not any(k.startswith("hole_area") and v > 0 for k, v in scenario.fault.items())
            and scenario.blow_control is None and scenario.stop_shaft_above_m is None)


SHIFT_CHECK_M = 100.0      # the second reference run is this much shallower
SHIFT_TOL_M = 1e-6         # depth excursions of the two references agree within this
SHIFT_TOL_RAD = 1e-9       # ... and their pitch and heel extrema (the crew's depth error
                           # z − z_rec rounds differently at another depth: a few ulps)
SHIFT_CLEARANCE_M = 1.0    # a shifted start keeps the hull this far below the surface


class Casualty:
    """One casualty's verdict function (runs batches of starts, remembers every start)."""

    def __init__(self, vehicle: Vehicle, res: Resolved, name: str):
        self.vehicle, self.res, self.name = vehicle, res, name
        self.scenario = res.scenarios[name]
        self.judge = res.judges[name]
        crit = res.spec["criteria"]
        j = self.judge
        self.stops = {"surface_m": crit["broach_m"] if j.broach else crit["surface_m"],
                      "z_stop_m": res.limit_depth_m,
                      "pitch_stop_rad": res.peak_pitch_rad if j.check_pitch else MODEL_PITCH_RAD,
                      "heel_stop_rad": res.peak_heel_rad if j.check_heel else None}
        self.runs: dict[Start, dict] = {}
        self.n_runs = 0
        self.n_steps = 0
        self.n_shifted = 0
        self.shift = depth_invariant(vehicle, self.scenario)
        # check the shift with a second reference run (the robust samples share the nominal
        # model's structure and switch it off)
        self.check_shift = True
        self.refs: dict[float, dict | None] = {}

    def _simulate(self, starts: list[Start], **stops) -> list[dict]:
        out = casualty.run(self.vehicle, self.scenario, [s[0] for s in starts],
                           [s[1] for s in starts], **stops)
        self.n_runs += len(starts)
        self.n_steps += int(np.rint(out.t_end_s / self.scenario.dt_s).sum())
        return [out.row(i) for i in range(len(starts))]

    def references(self, speeds) -> None:
        """The depth-shift reference runs of the speeds not yet referenced (one batch). With
        ``check_shift``, the slowest and the fastest of them also run 100 m shallower: if the
        two motions differ, the casualty is run start by start at every speed."""
        new = sorted({float(u) for u in speeds} - set(self.refs))
        if not new or not self.shift:
            for u in new:
                self.refs[u] = None
            return
        z_a = self.res.limit_depth_m
        z_b = z_a - SHIFT_CHECK_M
        stops = {"pitch_stop_rad": self.stops["pitch_stop_rad"],
                 "heel_stop_rad": self.stops["heel_stop_rad"]}
        checks = sorted({new[0], new[-1]}) if self.check_shift else []
        starts = [(u, z_a) for u in new] + [(u, z_b) for u in checks]
        rows = dict(zip(starts, self._simulate(starts, **stops), strict=True))
        for u in checks:
            a, b = rows[(u, z_a)], rows[(u, z_b)]
            same = (a["end"] == b["end"] and a["t_end_s"] == b["t_end_s"]
                    and all(abs(a[k] - b[k]) <= SHIFT_TOL_RAD
                            for k in ("theta_max_rad", "theta_min_rad", "phi_max_rad",
                                      "phi_min_rad"))
                    and all(abs((a[k] - z_a) - (b[k] - z_b)) <= SHIFT_TOL_M
                            for k in ("z_max_m", "z_min_m", "z_end_m")))
            if not same:
                self.shift = False
                self.refs = {v: None for v in {*self.refs, *new}}
                return
        c = self.vehicle.params[0]
        for u in new:
            a = rows[(u, z_a)]
            pitch = min(max(abs(a["theta_max_rad"]), abs(a["theta_min_rad"])), math.pi / 2)
            self.refs[u] = {
                "row": a, "z_ref_m": z_a,
                # shallowest start whose shifted run keeps the hull submerged with margin
                "z_valid_m": (c.strip_r_max + SHIFT_CLEARANCE_M + c.strip_x_max * math.sin(pitch)
                              - (a["z_min_m"] - z_a))}

    def _shifted(self, ref: dict, z0: float) -> dict:
        a, dz = ref["row"], z0 - ref["z_ref_m"]
        row = dict(a)
        for k in ("z_max_m", "z_min_m", "z_end_m"):
            row[k] = a[k] + dz
        if row["z_max_m"] > self.res.limit_depth_m and a["end"] == "duration":
            row["end"] = "depth"       # a direct run stops at the limit depth
        row["shifted"] = True
        return row

    def evaluate(self, starts) -> np.ndarray:
        """Run the starts not yet run (one batch; depth-shifted where valid); return their
        safe verdicts."""
        starts = [(float(u), float(z)) for u, z in starts]
        new = sorted({s for s in starts if s not in self.runs})
        if new:
            if self.shift:
                self.references([s[0] for s in new])
            direct = []
            for s in new:
                ref = self.refs.get(s[0])
                if ref is not None and s[1] >= ref["z_valid_m"]:
                    self._record(s, self._shifted(ref, s[1]))
                    self.n_shifted += 1
                else:
                    direct.append(s)
            if direct:
                for s, row in zip(direct, self._simulate(direct, **self.stops), strict=True):
                    self._record(s, row)
        return np.array([self.runs[s]["safe"] for s in starts], dtype=bool)

    def _record(self, s: Start, row: dict) -> None:
        row["z0_m"] = s[1]
        row["causes"] = self.causes(row)
        row["safe"] = not row["causes"]
        self.runs[s] = row

    def safe(self, speed: float, z: float) -> bool:
        return self.runs[(float(speed), float(z))]["safe"]

    def causes(self, row: dict) -> list[str]:
        """Why a run is unsafe (empty: safe)."""
        crit, j = self.res.spec["criteria"], self.judge
        causes = []
        if row["z_max_m"] > self.res.limit_depth_m:
            causes.append("depth")
        if j.broach and row["z_min_m"] < crit["broach_m"]:
            causes.append("broach")
        elif j.must_surface and row["end"] == "duration":
            causes.append("no_surface")
        if row["end"] == "sank":
            causes.append("sank")
        peak = max(abs(row["theta_max_rad"]), abs(row["theta_min_rad"]))
        if j.check_pitch and peak > self.res.peak_pitch_rad:
            causes.append("pitch")
        elif peak > MODEL_PITCH_RAD:
            causes.append("attitude")
        heel = max(abs(row["phi_max_rad"]), abs(row["phi_min_rad"]))
        if j.check_heel and heel > self.res.peak_heel_rad:
            causes.append("heel")
        return causes


Bracket = tuple[float, float, float]   # (speed, safe side z, unsafe side z)


def refine(cas: Casualty, brackets: list[Bracket], tol: float, points: int) -> list[Bracket]:
    """Batched bisection of (speed, safe_side, unsafe_side) brackets of one casualty.

    Each round evaluates ``points`` starts evenly inside every bracket wider than ``tol``, all
    in one batch; the new bracket is the first safe→unsafe step seen walking from the safe
    side.
    """
    brackets = [(float(u), float(a), float(b)) for u, a, b in brackets]
    while True:
        todo = [i for i, (_, a, b) in enumerate(brackets) if abs(b - a) > tol]
        if not todo:
            return brackets
        probes = {i: [float(z) for z in np.linspace(brackets[i][1], brackets[i][2],
                                                    points + 2)[1:-1]] for i in todo}
        cas.evaluate([(brackets[i][0], z) for i in todo for z in probes[i]])
        for i in todo:
            u, a, b = brackets[i]
            for z in probes[i]:
                if cas.safe(u, z):
                    a = z
                else:
                    b = z
                    break
            brackets[i] = (u, a, b)


def _bands(cas: Casualty, speeds: list[float], grid: np.ndarray, tol: float,
           points: int) -> list[dict]:
    """The safe band of one casualty at every speed over a coarse grid (ascending depths)."""
    g = [float(z) for z in grid]
    cas.evaluate([(u, z) for u in speeds for z in g])
    recs, todo = [], []
    for u in speeds:
        safe = [cas.safe(u, z) for z in g]
        rec: dict = {"speed_kn": u, "grid_m": g, "grid_safe": safe}
        recs.append(rec)
        if not any(safe):
            worst = sorted({c for z in g for c in cas.runs[(u, z)]["causes"]})
            rec.update(exists=False, z_top_m=None, z_bottom_m=None, top_open=False,
                       bottom_open=False, top_cause=None, bottom_cause=None,
                       top_unsafe_m=None, bottom_unsafe_m=None, nonmonotone_safe_m=[],
                       top_run=None, bottom_run=None,
                       reason=f"unsafe from every start depth {g[0]:g}–{g[-1]:g} m "
                              f"({' and '.join(worst)})")
            continue
        i0 = safe.index(True)
        i1 = i0
        while i1 + 1 < len(g) and safe[i1 + 1]:
            i1 += 1
        rec.update(exists=True, nonmonotone_safe_m=[g[i] for i in range(i1 + 1, len(g))
                                                     if safe[i]], reason="")
        rec["_edges"] = {}
        if i0 > 0:
            todo.append((len(recs) - 1, "top", (u, g[i0], g[i0 - 1])))
        else:
            rec["_edges"]["top"] = None
        if i1 < len(g) - 1:
            todo.append((len(recs) - 1, "bottom", (u, g[i1], g[i1 + 1])))
        else:
            rec["_edges"]["bottom"] = None
    for (i, which, _), br in zip(todo, refine(cas, [t[2] for t in todo], tol, points),
                                 strict=True):
        recs[i]["_edges"][which] = br
    for rec in recs:
        if not rec["exists"]:
            continue
        u = rec["speed_kn"]
        edges = rec.pop("_edges")
        top, bottom = edges["top"], edges["bottom"]
        rec.update(
            z_top_m=top[1] if top else g[0], top_open=top is None,
            z_bottom_m=bottom[1] if bottom else g[-1], bottom_open=bottom is None,
            top_cause=None if top is None else "+".join(cas.runs[(u, top[2])]["causes"]),
            bottom_cause=(None if bottom is None
                          else "+".join(cas.runs[(u, bottom[2])]["causes"])),
            top_unsafe_m=None if top is None else top[2],
            bottom_unsafe_m=None if bottom is None else bottom[2])
        rec["top_run"] = public_run(cas.runs[(u, rec["z_top_m"])])
        rec["bottom_run"] = public_run(cas.runs[(u, rec["z_bottom_m"])])
    return recs


def public_run(run: dict) -> dict:
    """A run's record in table units (m, s, deg)."""
    return {"z0_m": run["z0_m"], "peak_depth_m": run["z_max_m"], "t_peak_depth_s": run["t_z_max_s"],
            "min_depth_m": run["z_min_m"], "t_min_depth_s": run["t_z_min_s"],
            "pitch_max_deg": math.degrees(run["theta_max_rad"]),
            "pitch_min_deg": math.degrees(run["theta_min_rad"]),
            "heel_max_deg": math.degrees(max(abs(run["phi_max_rad"]), abs(run["phi_min_rad"]))),
            "end": run["end"], "t_end_s": run["t_end_s"], "u_end_mps": run["u_end_mps"],
            "zdot_end_mps": run["zdot_end_mps"], "causes": list(run["causes"]),
            "t_surface_s": (None if math.isnan(run.get("t_surface_s", math.nan))
                            else run["t_surface_s"]),
            "shifted": bool(run.get("shifted", False))}


def combine(res: Resolved, speed_kn: float, bands: dict[str, dict]) -> dict:
    """The combined boundaries at one speed from the casualties' safe bands there."""
    lim = res.spec["limits"]
    out = {"speed_kn": speed_kn, "z_max_m": None, "z_min_m": None, "limiting_casualty": None,
           "limiting_shallow": None, "limiting_cause": None, "safe": False, "reason": ""}
    missing = [k for k, b in bands.items() if not b["exists"]]
    if missing:
        out["reason"] = "; ".join(f"{k}: {bands[k]['reason']}" for k in missing)
        out["limiting_casualty"] = missing[0]
        return out
    deep = [(res.limit_depth_m, "limit_depth", None)]
    deep += [(b["z_bottom_m"], k, b["bottom_cause"]) for k, b in bands.items()
             if not b["bottom_open"]]
    shallow = [(lim["floor_m"], "floor")]
    shallow += [(b["z_top_m"], k) for k, b in bands.items() if not b["top_open"]]
    z_max, lim_deep, cause = min(deep, key=lambda t: t[0])   # first wins ties: the limit
    z_min, lim_shallow = max(shallow, key=lambda t: t[0])
    if lim_deep == "limit_depth":
        lim_deep = None          # every casualty is recoverable from the limit depth
    if z_min > z_max:
        out["reason"] = (f"no safe depth: shallow boundary {z_min:g} m ({lim_shallow}) is "
                         f"below the deep boundary {z_max:g} m ({lim_deep})")
        out["limiting_casualty"] = lim_deep
        return out
    out.update(z_max_m=z_max, z_min_m=z_min, limiting_casualty=lim_deep,
               limiting_shallow=lim_shallow, limiting_cause=cause, safe=True,
               reason="" if lim_deep else "recoverable from the limit depth")
    return out


def compute_histories(spec: dict, vehicle_path: str, vehicle_sha256: str, name: str,
                      edges: list[tuple[float, float, str]], record_every: int = 20) -> list[dict]:
    """Time histories of one casualty's edge runs (speed, start depth, "deep"/"shallow"), all
    in one batch, along exactly the path of the sweep's runs."""
    vehicle = _vehicle(vehicle_path, vehicle_sha256)
    cas = Casualty(vehicle, resolve(spec, vehicle), name)
    trs = casualty.histories(vehicle, cas.scenario, [e[0] for e in edges],
                             [e[1] for e in edges], record_every, **cas.stops)
    return [{"casualty": name, "speed_kn": u, "edge": edge, "z0_m": z0,
             "columns": ["t_s", *tr.state_names, *tr.input_names],
             "rows": np.column_stack([tr.t, tr.x, tr.u]).tolist(), "end": tr.meta["end"]}
            for (u, z0, edge), tr in zip(edges, trs, strict=True)]


def compute_casualty(spec: dict, vehicle_path: str, vehicle_sha256: str, name: str,
                     speeds: list[float] | None = None) -> dict:
    """One casualty's safe band at every speed of the spec. Plain data (floats, strings,
    lists), identical on every executor."""
    vehicle = _vehicle(vehicle_path, vehicle_sha256)
    res = resolve(spec, vehicle)
    s = spec["search"]
    speeds = speed_grid(spec) if speeds is None else [float(u) for u in speeds]
    cas = Casualty(vehicle, res, name)
    bands = _bands(cas, speeds, res.depth_grid(), s["tolerance_m"], s["points_per_round"])
    runs_per_speed = {u: 0 for u in speeds}
    for (u, _z) in cas.runs:
        runs_per_speed[u] += 1
    for b in bands:
        b["n_runs"] = runs_per_speed[b["speed_kn"]]
    return {"casualty": name, "bands": bands, "n_runs": cas.n_runs,
            "n_steps": cas.n_steps, "n_shifted": cas.n_shifted,
            "depth_shift": {repr(u): cas.refs.get(u) is not None for u in speeds}}
