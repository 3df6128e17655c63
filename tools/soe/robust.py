"""The robust SOE: per speed, the boundary that holds for a stated share of perturbed vehicles.

The spec's ``[robust]`` section declares distributions for uncertain values: captive-model
coefficients of the vehicle file (Roddy 1990's quoted uncertainties), HP-air pressure, crew
reaction delays and the hole size. :func:`draws` turns the seed into N samples of relative
factors (numpy PCG64; one uniform stream, normal draws by the inverse CDF, clipped at
``truncate_sd``), the same on every machine. Each sample is a perturbed vehicle (the vehicle
file's values times the factors, a new model of the same family) and a perturbed spec.

:func:`robust_sweep` finds the robust boundaries by a count-based bisection over the samples,
one per speed and side: the robust deep boundary is the k-th shallowest of the N sample
boundaries, with k the largest order statistic that is a lower tolerance bound for ``share``
of the population with ``confidence`` (distribution-free: P(Binomial(N, 1 − share) ≥ k) ≥
confidence), and never deeper than the nominal boundary; the shallow boundary likewise from
the deep end. Only that order statistic matters, so no sample's own boundary is searched:
the search probes one depth per speed and side in every round (first the nominal edge: if
fewer than k samples fail there, the nominal boundary is the robust one; then inwards by 4,
16, 64 … m, then bisection to the spec's tolerance) and runs only the samples whose verdict
there is not yet implied by an earlier round (a sample safe from a start is safe from every
start inside it, one unsafe is unsafe outside it: verdicts are monotone in start depth, as
the nominal search checks on its grid).

A sample's verdict at a probe (:func:`probe_sample`) is that of every casualty whose nominal
edge lies within ``robust.check_margin_m`` of the nominal boundary, nearest first; the first
probe of each side runs them all, later ones stop at the first unsafe. Casualties farther than
that are not run in the samples (the spec's stated assumption: no perturbation moves one
casualty's edge by that much more than the limiting one's). Depth-invariant casualties are
answered by their depth-shift reference run (:mod:`tools.soe.boundary`), which the sample keeps
between rounds with its trims.
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.special import ndtri
from scipy.stats import binom

from subeps.sim import casualty as C
from subeps.sim.schema import SchemaError
from subeps.sim.vehicle import Vehicle
from subeps.tools.soe.boundary import Casualty, _vehicle
from subeps.tools.soe.spec import SECTIONS, resolve

# ---------------------------------------------------------------------------------------------
# Draws and perturbed models
# ---------------------------------------------------------------------------------------------

def perturbation_keys(spec: dict) -> list[tuple[str, str, dict]]:
    """(target, dotted key, distribution) for every perturbed value, in the spec's order."""
    out = []
    for p in spec["robust"]["perturbation"]:
        for key in (k.strip() for k in p["keys"].split(",")):
            if key:
                out.append((p["target"], key, p))
    return out


def draws(spec: dict, samples: int) -> list[dict[str, float]]:
    """``samples`` dicts {"<target>:<key>": relative factor}, from the spec's seed."""
    keys = perturbation_keys(spec)
    rob = spec["robust"]
    rng = np.random.Generator(np.random.PCG64(rob["seed"]))
    u = rng.random((samples, len(keys)))
    out = []
    for i in range(samples):
        f = {}
        for j, (target, key, p) in enumerate(keys):
            if p["distribution"] == "normal":
                e = float(np.clip(ndtri(u[i, j]), -rob["truncate_sd"], rob["truncate_sd"]))
                f[f"{target}:{key}"] = 1.0 + p["rel_sd"] * e
            else:
                f[f"{target}:{key}"] = 1.0 + p["rel_low"] + (p["rel_high"] - p["rel_low"]) * u[i, j]
        out.append(f)
    return out


def scaled(spec: dict, scale: float) -> dict:
    """A copy of ``spec`` with every spread multiplied by ``scale`` (0: no uncertainty)."""
    s = copy.deepcopy(spec)
    for p in s["robust"]["perturbation"]:
        for k in ("rel_sd", "rel_low", "rel_high"):
            if p[k] is not None:
                p[k] = p[k] * scale
    return s


