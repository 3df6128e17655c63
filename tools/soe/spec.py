"""The SOE specification: what is swept, which casualties, which recoveries, which criteria.

A spec file is TOML validated with :mod:`sim.schema` like the vehicle files: unknown, missing
and mistyped keys are errors naming the file and the dotted key. ``default_spec.toml`` beside
this module is the shipped default, every value with its reason. Lists of MBT groups are
strings ("all", "none" or names separated by commas) and are checked against the vehicle when
the spec is resolved (:func:`resolve`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from subeps.sim import casualty
from subeps.sim.schema import Field, SchemaError, validate_tree
from subeps.sim.vehicle import Vehicle

DEFAULT_SPEC = Path(__file__).with_name("default_spec.toml")
SPEC_VERSION = 1


def _f(unit: str, doc: str, **kw) -> Field:
    return Field("float", unit=unit, doc=doc, **kw)


def _opt(kind: str, unit: str, doc: str, default=None, **kw) -> Field:
    return Field(kind, required=False, default=default, unit=unit, doc=doc, **kw)


_DELAYS = {
    "detection_delay_s": _f("s", "from the casualty to its detection (alarm)", min=0.0),
    "reaction_delay_s": _f("s", "from the detection to the recovery orders taking effect",
                           min=0.0),
}
_RUN = {
    "duration_s": _f("s", "length of each run from t = 0", min=1.0),
    "enabled": _opt("bool", "", "include this casualty in the SOE", default=True),
    "check_pitch": _opt("bool", "", "apply criteria.peak_pitch_deg to this casualty",
                        default=True),
}

_MUST_SURFACE = _opt("bool", "", "a start is safe only if its run also reaches "
                     "criteria.surface_m within duration_s", default=False)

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
        "z_min_m": _f("m", "shallowest start depth of the deep-boundary search", min=0.0),
        "coarse_step_m": _f("m", "spacing of the coarse batch grid over start depth", min=0.1),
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
        "surface_m": _f("m", "a deep casualty's run ends when the boat rises above this depth "
                        "(it has reached the surface: recovered)", min=0.0),
        "broach_m": _f("m", "jam to rise: rising above this depth is a broach", min=0.0),
    },
    "run": {
        "dt_s": _f("s", "RK4 step", min=1e-3, max=0.5),
        "onset_s": _f("s", "time of the casualty after the level start", min=0.0),
        "crew_period_s": _f("s", "the crew (planesman, shaft order) acts this often", min=0.05),
    },
    "limits": {
        "speed_min_kn": _f("kn", "lowest speed for depth control (operating limit)", min=0.0),
        "speed_max_kn": _opt("float", "kn", "highest operating speed (default: the vehicle's "
                             "limits.speed_max_kn)", min=0.0),
        "pitch_max_deg": _f("deg", "operating nose-up pitch limit for the EPS pitch channel",
                            min=0.0, max=89.0),
        "pitch_min_deg": _f("deg", "operating nose-down pitch limit (negative)", min=-89.0,
                            max=0.0),
        "floor_m": _f("m", "shallowest operating depth (periscope-depth floor) of z_min", min=0.0),
    },
    "jam_dive": {
        **_DELAYS, **_RUN, "must_surface": _MUST_SURFACE,
        "jam_deg": _f("deg", "stern-plane jam angle, towards dive", min=0.0, max=89.0),
        "crash_stop": Field("bool", doc="recovery orders full astern"),
        "sail_planes": Field("str", doc="sail-plane order in the recovery",
                             choices=casualty.PLANE_ORDERS),
        "blow": Field("str", doc="MBT groups blown: all, none or names (comma separated)"),
        "stop_shaft_below_kn": _opt("float", "kn", "stop the shaft once the way is off "
                                    "(absent: keep backing)", min=0.0),
    },
    "flooding": {
        **_DELAYS, **_RUN, "must_surface": _MUST_SURFACE,
        "compartment": Field("str", doc="flooded compartment (vehicle compartment name)"),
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
    },
    "jam_rise": {
        **_DELAYS, **_RUN,
        "jam_deg": _f("deg", "stern-plane jam angle, towards rise", min=0.0, max=89.0),
        "crash_stop": Field("bool", doc="recovery orders full astern"),
        "sail_planes": Field("str", doc="sail-plane order in the recovery",
                             choices=casualty.PLANE_ORDERS),
        "blow": Field("str", doc="MBT groups blown: all, none or names (comma separated)"),
        "stop_shaft_below_kn": _opt("float", "kn", "stop the shaft once the way is off "
                                    "(absent: keep backing)", min=0.0),
        "z_search_max_m": _f("m", "deepest start depth of the shallow-boundary search",
                             min=1.0),
        "coarse_step_m": _f("m", "spacing of the coarse grid of the shallow-boundary search",
                            min=0.1),
    },
}

CASUALTIES = ("jam_dive", "flooding", "jam_rise")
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
    values, _ = validate_tree(raw, SCHEMA, str(path))
    _check_consistency(values, str(path))
    return values


def _check_consistency(v: dict, file: str) -> None:
    s = v["speeds"]
    if s["max_kn"] < s["min_kn"]:
        raise SchemaError(f"{file}: speeds.max_kn ({s['max_kn']}) < speeds.min_kn "
                          f"({s['min_kn']})")
    for c in CASUALTIES:
        d = v[c]
        if v["run"]["onset_s"] + d["detection_delay_s"] + d["reaction_delay_s"] > d["duration_s"]:
            raise SchemaError(f"{file}: {c}.duration_s ({d['duration_s']}) ends before the "
                              "recovery (run.onset_s + detection + reaction delay)")
    if v["jam_rise"]["z_search_max_m"] <= v["criteria"]["broach_m"]:
        raise SchemaError(f"{file}: jam_rise.z_search_max_m must be deeper than "
                          "criteria.broach_m")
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
    if not any(v[c]["enabled"] for c in ("jam_dive", "flooding")):
        raise SchemaError(f"{file}: enable at least one of jam_dive, flooding")


def speed_grid(spec: dict) -> list[float]:
    """The speeds of the grid (kn), min to max inclusive, rounded to 1e-9 kn."""
    s = spec["speeds"]
    n = int(math.floor((s["max_kn"] - s["min_kn"]) / s["step_kn"] + 1e-9)) + 1
    return [round(s["min_kn"] + i * s["step_kn"], 9) for i in range(n)]


def _tanks(vehicle: Vehicle, text: str, where: str) -> tuple[str, ...]:
    names = [t["name"] for t in vehicle.values["mbt"]]
    t = text.strip().lower()
    if t == "all":
        return tuple(names)
    if t in ("none", ""):
        return ()
    chosen = tuple(p.strip() for p in text.split(",") if p.strip())
    bad = [p for p in chosen if p not in names]
    if bad:
        raise SchemaError(f"{where}: unknown MBT group(s) {bad} for vehicle {vehicle.name}; "
                          f"groups are {names} (or 'all' / 'none')")
    return chosen


@dataclass(frozen=True)
class Resolved:
    """A spec applied to a vehicle: the numbers every sweep chunk needs."""

    spec: dict
    limit_depth_m: float
    speed_max_kn: float
    peak_pitch_rad: float
    scenarios: dict[str, casualty.Scenario]

    def deep_grid(self) -> np.ndarray:
        """Coarse start depths of the deep-boundary search, shallow to the limit depth."""
        s = self.spec["search"]
        return _grid(s["z_min_m"], self.limit_depth_m, s["coarse_step_m"])

    def rise_grid(self) -> np.ndarray:
        jr = self.spec["jam_rise"]
        lo = self.spec["criteria"]["broach_m"]
        return _grid(lo, jr["z_search_max_m"], jr["coarse_step_m"])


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


def resolve(spec: dict, vehicle: Vehicle, file: str = "spec") -> Resolved:
    """Check the spec against the vehicle and build its casualty scenarios."""
    crit, run, lim = spec["criteria"], spec["run"], spec["limits"]
    limit = crit["limit_depth_m"]
    if limit is None:
        limit = float(vehicle.values["limits"]["test_depth_m"])
    if spec["search"]["z_min_m"] >= limit:
        raise SchemaError(f"{file}: search.z_min_m ({spec['search']['z_min_m']}) must be "
                          f"shallower than the limit depth ({limit})")
    if spec["search"]["z_min_m"] <= crit["surface_m"]:
        raise SchemaError(f"{file}: search.z_min_m must be deeper than criteria.surface_m")
    vmax = lim["speed_max_kn"]
    if vmax is None:
        vmax = float(vehicle.values["limits"]["speed_max_kn"])
    comps = [c["name"] for c in vehicle.values["compartment"]]
    if spec["flooding"]["compartment"] not in comps:
        raise SchemaError(f"{file}: flooding.compartment {spec['flooding']['compartment']!r} "
                          f"is not a compartment of {vehicle.name}; compartments are {comps}")
    common = {"onset_s": run["onset_s"], "dt_s": run["dt_s"], "block_s": run["crew_period_s"]}
    KN = casualty.KNOT

    def stop(d):
        return None if d["stop_shaft_below_kn"] is None else d["stop_shaft_below_kn"] * KN

    jd, fl, jr = spec["jam_dive"], spec["flooding"], spec["jam_rise"]
    delay = {c: spec[c]["detection_delay_s"] + spec[c]["reaction_delay_s"] for c in CASUALTIES}
    fl_blow = _tanks(vehicle, fl["blow"], f"{file}: flooding.blow")
    scen = {
        "jam_dive": casualty.jam_dive(
            vehicle, math.radians(jd["jam_deg"]), delay["jam_dive"], crash_stop=jd["crash_stop"],
            sail_planes=jd["sail_planes"], blow=_tanks(vehicle, jd["blow"], f"{file}: "
                                                       "jam_dive.blow"),
            duration_s=jd["duration_s"], stop_shaft_below_mps=stop(jd), **common),
        "flooding": casualty.flooding(
            vehicle, fl["compartment"], fl["hole_area_m2"], delay["flooding"],
            blow=fl_blow, planes=fl["planes"],
            ahead_rpm=fl["ahead_rpm_fraction"] * vehicle.values["shaft"]["rpm_max"],
            pitch_hold=(None if fl["pitch_hold_deg"] is None
                        else casualty.PitchHold(math.radians(fl["pitch_hold_deg"]))),
            blow_control=_blow_control(vehicle, fl, fl_blow, file),
            duration_s=fl["duration_s"], **common),
        "jam_rise": casualty.jam_rise(
            vehicle, math.radians(jr["jam_deg"]), delay["jam_rise"], crash_stop=jr["crash_stop"],
            sail_planes=jr["sail_planes"], blow=_tanks(vehicle, jr["blow"], f"{file}: "
                                                       "jam_rise.blow"),
            duration_s=jr["duration_s"], stop_shaft_below_mps=stop(jr), **common),
    }
    scen = {k: s for k, s in scen.items() if spec[k]["enabled"]}
    return Resolved(spec, float(limit), float(vmax), math.radians(crit["peak_pitch_deg"]), scen)
