"""The SOE specification: what is swept, which casualties, which recoveries, which criteria.

A spec file is TOML validated with :mod:`sim.schema` like the vehicle files: unknown, missing
and mistyped keys are errors naming the file and the dotted key. ``default_spec.toml`` beside
this module is the shipped default, every value with its reason. Lists of MBT groups and of
compartments are strings ("all", "none" or names separated by commas) and are checked against
the vehicle when the spec is resolved (:func:`resolve`).

Casualties (sections): the jams ``jam_dive``, ``jam_rise`` (stern planes), ``sail_jam_dive``,
``sail_jam_rise`` (sail planes), ``rudder_jam``, each a surface running away to an angle with
its recovery; and ``flooding``, one hole size and one emergency rise applied to every
compartment it names (casualties ``flooding_<compartment>``). Every casualty is judged on the
peak depth, the peak pitch and the peak heel over the whole depth range; a jam towards rise
also on broaching, a flooding also on reaching the surface. ``[robust]`` declares the
distributions of the uncertain model and scenario values for the robust SOE
(:mod:`tools.soe.robust`).
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from subeps.firmware_py.signals import KNOT_MPS
from subeps.sim import casualty
from subeps.sim.schema import Field, SchemaError, validate_tree
from subeps.sim.vehicle import Vehicle

DEFAULT_SPEC = Path(__file__).with_name("default_spec.toml")
SPEC_VERSION = 2

JAMS = ("jam_dive", "jam_rise", "sail_jam_dive", "sail_jam_rise", "rudder_jam")
SECTIONS = (*JAMS, "flooding")
PLANE_LAWS = (*casualty.PLANE_ORDERS, "depth_hold")


def _f(unit: str, doc: str, **kw) -> Field:
    return Field("float", unit=unit, doc=doc, **kw)


def _opt(kind: str, unit: str, doc: str, default=None, **kw) -> Field:
    return Field(kind, required=False, default=default, unit=unit, doc=doc, **kw)


_DELAYS = {
    "detection_delay_s": _f("s", "from the casualty to its detection (the firmware's "
                            "required detection time)", min=0.0),
    "reaction_delay_s": _f("s", "from the detection to the recovery orders taking effect",
                           min=0.0),
}
_RUN = {
    "duration_s": _f("s", "length of each run from t = 0", min=1.0),
    "enabled": _opt("bool", "", "include this casualty in the SOE", default=True),
    "check_pitch": _opt("bool", "", "apply criteria.peak_pitch_deg to this casualty",
                        default=True),
    "check_heel": _opt("bool", "", "apply criteria.peak_heel_deg to this casualty",
                       default=True),
    "must_surface": _opt("bool", "", "a start is safe only if its run also reaches "
                         "criteria.surface_m within duration_s", default=False),
    "broach": _opt("bool", "", "rising above criteria.broach_m is unsafe (else it ends the "
                   "run as recovered)", default=False),
}
_JAM = {
    **_DELAYS, **_RUN,
    "surface": Field("str", doc="the surface that jams", choices=casualty.SURFACES),
    "jam_deg": _f("deg", "jam angle (planes: positive = dive; rudder: positive = its "
                  "positive sense)", min=-89.0, max=89.0),
    "shaft": Field("str", doc="shaft order of the recovery: crash_stop (full astern), stop, "
                   "hold (the order before the casualty)", choices=("crash_stop", "stop",
                                                                    "hold")),
    "stop_shaft_below_kn": _opt("float", "kn", "a crash stop ends with the shaft stopped once "
                                "the log speed is below this", min=-20.0),
    "stop_shaft_above_m": _opt("float", "m", "... or once the boat is above this depth "
                               "(whichever comes first; a crash stop needs one of the two)",
                               min=0.0),
    "stern_planes": _opt("str", "", "stern-plane order of the recovery", default="hold",
                         choices=PLANE_LAWS),
    "sail_planes": _opt("str", "", "sail-plane order of the recovery", default="hold",
                        choices=PLANE_LAWS),
    "blow": Field("str", doc="MBT groups blown: all, none or names (comma separated)"),
}
_PERTURBATION = {
    "target": Field("str", doc="what the keys name: vehicle (vehicle file keys) or spec "
                    "(spec keys; section 'casualties' = every casualty section)",
                    choices=("vehicle", "spec")),
    "keys": Field("str", doc="dotted keys (comma separated); each gets its own draw"),
    "distribution": Field("str", doc="normal (relative sd) or uniform (relative bounds)",
                          choices=("normal", "uniform")),
    "rel_sd": _opt("float", "-", "normal: relative standard deviation", min=0.0, max=0.5),
    "rel_low": _opt("float", "-", "uniform: lower bound of the relative change", min=-0.9,
                    max=0.0),
    "rel_high": _opt("float", "-", "uniform: upper bound of the relative change", min=0.0,
                     max=2.0),
    "source": Field("str", doc="where the spread comes from"),
}

SCHEMA = {
    "spec_version": Field("int", doc="version of the spec format", choices=(SPEC_VERSION,)),
    "name": Field("str", doc="short name of the spec"),
    "description": Field("str", doc="one line saying what this spec is for"),
    "speeds": {
        "min_kn": _f("kn", "lowest speed of the grid", min=0.1),
        "max_kn": _f("kn", "highest speed of the grid", min=0.1),
        "step_kn": _f("kn", "grid spacing", min=0.01),
    },
    "search": {
        "coarse_step_m": _f("m", "spacing of the coarse batch grid over start depth, from "
                            "limits.floor_m to the limit depth", min=0.1),
        "tolerance_m": _f("m", "final width of the bisection bracket (the SOE: ≤ 0.5 m)",
                          min=0.01, max=20.0),
        "points_per_round": Field("int", doc="start depths per batched bisection round "
                                  "(1: plain bisection)", min=1, max=64),
    },
    "criteria": {
        "limit_depth_m": _opt("float", "m", "the peak depth may not pass it (default: the "
                              "vehicle's limits.test_depth_m)", min=1.0),
        "peak_pitch_deg": _f("deg", "the SOE is also violated if |pitch| passes this", min=1.0,
                             max=89.0),
        "peak_heel_deg": _f("deg", "the SOE is also violated if |heel| passes this", min=1.0,
                            max=89.0),
        "surface_m": _f("m", "a casualty's run ends when the boat rises above this depth "
                        "(it has reached the surface: recovered, unless it broaches)", min=0.0),
        "broach_m": _f("m", "rising above this depth is a broach (casualties with broach = "
                       "true)", min=0.0),
    },
    "run": {
        "dt_s": _f("s", "RK4 step", min=1e-3, max=0.5),
        "onset_s": _f("s", "time of the casualty after the level start", min=0.0),
        "crew_period_s": _f("s", "the crew (planesmen, valves, shaft order) acts this often",
                            min=0.05),
    },
    "limits": {
        "speed_min_kn": _f("kn", "lowest speed for depth control (operating limit)", min=0.0),
        "speed_max_kn": _opt("float", "kn", "highest operating speed (default: the vehicle's "
                             "limits.speed_max_kn)", min=0.0),
        "pitch_max_deg": _f("deg", "operating nose-up pitch limit for the EPS pitch channel",
                            min=0.0, max=89.0),
        "pitch_min_deg": _f("deg", "operating nose-down pitch limit (negative)", min=-89.0,
                            max=0.0),
        "floor_m": _f("m", "shallowest operating depth (periscope-depth floor): z_min is never "
                      "shallower, and the depth search starts there", min=0.0),
    },
    "planesman": {
        "k_depth_deg_per_m": _f("deg/m", "depth_hold planes: pitch target per m below the "
                                "depth at the recovery", min=0.0, max=20.0),
        "k_rate_deg_per_mps": _f("deg/(m/s)", "depth_hold planes: pitch target per m/s of "
                                 "depth rate (bow up while sinking)", min=0.0, max=200.0),
        "pitch_max_deg": _f("deg", "depth_hold planes: largest pitch target", min=0.0,
                            max=45.0),
        "k_theta": _f("-", "plane order per rad of pitch error (PitchHold, DepthHold)",
                      min=0.0),
        "k_q": _f("s", "plane order per rad/s of pitch rate (PitchHold, DepthHold)",
                  min=0.0),
    },
    **{j: dict(_JAM) for j in JAMS},
    "flooding": {
        **_DELAYS, **_RUN,
        "compartments": Field("str", doc="flooded compartments, one casualty each: all or "
                              "names (comma separated)"),
        "hole_area_m2": _f("m²", "hole area", min=0.0),
        "blow": Field("str", doc="MBT groups blown: all, none or names (comma separated)"),
        "planes": Field("str", doc="stern- and sail-plane order in the emergency rise",
                        choices=casualty.PLANE_ORDERS),
        "pitch_hold_deg": _opt("float", "deg", "if set, a planesman steers both planes to "
                               "hold this up-angle (starting from the plane order)",
                               min=-89.0, max=89.0),
        "ahead_rpm_fraction": _f("-", "emergency-rise ahead order as a fraction of rpm_max",
                                 min=0.0, max=1.0),
        "blow_control": _opt("bool", "", "the crew steers the pitch with the blow and vent "
                             "valves of the blown MBT groups (forward and aft of midships)",
                             default=False),
        "blow_bow_below_deg": _opt("float", "deg", "blow control: the bow groups blow while the "
                                   "predicted pitch is below this", min=-89.0, max=89.0),
        "blow_stern_above_deg": _opt("float", "deg", "blow control: the stern groups blow "
                                     "while the predicted pitch is above this", min=-89.0,
                                     max=89.0),
        "vent_stern_below_deg": _opt("float", "deg", "blow control: the stern groups vent "
                                     "while the predicted pitch is below this", min=-89.0,
                                     max=89.0),
        "vent_bow_above_deg": _opt("float", "deg", "blow control: the bow groups vent while "
                                   "the predicted pitch is above this", min=-89.0, max=89.0),
        "blow_lead_s": _opt("float", "s", "blow control: predicted pitch = pitch + lead × "
                            "pitch rate", default=0.0, min=0.0, max=120.0),
        "afloat_hold_s": _opt("float", "s", "once surfaced, the run goes on this long with "
                              "the emergency rise at work and the boat must stay afloat "
                              "(unset: the run ends at the surface)", min=1.0, max=3600.0),
        "afloat_depth_m": _opt("float", "m", "stayed afloat: not back below this depth during "
                               "the hold", min=0.1),
    },
    "robust": {
        "seed": Field("int", doc="seed of the perturbation draws", min=0),
        "share": _f("-", "the robust boundary holds for at least this share of the perturbed "
                    "vehicles", min=0.5, max=0.999),
        "confidence": _f("-", "... with this confidence (distribution-free, order statistics)",
                         min=0.5, max=0.999),
        "truncate_sd": _f("-", "normal draws are clipped at this many standard deviations",
                          min=0.5, max=5.0),
        "check_margin_m": _f("m", "casualties whose nominal edge lies within this of the "
                             "nominal boundary are run in the samples; farther ones are not",
                             min=0.0),
        "perturbation": Field("tables", doc="uncertain values and their distributions",
                              item=_PERTURBATION),
    },
}

_AFLOAT = ("afloat_depth_m",)
_BLOW_CONTROL = ("blow_bow_below_deg", "blow_stern_above_deg", "vent_stern_below_deg",
                 "vent_bow_above_deg")


def load_spec(path: str | Path | None = None) -> dict:
    """Read and validate a spec file (default: the shipped default spec); return its values."""
    path = Path(path) if path is not None else DEFAULT_SPEC
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SchemaError(f"{path}: no such spec file") from None
    except tomllib.TOMLDecodeError as e:
        raise SchemaError(f"{path}: not valid TOML: {e}") from None
    if isinstance(raw.get("spec_version"), int) and raw["spec_version"] != SPEC_VERSION:
        raise SchemaError(f"{path}: spec_version {raw['spec_version']} is not supported (this "
                          f"subeps reads spec_version {SPEC_VERSION}: every casualty section, "
                          "[planesman] and [robust]; see tools/soe/default_spec.toml)")
    values, _ = validate_tree(raw, SCHEMA, str(path))
    check_consistency(values, str(path))
    return values


def spec_sha256(spec: dict) -> str:
    """sha256 of the spec's values as canonical JSON (independent of the file's layout)."""
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def check_consistency(v: dict, file: str) -> None:
    """Cross-key rules of a spec (also for specs built in code)."""
    s = v["speeds"]
    if s["max_kn"] < s["min_kn"]:
        raise SchemaError(f"{file}: speeds.max_kn ({s['max_kn']}) < speeds.min_kn "
                          f"({s['min_kn']})")
    for c in SECTIONS:
        d = v[c]
        if v["run"]["onset_s"] + d["detection_delay_s"] + d["reaction_delay_s"] > d["duration_s"]:
            raise SchemaError(f"{file}: {c}.duration_s ({d['duration_s']}) ends before the "
                              "recovery (run.onset_s + detection + reaction delay)")
    for j in JAMS:
        d = v[j]
        ends = [k for k in ("stop_shaft_below_kn", "stop_shaft_above_m") if d[k] is not None]
        if d["shaft"] == "crash_stop" and not ends:
            raise SchemaError(f"{file}: {j}.shaft = 'crash_stop' needs {j}.stop_shaft_below_kn "
                              f"or {j}.stop_shaft_above_m (a crash stop has an end)")
        if d["shaft"] != "crash_stop" and ends:
            raise SchemaError(f"{file}: {j}.{ends[0]} goes with shaft = 'crash_stop'")
        key = {"stern_plane": "stern_planes", "sail_plane": "sail_planes"}.get(d["surface"])
        if key and d[key] != "hold":
            raise SchemaError(f"{file}: {j}.{key} orders the jammed {d['surface']} (must be "
                              "'hold')")
        if d["stern_planes"] == "depth_hold" and d["sail_planes"] == "depth_hold":
            raise SchemaError(f"{file}: {j}: one set of planes holds the depth, not both")
    fl = v["flooding"]
    if fl["blow_control"]:
        missing = [k for k in _BLOW_CONTROL if fl[k] is None]
        if missing:
            raise SchemaError(f"{file}: flooding.blow_control needs "
                              + ", ".join(f"flooding.{k}" for k in missing))
        if fl["vent_stern_below_deg"] > fl["blow_stern_above_deg"]:
            raise SchemaError(f"{file}: flooding.vent_stern_below_deg must not be above "
                              "flooding.blow_stern_above_deg (stern blow and vent both open)")
        if fl["vent_bow_above_deg"] < fl["blow_bow_below_deg"]:
            raise SchemaError(f"{file}: flooding.vent_bow_above_deg must not be below "
                              "flooding.blow_bow_below_deg (bow blow and vent both open)")
    if fl["afloat_hold_s"] is not None:
        missing = [k for k in _AFLOAT if fl[k] is None]
        if missing:
            raise SchemaError(f"{file}: flooding.afloat_hold_s needs "
                              + ", ".join(f"flooding.{k}" for k in missing))
        if not fl["must_surface"]:
            raise SchemaError(f"{file}: flooding.afloat_hold_s goes with must_surface = true")
        if fl["afloat_depth_m"] <= v["criteria"]["surface_m"]:
            raise SchemaError(f"{file}: flooding.afloat_depth_m must be deeper than "
                              "criteria.surface_m (a surfaced boat is above it)")
    if not any(v[c]["enabled"] for c in SECTIONS):
        raise SchemaError(f"{file}: enable at least one casualty")
    for i, p in enumerate(v["robust"]["perturbation"]):
        where = f"{file}: robust.perturbation[{i}]"
        if p["distribution"] == "normal" and p["rel_sd"] is None:
            raise SchemaError(f"{where}: a normal distribution needs rel_sd")
        if p["distribution"] == "uniform" and (p["rel_low"] is None or p["rel_high"] is None):
            raise SchemaError(f"{where}: a uniform distribution needs rel_low and rel_high")
        if not [k for k in p["keys"].split(",") if k.strip()]:
            raise SchemaError(f"{where}.keys: no keys")


def speed_grid(spec: dict) -> list[float]:
    """The speeds of the grid (kn), min to max inclusive, rounded to 1e-9 kn."""
    s = spec["speeds"]
    n = int(math.floor((s["max_kn"] - s["min_kn"]) / s["step_kn"] + 1e-9)) + 1
    return [round(s["min_kn"] + i * s["step_kn"], 9) for i in range(n)]


def _names(all_names: list[str], text: str, where: str, what: str, vehicle: Vehicle
           ) -> tuple[str, ...]:
    t = text.strip().lower()
    if t == "all":
        return tuple(all_names)
    if t in ("none", ""):
        return ()
    chosen = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [p for p in chosen if p not in all_names]
    if bad:
        raise SchemaError(f"{where}: unknown {what} {bad} for vehicle {vehicle.name}; "
                          f"{what}s are {all_names} (or 'all' / 'none')")
    return chosen


def _tanks(vehicle: Vehicle, text: str, where: str) -> tuple[str, ...]:
    return _names([t["name"] for t in vehicle.values["mbt"]], text, where, "MBT group", vehicle)


@dataclass(frozen=True)
class Judge:
    """How a casualty's runs are judged (criteria beyond the peak depth)."""

    section: str
    check_pitch: bool
    check_heel: bool
    must_surface: bool
    broach: bool