def check_keys(spec: dict, vehicle: Vehicle, file: str = "spec") -> None:
    """Every perturbed key names a number of the vehicle file or the spec."""
    for target, key, p in perturbation_keys(spec):
        where = f"{file}: robust.perturbation ({p['keys']!r}) key {key!r}"
        if p["distribution"] == "normal" and p["rel_sd"] * spec["robust"]["truncate_sd"] >= 1.0:
            raise SchemaError(f"{where}: rel_sd × truncate_sd must stay below 1 (a factor ≤ 0 "
                              "flips the sign)")
        section, _, name = key.partition(".")
        if target == "vehicle":
            tree = vehicle.values.get(section)
            items = tree if isinstance(tree, list) else [tree]
            if not name or not items or any(not isinstance(t, dict) or not isinstance(
                    t.get(name), float) for t in items):
                raise SchemaError(f"{where}: not a number of vehicle {vehicle.name} "
                                  f"({vehicle.path.name})")
        else:
            sections = SECTIONS if section == "casualties" else (section,)
            if name not in ("reaction_delay_s", "detection_delay_s", "hole_area_m2") or any(
                    s not in spec or not isinstance(spec[s].get(name), float) for s in sections):
                raise SchemaError(f"{where}: allowed spec keys are casualties.reaction_delay_s, "
                                  "casualties.detection_delay_s, <casualty>.reaction_delay_s, "
                                  "<casualty>.detection_delay_s, flooding.hole_area_m2")


def perturbed_vehicle(vehicle: Vehicle, factors: dict[str, float]) -> Vehicle:
    """The vehicle with its file's values times the ``vehicle:`` factors (a new model of the
    same family; ``sha256`` stays the file's, the trim cache tells them apart)."""
    values = copy.deepcopy(vehicle.values)
    for k, f in factors.items():
        target, key = k.split(":", 1)
        if target != "vehicle":
            continue
        section, name = key.split(".", 1)
        items = values[section] if isinstance(values[section], list) else [values[section]]
        for item in items:
            item[name] = item[name] * f
    return Vehicle(vehicle.path, vehicle.model, values, vehicle.sources)


def perturbed_spec(spec: dict, factors: dict[str, float]) -> dict:
    """The spec with the ``spec:`` factors applied."""
    s = copy.deepcopy(spec)
    for k, f in factors.items():
        target, key = k.split(":", 1)
        if target != "spec":
            continue
        section, name = key.split(".", 1)
        for sec in (SECTIONS if section == "casualties" else (section,)):
            s[sec][name] = s[sec][name] * f
    return s


# ---------------------------------------------------------------------------------------------
# One round of one sample: verdicts at probe depths
# ---------------------------------------------------------------------------------------------

DEEP, SHALLOW = "deep", "shallow"


def search_plan(spec: dict, vehicle: Vehicle, results: list[dict]) -> dict:
    """What every sample needs from the nominal sweep: per speed the nominal boundaries and,
    for each side, the casualties judged there, nominal edge nearest first (the order they are
    tried): on the deep side those whose bottom edge lies within ``robust.check_margin_m`` of
    the nominal z_max, on the shallow side those whose top edge lies within it of the nominal
    z_min, and every broach casualty."""
    res = resolve(spec, vehicle)
    far = spec["robust"]["check_margin_m"]
    speeds, sides = [], []
    for r in results:
        speeds.append(r["speed_kn"])
        if r["z_max_m"] is None:
            sides.append(None)
            continue
        deep, shallow = [], []
        for name, b in r["casualties"].items():
            if b["z_bottom_m"] <= r["z_max_m"] + far:
                deep.append((b["z_bottom_m"], name))
            if (b["top_open"] and res.judges[name].broach) or (
                    not b["top_open"] and b["z_top_m"] >= r["z_min_m"] - far):
                shallow.append((-b["z_top_m"], name))
        sides.append({DEEP: [n for _, n in sorted(deep)],
                      SHALLOW: [n for _, n in sorted(shallow)]})
    return {"speeds": speeds, "sides": sides,
            "z_max_m": [r["z_max_m"] for r in results],
            "z_min_m": [r["z_min_m"] for r in results]}


