"""The SOE boundaries at one speed: a coarse batch grid over start depth, then batched bisection.

For each casualty, every start depth z0 gets a verdict: *safe* when the run stays within the
criteria (deep casualties: peak depth ≤ the limit depth, and where the spec says so the run
reaches the surface within its duration; jam to rise: never above the broach depth; and where
the spec says so, |pitch| ≤ the peak-pitch limit). The coarse grid of starts
runs as one batch. The **safe band** is the first run of safe grid points from the shallow end;
each of its edges that borders an unsafe grid point is refined by batched bisection (each round
runs ``points_per_round`` starts evenly inside every open bracket, all in one batch) until the
bracket is no wider than the tolerance; the edge is the safe side of the final bracket. Safe
grid points beyond the band are reported (``nonmonotone_safe_m``), never silently used.
Whatever the criteria, a run whose |pitch| passes 85° has left the range of the plant's Euler
angles and is unsafe (cause "attitude").

Combined at the speed: z_max = the shallowest deep edge over the casualties (jam to dive and
flooding; jam to rise too if its pitch fails deeper), z_min = the deepest of the operating
floor and the shallow edges (jam to rise). No band for some casualty, or z_min > z_max, means
no safe depth at that speed (z_max = z_min = None with the reason).

:func:`compute_speed` is the unit of work of a sweep: a pure function of (spec, vehicle file,
speed) returning plain JSON-ready data, so every executor computes the same numbers.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from subeps.sim import casualty
from subeps.sim.vehicle import Vehicle, load_vehicle
from subeps.tools.soe.spec import Resolved, resolve

DEEP = ("jam_dive", "flooding")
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


class Casualty:
    """One casualty's verdict function at one speed (runs batches, remembers every start)."""

    def __init__(self, vehicle: Vehicle, res: Resolved, name: str, speed_kn: float):
        self.vehicle, self.res, self.name, self.speed_kn = vehicle, res, name, speed_kn
        self.scenario = res.scenarios[name]
        crit = res.spec["criteria"]
        self.check_pitch = res.spec[name]["check_pitch"]
        pitch = res.peak_pitch_rad if self.check_pitch else MODEL_PITCH_RAD
        if name == "jam_rise":
            self.stops = {"surface_m": crit["broach_m"], "pitch_stop_rad": pitch}
        else:
            self.stops = {"surface_m": crit["surface_m"], "z_stop_m": res.limit_depth_m,
                          "pitch_stop_rad": pitch}
        self.runs: dict[float, dict] = {}
        self.n_runs = 0
        self.n_steps = 0

    def evaluate(self, depths) -> np.ndarray:
        """Run the starts not yet run (one batch); return their safe verdicts."""
        depths = [float(z) for z in depths]
        new = sorted({z for z in depths if z not in self.runs})
        if new:
            out = casualty.run(self.vehicle, self.scenario, np.full(len(new), self.speed_kn),
                               np.array(new), **self.stops)
            self.n_runs += len(new)
            self.n_steps += int(np.rint(out.t_end_s / self.scenario.dt_s).sum())
            for i, z in enumerate(new):
                row = out.row(i)
                row["z0_m"] = z
                row["causes"] = self._causes(row)
                row["safe"] = not row["causes"]
                self.runs[z] = row
        return np.array([self.runs[z]["safe"] for z in depths], dtype=bool)

    def _causes(self, row: dict) -> list[str]:
        causes = []
        if self.name == "jam_rise":
            if row["z_min_m"] < self.res.spec["criteria"]["broach_m"]:
                causes.append("broach")
        else:
            if row["z_max_m"] > self.res.limit_depth_m:
                causes.append("depth")
            elif self.res.spec[self.name]["must_surface"] and row["end"] == "duration":
                causes.append("no_surface")
        peak = max(abs(row["theta_max_rad"]), abs(row["theta_min_rad"]))
        if self.check_pitch and peak > self.res.peak_pitch_rad:
            causes.append("pitch")
        elif peak > MODEL_PITCH_RAD:
            causes.append("attitude")
        return causes