@dataclass(frozen=True)
class Resolved:
    """A spec applied to a vehicle: the numbers every sweep chunk needs."""

    spec: dict
    limit_depth_m: float
    speed_max_kn: float
    peak_pitch_rad: float
    peak_heel_rad: float
    scenarios: dict[str, casualty.Scenario]
    judges: dict[str, Judge]

    def depth_grid(self) -> np.ndarray:
        """Coarse start depths of every casualty's search: the floor to the limit depth."""
        return _grid(self.spec["limits"]["floor_m"], self.limit_depth_m,
                     self.spec["search"]["coarse_step_m"])


def _grid(lo: float, hi: float, step: float) -> np.ndarray:
    n = int(math.floor((hi - lo) / step + 1e-9))
    g = [lo + i * step for i in range(n + 1)]
    if hi - g[-1] > 1e-9:
        g.append(hi)
    return np.array(g, dtype=float)


def _blow_control(vehicle: Vehicle, fl: dict, groups: tuple[str, ...],
                  file: str) -> casualty.BlowControl | None:
    """The flooding recovery's blow control on the blown groups, or None."""
    if not fl["blow_control"]:
        return None
    try:
        bow, stern = casualty.bow_and_stern_groups(vehicle, groups)
    except ValueError as e:
        raise SchemaError(f"{file}: flooding.blow_control: {e}") from None
    if not (bow or stern):
        raise SchemaError(f"{file}: flooding.blow_control needs blown MBT groups "
                          "(flooding.blow)")
    r = math.radians
    return casualty.BlowControl(
        bow_shut_rad=r(fl["blow_bow_below_deg"]), stern_open_rad=r(fl["blow_stern_above_deg"]),
        stern_vent_rad=r(fl["vent_stern_below_deg"]), bow_vent_rad=r(fl["vent_bow_above_deg"]),
        lead_s=fl["blow_lead_s"], bow=bow, stern=stern)