def side_causes(causes: list[str], side: str) -> list[str]:
    """The causes that count on one side: a broach bounds the band from above (shallow side),
    every other cause (depth, no surface, pitch, heel) from below (deep side)."""
    return [c for c in causes if (c == "broach") == (side == SHALLOW)]


def probe_sample(spec: dict, vehicle_path: str, vehicle_sha256: str, index: int,
                 factors: dict[str, float], plan: dict, probes: list, state: dict) -> dict:
    """Verdicts of one perturbed sample at probe depths (plain data, the same on every
    executor).

    ``probes``: [speed index, side, depth, exhaustive] each; the sample is safe at a deep-side
    probe if no deep-side casualty of the plan fails from that start on a deep-side cause
    (:func:`side_causes`; shallow side likewise with a broach). The casualties are tried
    nearest first and the first unsafe one decides; an
    ``exhaustive`` probe runs them all, so that later, shallower probes of the deep side (or
    deeper ones of the shallow side) find the others already safe. ``state`` carries what the
    sample learnt in earlier rounds (its trims, depth-shift references and per casualty the
    deepest safe / shallowest unsafe start of each side), so nothing is run twice.
    """
    base = _vehicle(vehicle_path, vehicle_sha256)
    vehicle = perturbed_vehicle(base, factors)
    res = resolve(perturbed_spec(spec, factors), vehicle)
    key = C.vehicle_key(vehicle)
    for u, (x, uu) in state.get("trims", {}).items():
        C._TRIMS[(key, float(u))] = (np.array(x), np.array(uu))
    cas: dict[str, Casualty] = {}
    for name in res.scenarios:
        c = Casualty(vehicle, res, name)
        c.check_shift = False                  # the nominal sweep checked the depth shift
        c.refs = {float(u): ref for u, ref in state.get("refs", {}).get(name, {}).items()}
        cas[name] = c
    bounds = copy.deepcopy(state.get("bounds", {}))    # name -> "side:i" -> [safe, unsafe]

    def known(name, side, i, z):
        b = bounds.get(name, {}).get(f"{side}:{i}")
        if b is None:
            return None
        safe, unsafe = b
        if side == DEEP:
            if safe is not None and z <= safe:
                return True
            if unsafe is not None and z >= unsafe:
                return False
        else:
            if safe is not None and z >= safe:
                return True
            if unsafe is not None and z <= unsafe:
                return False
        return None

    def note(name, side, i, z, ok):
        b = bounds.setdefault(name, {}).setdefault(f"{side}:{i}", [None, None])
        deeper = (lambda a, c: a >= c) if side == DEEP else (lambda a, c: a <= c)
        if ok and (b[0] is None or deeper(z, b[0])):
            b[0] = z
        if not ok and (b[1] is None or deeper(b[1], z)):
            b[1] = z

    answers: list = [None] * len(probes)
    causes: dict[int, tuple[str, str]] = {}
    while True:
        want: dict[str, list[tuple[int, float, float, str]]] = {}
        for j, (i, side, z, exhaustive) in enumerate(probes):
            if answers[j] is not None:
                continue
            order = plan["sides"][i][side]
            verdicts = [known(n, side, i, z) for n in order]
            first_bad = next((n for n, v in zip(order, verdicts, strict=True) if v is False),
                             None)
            unknown = [n for n, v in zip(order, verdicts, strict=True) if v is None]
            if first_bad is not None and not (exhaustive and unknown):
                answers[j] = False
                causes[j] = (first_bad, "")
                continue
            if not unknown:
                answers[j] = True
                continue
            for n in (unknown if exhaustive else unknown[:1]):
                want.setdefault(n, []).append((j, plan["speeds"][i], z, side))
        if not want:
            break
        for name, todo in want.items():
            c = cas[name]
            c.evaluate([(u, z) for _, u, z, _ in todo])
            for j, u, z, side in todo:
                bad = side_causes(c.runs[(float(u), float(z))]["causes"], side)
                note(name, side, probes[j][0], z, not bad)
                if bad and j not in causes:
                    causes[j] = (name, "+".join(bad))
    trims = {repr(u): [x.tolist(), uu.tolist()] for (k, u), (x, uu) in C._TRIMS.items()
             if k == key}
    refs = {n: {repr(u): ref for u, ref in c.refs.items() if ref is not None}
            for n, c in cas.items() if c.refs}
    return {"index": index,
            "answers": [[bool(a), *(causes.get(j, (None, None)))]
                        for j, a in enumerate(answers)],
            "state": {"trims": trims, "refs": refs, "bounds": bounds},
            "n_runs": sum(c.n_runs for c in cas.values()),
            "n_steps": sum(c.n_steps for c in cas.values())}