def refine(cas: Casualty, brackets: list[tuple[float, float]], tol: float,
           points: int) -> list[tuple[float, float]]:
    """Batched bisection of several (safe_side, unsafe_side) brackets of one casualty.

    Each round evaluates ``points`` starts evenly inside every bracket wider than ``tol`` in
    one batch; the new bracket is the first safe→unsafe step seen walking from the safe side.
    """
    brackets = [(float(a), float(b)) for a, b in brackets]
    while True:
        todo = [i for i, (a, b) in enumerate(brackets) if abs(b - a) > tol]
        if not todo:
            return brackets
        probes = {i: [float(z) for z in np.linspace(brackets[i][0], brackets[i][1],
                                                    points + 2)[1:-1]] for i in todo}
        cas.evaluate([z for i in todo for z in probes[i]])
        for i in todo:
            a, b = brackets[i]
            for z in probes[i]:
                if cas.runs[z]["safe"]:
                    a = z
                else:
                    b = z
                    break
            brackets[i] = (a, b)


def _band(cas: Casualty, grid: np.ndarray, tol: float, points: int) -> dict:
    """The safe band of one casualty over a coarse grid of start depths (ascending)."""
    safe = cas.evaluate(grid)
    g = [float(z) for z in grid]
    rec: dict = {"grid_m": g, "grid_safe": [bool(s) for s in safe]}
    if not safe.any():
        worst = sorted({c for z in g for c in cas.runs[z]["causes"]})
        rec.update(exists=False, z_top_m=None, z_bottom_m=None, top_open=False,
                   bottom_open=False, top_cause=None, bottom_cause=None,
                   nonmonotone_safe_m=[], top_run=None, bottom_run=None,
                   reason=f"unsafe from every start depth {g[0]:g}–{g[-1]:g} m "
                          f"({' and '.join(worst)})")
        return rec
    i0 = int(np.argmax(safe))
    i1 = i0
    while i1 + 1 < len(g) and safe[i1 + 1]:
        i1 += 1
    brackets, which = [], []
    if i0 > 0:
        brackets.append((g[i0], g[i0 - 1]))
        which.append("top")
    if i1 < len(g) - 1:
        brackets.append((g[i1], g[i1 + 1]))
        which.append("bottom")
    edges = dict(zip(which, refine(cas, brackets, tol, points), strict=True))
    top, bottom = edges.get("top"), edges.get("bottom")
    rec.update(
        exists=True,
        z_top_m=top[0] if top else g[0], top_open=top is None,
        z_bottom_m=bottom[0] if bottom else g[-1], bottom_open=bottom is None,
        top_cause=None if top is None else "+".join(cas.runs[top[1]]["causes"]),
        bottom_cause=None if bottom is None else "+".join(cas.runs[bottom[1]]["causes"]),
        top_unsafe_m=None if top is None else top[1],
        bottom_unsafe_m=None if bottom is None else bottom[1],
        nonmonotone_safe_m=[g[i] for i in range(i1 + 1, len(g)) if safe[i]],
        reason="")
    rec["top_run"] = _public(cas.runs[rec["z_top_m"]])
    rec["bottom_run"] = _public(cas.runs[rec["z_bottom_m"]])
    return rec


def _public(run: dict) -> dict:
    """A run's record in table units (m, s, deg)."""
    return {"z0_m": run["z0_m"], "peak_depth_m": run["z_max_m"], "t_peak_depth_s": run["t_z_max_s"],
            "min_depth_m": run["z_min_m"], "t_min_depth_s": run["t_z_min_s"],
            "pitch_max_deg": math.degrees(run["theta_max_rad"]),
            "pitch_min_deg": math.degrees(run["theta_min_rad"]),
            "end": run["end"], "t_end_s": run["t_end_s"], "u_end_mps": run["u_end_mps"]}