def _jam_scenario(vehicle: Vehicle, spec: dict, name: str, common: dict, file: str
                  ) -> casualty.Scenario:
    d, pm = spec[name], spec["planesman"]
    orders = {"stern_planes": d["stern_planes"], "sail_planes": d["sail_planes"]}
    steered = tuple(p for p, key in (("stern_plane", "stern_planes"),
                                     ("sail_plane", "sail_planes")) if orders[key] == "depth_hold")
    hold = None
    if steered:
        hold = casualty.DepthHold(steered, math.radians(pm["k_depth_deg_per_m"]),
                                  math.radians(pm["k_rate_deg_per_mps"]),
                                  math.radians(pm["pitch_max_deg"]), pm["k_theta"], pm["k_q"])
    stop = d["stop_shaft_below_kn"]
    try:
        return casualty.jam(
            vehicle, d["surface"], math.radians(d["jam_deg"]),
            d["detection_delay_s"] + d["reaction_delay_s"], shaft=d["shaft"],
            stern_planes="hold" if orders["stern_planes"] == "depth_hold"
            else orders["stern_planes"],
            sail_planes="hold" if orders["sail_planes"] == "depth_hold" else orders["sail_planes"],
            blow=_tanks(vehicle, d["blow"], f"{file}: {name}.blow"), name=name,
            duration_s=d["duration_s"], depth_hold=hold,
            stop_shaft_below_mps=None if stop is None else stop * KNOT_MPS,
            stop_shaft_above_m=d["stop_shaft_above_m"], **common)
    except ValueError as e:
        raise SchemaError(f"{file}: [{name}]: {e}") from None