# ---------------------------------------------------------------------------------------------
# The count-based search over the samples
# ---------------------------------------------------------------------------------------------

class _CountSearch:
    """The robust edge of one side at one speed: the deepest start (deep side; the shallowest
    for the shallow side) at which fewer than k samples are unsafe, to the tolerance.

    Probes start at the nominal edge (if fewer than k samples fail there, the robust edge is
    the nominal one), step inwards by 4, 16, 64 … m until fewer than k fail, then bisect.
    ``d`` = +1 deep (inwards is shallower), −1 shallow."""

    def __init__(self, i: int, side: str, start: float, inner: float, k: int, tol: float):
        self.i, self.side, self.k, self.tol = i, side, k, tol
        self.d = +1 if side == DEEP else -1
        self.start, self.inner = start, inner
        self.ok: float | None = None        # probe with fewer than k unsafe (inside)
        self.bad: float | None = None       # probe with k or more unsafe (outside)
        self.step = 0
        self.z = start
        self.done = False
        self.result: float | None = None
        self.counts: dict[float, int] = {}
        self.first = True

    def update(self, count: int) -> None:
        self.counts[self.z] = count
        self.first = False
        if count < self.k:
            self.ok = self.z
        else:
            self.bad = self.z
        if self.ok is not None and self.bad is None:       # the nominal edge holds
            self.done, self.result = True, self.ok
        elif self.ok is None:
            if self.z == self.inner:                        # unsafe down to the inner end
                self.done = True
                return
            self.z = self._clamp(self.z - self.d * 4.0 ** (self.step + 1))
            self.step += 1
        elif abs(self.bad - self.ok) <= self.tol:
            self.done, self.result = True, self.ok
        else:
            self.z = 0.5 * (self.ok + self.bad)

    def _clamp(self, z: float) -> float:
        return max(z, self.inner) if self.d > 0 else min(z, self.inner)


def robust_sweep(spec: dict, vehicle: Vehicle, results: list[dict], samples: int,
                 run_chunks) -> dict:
    """Draw ``samples`` perturbed vehicles and find, per speed, the robust boundaries by a
    count-based search over them (``run_chunks`` runs a list of (fn, *args) calls on the
    sweep's executor and returns the results in call order)."""
    check_keys(spec, vehicle)
    rob = spec["robust"]
    k, achieved, met = order_statistic(samples, rob["share"], rob["confidence"])
    tol = spec["search"]["tolerance_m"]
    factors = draws(spec, samples)
    plan = search_plan(spec, vehicle, results)
    searches = []
    for i, r in enumerate(results):
        if r["z_max_m"] is None:
            continue
        searches.append(_CountSearch(i, DEEP, r["z_max_m"], r["z_min_m"], k, tol))
        searches.append(_CountSearch(i, SHALLOW, r["z_min_m"], r["z_max_m"], k, tol))
    # per sample and search: the combined verdict's bounds [deepest safe, shallowest unsafe]
    # (deep side; mirrored for the shallow side), and why it failed where it did
    known = [[[None, None] for _ in searches] for _ in range(samples)]
    why: list[list[dict]] = [[{} for _ in searches] for _ in range(samples)]
    states: list[dict] = [{} for _ in range(samples)]
    args = (spec, str(vehicle.path), vehicle.sha256)
    n_runs = n_steps = rounds = 0
    while not all(s.done for s in searches):
        rounds += 1
        live = [(j, s) for j, s in enumerate(searches) if not s.done]
        calls, asked = [], []
        for n in range(samples):
            probes, idx = [], []
            for j, s in live:
                safe, unsafe = known[n][j]
                inside = (lambda a, b: a <= b) if s.d > 0 else (lambda a, b: a >= b)
                if (safe is not None and inside(s.z, safe)) or (
                        unsafe is not None and inside(unsafe, s.z)):
                    continue
                probes.append([s.i, s.side, s.z, s.first])
                idx.append(j)
            if probes:
                calls.append((probe_sample, *args, n, factors[n], plan, probes, states[n]))
                asked.append((n, idx))
        out = run_chunks(calls)
        for (n, idx), o in zip(asked, out, strict=True):
            states[n] = o["state"]
            n_runs += o["n_runs"]
            n_steps += o["n_steps"]
            for j, (ok, cas_name, cause) in zip(idx, o["answers"], strict=True):
                s = searches[j]
                b = known[n][j]
                if ok:
                    b[0] = s.z if b[0] is None else (max(b[0], s.z) if s.d > 0
                                                     else min(b[0], s.z))
                else:
                    b[1] = s.z if b[1] is None else (min(b[1], s.z) if s.d > 0
                                                     else max(b[1], s.z))
                    why[n][j][s.z] = (cas_name, cause)
        for j, s in live:
            unsafe = 0
            for n in range(samples):
                bad = known[n][j][1]
                if bad is not None and ((s.d > 0 and bad <= s.z) or (s.d < 0 and bad >= s.z)):
                    unsafe += 1
            s.update(unsafe)
    return reduce_searches(spec, results, searches, why, samples, k, achieved, met,
                           {"n_runs": n_runs, "n_steps": n_steps, "rounds": rounds})