def combine(res: Resolved, speed_kn: float, bands: dict[str, dict]) -> dict:
    """The combined boundaries at one speed from the casualties' safe bands."""
    lim = res.spec["limits"]
    out = {"speed_kn": speed_kn, "z_max_m": None, "z_min_m": None, "limiting_casualty": None,
           "limiting_shallow": None, "safe": False, "reason": ""}
    missing = [k for k, b in bands.items() if not b["exists"]]
    if missing:
        out["reason"] = "; ".join(f"{k}: {bands[k]['reason']}" for k in missing)
        return out
    deep = [(res.limit_depth_m, "limit_depth")]
    for k, b in bands.items():
        if k in DEEP or not b["bottom_open"]:
            deep.append((b["z_bottom_m"], k))
    shallow = [(lim["floor_m"], "floor")]
    for k, b in bands.items():
        if k == "jam_rise" or not b["top_open"]:
            shallow.append((b["z_top_m"], k))
    z_max, lim_deep = min(deep, key=lambda t: t[0])       # first wins ties: limit, jam, flood
    z_min, lim_shallow = max(shallow, key=lambda t: t[0])
    if lim_deep == "limit_depth":
        # every deep casualty is recoverable from the limit depth: none limits
        lim_deep = None
    if z_min > z_max:
        out["reason"] = (f"no safe depth: shallow boundary {z_min:g} m ({lim_shallow}) is "
                         f"below the deep boundary {z_max:g} m ({lim_deep})")
        return out
    out.update(z_max_m=z_max, z_min_m=z_min, limiting_casualty=lim_deep,
               limiting_shallow=lim_shallow, safe=True,
               reason="" if lim_deep else "recoverable from the limit depth")
    return out


def compute_speed(spec: dict, vehicle_path: str, vehicle_sha256: str, speed_kn: float,
                  record_every: int = 20) -> dict:
    """Every casualty's safe band at one speed, the combined boundaries and the time histories
    of the edge runs. Plain data (floats, strings, lists), identical on every executor."""
    vehicle = _vehicle(vehicle_path, vehicle_sha256)
    res = resolve(spec, vehicle)
    s = spec["search"]
    bands, histories, n_runs, n_steps = {}, {}, 0, 0
    for name in res.scenarios:
        cas = Casualty(vehicle, res, name, speed_kn)
        grid = res.rise_grid() if name == "jam_rise" else res.deep_grid()
        bands[name] = _band(cas, grid, s["tolerance_m"], s["points_per_round"])
        n_runs += cas.n_runs
        n_steps += cas.n_steps
        bands[name]["n_runs"] = cas.n_runs
        b = bands[name]
        edges = []
        if b["exists"]:
            # the edge that bounds the SOE (deep for the deep casualties, shallow for the jam to
            # rise) always, the other one where it was refined
            main, other = ("z_top_m", "z_bottom_m") if name == "jam_rise" else ("z_bottom_m",
                                                                                 "z_top_m")
            edges.append(main)
            if not b["top_open" if other == "z_top_m" else "bottom_open"]:
                edges.append(other)
        for key in edges:
            tr = casualty.history(vehicle, cas.scenario, speed_kn, b[key], record_every,
                                  **cas.stops)
            edge = "deep" if key == "z_bottom_m" else "shallow"
            histories[f"{name}:{edge}"] = {
                "casualty": name, "edge": edge, "z0_m": b[key],
                "columns": ["t_s", *tr.state_names, *tr.input_names],
                "rows": np.column_stack([tr.t, tr.x, tr.u]).tolist(), "end": tr.meta["end"]}
    result = combine(res, speed_kn, bands)
    for h in histories.values():
        h["limiting"] = bool(
            (h["edge"] == "deep" and result["limiting_casualty"] == h["casualty"])
            or (h["edge"] == "shallow" and result["limiting_shallow"] == h["casualty"]))
    result["casualties"] = bands
    result["histories"] = histories
    result["n_runs"] = n_runs
    result["n_steps"] = n_steps
    return result