def compartments(spec: dict, vehicle: Vehicle, file: str = "spec") -> tuple[str, ...]:
    """The compartments the spec floods, one casualty each."""
    names = [c["name"] for c in vehicle.values["compartment"]]
    return _names(names, spec["flooding"]["compartments"], f"{file}: flooding.compartments",
                  "compartment", vehicle)


def resolve(spec: dict, vehicle: Vehicle, file: str = "spec") -> Resolved:
    """Check the spec against the vehicle and build its casualty scenarios."""
    crit, run, lim = spec["criteria"], spec["run"], spec["limits"]
    vlim = vehicle.values["limits"]
    limit = crit["limit_depth_m"]
    if limit is None:
        limit = float(vlim["test_depth_m"])
    elif limit > vlim["collapse_depth_m"]:
        raise SchemaError(f"{file}: criteria.limit_depth_m = {limit:g} m is past {vehicle.name}'s "
                          f"collapse depth (limits.collapse_depth_m = "
                          f"{vlim['collapse_depth_m']:g} m in {vehicle.path})")
    for key, v in (("limits.speed_max_kn", lim["speed_max_kn"]),
                   ("speeds.max_kn", spec["speeds"]["max_kn"])):
        if v is not None and v > vlim["speed_max_kn"]:
            raise SchemaError(f"{file}: {key} = {v:g} kn is beyond {vehicle.name}'s maximum "
                              f"speed (limits.speed_max_kn = {vlim['speed_max_kn']:g} kn in "
                              f"{vehicle.path})")
    if lim["floor_m"] >= limit:
        raise SchemaError(f"{file}: limits.floor_m ({lim['floor_m']}) must be shallower than "
                          f"the limit depth ({limit})")
    if lim["floor_m"] <= max(crit["surface_m"], crit["broach_m"]):
        raise SchemaError(f"{file}: limits.floor_m must be deeper than criteria.surface_m and "
                          "criteria.broach_m (the search starts at the floor)")
    vmax = lim["speed_max_kn"]
    if vmax is None:
        vmax = float(vlim["speed_max_kn"])
    common = {"onset_s": run["onset_s"], "dt_s": run["dt_s"], "block_s": run["crew_period_s"]}
    scen: dict[str, casualty.Scenario] = {}
    judges: dict[str, Judge] = {}

    def judge(section: str) -> Judge:
        d = spec[section]
        return Judge(section, d["check_pitch"], d["check_heel"], d["must_surface"], d["broach"])

    for name in JAMS:
        if spec[name]["enabled"]:
            scen[name] = _jam_scenario(vehicle, spec, name, common, file)
            judges[name] = judge(name)
    fl = spec["flooding"]
    if fl["enabled"]:
        fl_blow = _tanks(vehicle, fl["blow"], f"{file}: flooding.blow")
        pm = spec["planesman"]
        hold = (None if fl["pitch_hold_deg"] is None
                else casualty.PitchHold(math.radians(fl["pitch_hold_deg"]), pm["k_theta"],
                                        pm["k_q"]))
        afloat = (None if fl["afloat_hold_s"] is None
                  else casualty.Afloat(fl["afloat_hold_s"], fl["afloat_depth_m"]))
        for comp in compartments(spec, vehicle, file):
            name = f"flooding_{comp}"
            scen[name] = casualty.flooding(
                vehicle, comp, fl["hole_area_m2"],
                fl["detection_delay_s"] + fl["reaction_delay_s"], blow=fl_blow,
                planes=fl["planes"],
                ahead_rpm=fl["ahead_rpm_fraction"] * vehicle.values["shaft"]["rpm_max"],
                pitch_hold=hold, blow_control=_blow_control(vehicle, fl, fl_blow, file),
                duration_s=fl["duration_s"], name=name, afloat=afloat, **common)
            judges[name] = judge("flooding")
    if not scen:
        raise SchemaError(f"{file}: no casualty enabled (flooding.compartments is empty?)")
    return Resolved(spec, float(limit), float(vmax), math.radians(crit["peak_pitch_deg"]),
                    math.radians(crit["peak_heel_deg"]), scen, judges)