def reduce_searches(spec, results, searches, why, samples, k, achieved, met, work) -> dict:
    """The robust table part from the finished searches."""
    rob = spec["robust"]
    n_sp = len(results)
    out = {"z_max_m": [None] * n_sp, "z_min_m": [None] * n_sp,
           "limiting_casualty": [None] * n_sp, "limiting_shallow": [None] * n_sp,
           "limiting_cause": [None] * n_sp,
           "share_unsafe_at_nominal_z_max": [None] * n_sp,
           "share_unsafe_at_nominal_z_min": [None] * n_sp}
    for j, s in enumerate(searches):
        r = results[s.i]
        deep = s.side == DEEP
        out["share_unsafe_at_nominal_" + ("z_max" if deep else "z_min")][s.i] = (
            s.counts.get(s.start, 0) / samples)
        if s.result is None:
            continue
        out["z_max_m" if deep else "z_min_m"][s.i] = s.result
        if s.bad is None:           # the nominal edge holds for the share: its casualty
            name = r["limiting_casualty"] if deep else r["limiting_shallow"]
            cause = r["limiting_cause"] if deep else None
        else:                       # the casualty of the samples failing just outside
            tally: dict[str, int] = {}
            causes: dict[str, str] = {}
            for n in range(samples):
                w = why[n][j].get(s.bad)
                if w is not None:
                    tally[w[0]] = tally.get(w[0], 0) + 1
                    if w[1]:
                        causes.setdefault(w[0], w[1])
            name = max(sorted(tally), key=lambda x: tally[x]) if tally else None
            cause = causes.get(name)
        if deep:
            out["limiting_casualty"][s.i], out["limiting_cause"][s.i] = name, cause
        else:
            out["limiting_shallow"][s.i] = name
    for i in range(n_sp):                       # a side without a robust edge: no safe depth
        if out["z_max_m"][i] is None or out["z_min_m"][i] is None or (
                out["z_min_m"][i] > out["z_max_m"][i]):
            out["z_max_m"][i] = out["z_min_m"][i] = None
    return {"samples": samples, "seed": rob["seed"], "share": rob["share"],
            "confidence": rob["confidence"], "order_statistic": k,
            "confidence_achieved": achieved, "confidence_met": met, **out, **work}


def order_statistic(samples: int, share: float, confidence: float) -> tuple[int, float, bool]:
    """(k, achieved confidence, met): the k-th smallest of ``samples`` values is a lower
    bound for ``share`` of the population with the achieved confidence P(Binom(N, 1 − share)
    ≥ k); k is the largest meeting ``confidence``, else 1."""
    best = None
    for k in range(1, samples + 1):
        c = float(binom.sf(k - 1, samples, 1.0 - share))
        if c >= confidence:
            best = (k, c)
        else:
            break
    if best is None:
        return 1, float(binom.sf(0, samples, 1.0 - share)), False
    return best[0], best[1], True
