"""The campaign spec: what each random run samples and how its verdicts are judged.

A TOML file validated with :mod:`sim.schema` like the vehicle and SOE spec files (unknown,
missing, mistyped and out-of-range keys are errors naming the file and the dotted key), then
checked against the vehicle and its envelope (:func:`check_against`): start speeds beyond the
vehicle's maximum, jam angles past the SOE spec's, hole areas past the SOE spec's, ranges whose
low end is above the high end, shares that add up past 1. ``default_campaign.toml`` beside this
module is the shipped default, every value with its reason.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path

from subeps.sim.schema import Field, SchemaError, validate_tree

DEFAULT_CAMPAIGN = Path(__file__).with_name("default_campaign.toml")
SPEC_VERSION = 1


def _f(unit: str, doc: str, **kw) -> Field:
    return Field("float", unit=unit, doc=doc, **kw)


def _range(unit: str, doc: str, **kw) -> Field:
    return Field("floats", unit=unit, doc=doc + " ([low, high], uniform)", length=2, **kw)


def _share(doc: str) -> Field:
    return _f("-", doc, min=0.0, max=1.0)


def _weight(doc: str) -> Field:
    return _f("-", "relative weight of " + doc, min=0.0)


SCHEMA = {
    "spec_version": Field("int", doc="version of the campaign spec format",
                          choices=(SPEC_VERSION,)),
    "name": Field("str", doc="short name of the campaign"),
    "description": Field("str", doc="one line saying what this campaign samples"),
    "run": {
        "duration_s": _f("s", "length of each run", min=1.0),
        "rate_hz": _f("Hz", "firmware and plant rate", min=1.0, max=1000.0),
        "eps": Field("bool", doc="run the firmware with its EPS"),
    },
    "start": {
        "speed_kn": _range("kn", "start speed", min=0.0),
        "boundary_margin_m": _f("m", "a start lies this far inside the SOE boundary", min=0.0),
        "heading_deg": _range("deg", "start heading"),
    },
    "orders": {
        "first_s": _range("s", "time of the first order", min=0.0),
        "interval_s": _range("s", "time between orders", min=1.0),
        "end_margin_s": _f("s", "no new order this close to the end of a run", min=0.0),
        "depth_weight": _weight("depth orders"),
        "speed_weight": _weight("speed orders"),
        "heading_weight": _weight("heading orders"),
        "pitch_weight": _weight("pitch orders"),
        "beyond_share": _share("share of orders beyond the SOE"),
        "inside_share": _share("share of orders well inside the SOE less the EPS margins"),
        "deep_share": _share("share of beyond / margin-band depth orders on the deep side"),
        "inside_extra_m": _f("m", "well inside: this far inside the SOE less the EPS margins",
                             min=0.0),
        "inside_extra_kn": _f("kn", "well inside: this far below the speed limit less margin",
                              min=0.0),
        "inside_extra_deg": _f("deg", "well inside: this far below the pitch limit less margin",
                               min=0.0),
        "beyond_depth_m": _f("m", "too-deep orders reach this far past the deep boundary",
                             min=0.1),
        "pitch_min_deg": _f("deg", "smallest pitch order", min=0.0, max=89.0),
        "beyond_pitch_deg": _f("deg", "largest too-steep pitch order", min=0.0, max=89.0),
        "pitch_hold_s": _range("s", "a depth order follows a pitch order after", min=1.0),
    },
    "casualty": {
        "share": _share("share of runs with one casualty"),
        "onset_s_min": _f("s", "earliest casualty onset", min=0.0),
        "tail_s": _f("s", "time left after the onset for the recovery", min=1.0),
        "stern_dive_weight": _weight("stern-plane jams to dive"),
        "stern_rise_weight": _weight("stern-plane jams to rise"),
        "sail_weight": _weight("sail-plane jams (either way)"),
        "rudder_weight": _weight("rudder jams (either side)"),
        "flooding_weight": _weight("flooding of a random compartment"),
        "jam_deg_min": _f("deg", "smallest jam angle (largest: the SOE spec's jam angle)",
                          min=0.0),
        "hole_area_min_m2": _f("m²", "smallest hole (largest: the SOE spec's hole)", min=0.0),
    },
    "sensor_faults": {
        "share": _share("share of runs with one sensor fault"),
        "dropout_weight": _weight("dropouts"),
        "bias_weight": _weight("biases"),
        "stuck_weight": _weight("stuck readings"),
        "onset_s": _range("s", "sensor-fault onset", min=0.0),
        "duration_s": _range("s", "dropout / stuck duration", min=0.0),
        "bias_duration_s": _range("s", "bias duration", min=0.0),
        "bias_m": _range("m", "bias magnitude of channels in m", min=0.0),
        "bias_rad": _range("rad", "bias magnitude of channels in rad", min=0.0),
        "bias_radps": _range("rad/s", "bias magnitude of channels in rad/s", min=0.0),
        "bias_mps": _range("m/s", "bias magnitude of channels in m/s", min=0.0),
        "bias_rpm": _range("rpm", "bias magnitude of channels in rpm", min=0.0),
        "bias_frac": _range("1", "bias magnitude of the MBT fill gauges", min=0.0),
        "bias_bar": _range("bar", "bias magnitude of the HP-air gauge", min=0.0),
    },
    "link_loss": {
        "share": _share("share of runs with one HIL link loss"),
        "onset_s": _range("s", "link-loss onset", min=0.0),
        "duration_s": _range("s", "link-loss duration", min=0.0),
    },
    "verdict": {
        "exit_tolerance_m": _f("m", "depth beyond the SOE boundary that is not yet an exit",
                               min=0.0),
        "exit_tolerance_deg": _f("deg", "pitch beyond the SOE pitch limit that is not yet an "
                                 "exit", min=0.0),
        "depth_reach_m": _f("m", "a depth order is reached within this", min=0.0),
        "speed_reach_kn": _f("kn", "a speed order is reached within this", min=0.0),
        "pitch_reach_deg": _f("deg", "a pitch order is reached within this", min=0.0),
        "depth_settle_s": _f("s", "depth orders are judged if held for the change at the "
                             "reference depth rate plus this", min=0.0),
        "speed_settle_s": _f("s", "speed orders are judged if held for the change at the "
                             "autopilot's speed-reference acceleration plus this", min=0.0),
        "pitch_settle_s": _f("s", "pitch orders are judged if held this long", min=0.0),
        "detect_min_jam_deg": _f("deg", "jams at least this large must be detected", min=0.0),
        "jam_observable_deg": _f("deg", "a jam is observable once the command is this far "
                                 "from the jammed angle", min=0.0),
        "detect_min_hole_m2": _f("m²", "holes at least this large must be detected", min=0.0),
        "recovery_ends_at_surface": Field("bool", doc="a recovery is judged until the boat is "
                                          "first above the SOE's surface_m, as the SOE judges it"),
        "flood_delay_by_water": Field("bool", doc="a hole smaller than the SOE spec's may take "
                                      "as long as the SOE's hole takes to let in as much water"),
        "must_detect_sail_jam": Field("bool", doc="a sail-plane jam must be detected"),
        "must_detect_rudder_jam": Field("bool", doc="a rudder jam must be detected"),
    },
}

_RANGES = [("start", "speed_kn"), ("start", "heading_deg"), ("orders", "first_s"),
           ("orders", "interval_s"), ("orders", "pitch_hold_s"), ("sensor_faults", "onset_s"),
           ("sensor_faults", "duration_s"), ("sensor_faults", "bias_duration_s"),
           ("sensor_faults", "bias_m"), ("sensor_faults", "bias_rad"),
           ("sensor_faults", "bias_radps"), ("sensor_faults", "bias_mps"),
           ("sensor_faults", "bias_rpm"), ("sensor_faults", "bias_frac"),
           ("sensor_faults", "bias_bar"), ("link_loss", "onset_s"), ("link_loss", "duration_s")]
_WEIGHTS = {"orders": ("depth_weight", "speed_weight", "heading_weight", "pitch_weight"),
            "casualty": ("stern_dive_weight", "stern_rise_weight", "sail_weight",
                         "rudder_weight", "flooding_weight"),
            "sensor_faults": ("dropout_weight", "bias_weight", "stuck_weight")}


def load_campaign_spec(path: str | Path | None = None) -> dict:
    """Read and validate a campaign spec (default: the shipped one); return its values."""
    path = Path(path) if path is not None else DEFAULT_CAMPAIGN
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SchemaError(f"{path}: no such campaign spec file") from None
    except tomllib.TOMLDecodeError as e:
        raise SchemaError(f"{path}: not valid TOML: {e}") from None
    values, _ = validate_tree(raw, SCHEMA, str(path))
    _check_consistency(values, str(path))
    values["_file"] = str(path)
    return values


def _check_consistency(v: dict, file: str) -> None:
    for sec, key in _RANGES:
        lo, hi = v[sec][key]
        if lo > hi:
            raise SchemaError(f"{file}: {sec}.{key}: low end {lo:g} is above the high end "
                              f"{hi:g}")
    for sec, keys in _WEIGHTS.items():
        if sum(v[sec][k] for k in keys) <= 0.0:
            raise SchemaError(f"{file}: {sec}: the weights {', '.join(keys)} are all zero")
    o = v["orders"]
    if o["beyond_share"] + o["inside_share"] > 1.0 + 1e-12:
        raise SchemaError(f"{file}: orders.beyond_share + orders.inside_share = "
                          f"{o['beyond_share'] + o['inside_share']:g} > 1")
    if o["beyond_pitch_deg"] < o["pitch_min_deg"]:
        raise SchemaError(f"{file}: orders.beyond_pitch_deg is below orders.pitch_min_deg")
    bias_deg = math.degrees(v["sensor_faults"]["bias_rad"][1])
    if v["verdict"]["jam_observable_deg"] < bias_deg:
        raise SchemaError(f"{file}: verdict.jam_observable_deg "
                          f"({v['verdict']['jam_observable_deg']:g}°) is below the largest "
                          "plane-feedback bias drawn "
                          f"(sensor_faults.bias_rad: {bias_deg:.2f}°): a jam that close to its "
                          "command cannot be told from a biased feedback")
    c, d = v["casualty"], v["run"]["duration_s"]
    if c["onset_s_min"] + c["tail_s"] > d:
        raise SchemaError(f"{file}: casualty.onset_s_min + casualty.tail_s "
                          f"({c['onset_s_min'] + c['tail_s']:g} s) exceed run.duration_s "
                          f"({d:g} s)")


def check_against(spec: dict, env) -> None:
    """Check ``spec`` against the vehicle and its SOE (an :class:`~.envelope.Envelope`)."""
    file = spec.get("_file", "campaign spec")
    vmax = env.limits["speed_max_kn"]
    lo, hi = spec["start"]["speed_kn"]
    if hi > vmax:
        raise SchemaError(f"{file}: start.speed_kn: {hi:g} kn is beyond {env.vehicle}'s "
                          f"maximum speed (limits.speed_max_kn = {vmax:g} kn)")
    if lo < env.speed_kn[0] or hi > env.speed_kn[-1]:
        raise SchemaError(f"{file}: start.speed_kn: [{lo:g}, {hi:g}] kn leaves the SOE table's "
                          f"speeds [{env.speed_kn[0]:g}, {env.speed_kn[-1]:g}] kn")
    c, crit = spec["casualty"], env.criteria
    if c["jam_deg_min"] > crit["jam_deg"]:
        raise SchemaError(f"{file}: casualty.jam_deg_min ({c['jam_deg_min']:g}°) is beyond the "
                          f"SOE spec's jam angle ({crit['jam_deg']:g}°)")
    if c["hole_area_min_m2"] > crit["hole_area_m2"]:
        raise SchemaError(f"{file}: casualty.hole_area_min_m2 ({c['hole_area_min_m2']:g} m²) is "
                          f"beyond the SOE spec's hole ({crit['hole_area_m2']:g} m²)")
    if spec["orders"]["beyond_pitch_deg"] > 90.0:
        raise SchemaError(f"{file}: orders.beyond_pitch_deg beyond 90°")


def spec_digest(spec: dict) -> str:
    """SHA-256 of the spec's values (what ``--resume`` checks a folder against)."""
    body = {k: v for k, v in spec.items() if not k.startswith("_")}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def public(spec: dict) -> dict:
    """The spec's values without the bookkeeping keys (for campaign.json)."""
    return {k: v for k, v in spec.items() if not k.startswith("_")}
