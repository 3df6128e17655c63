"""SIL scenario files (TOML): what the boat does, which orders the operator gives, which faults.

Layout (every key below; anything else is an error naming the file and the key)::

    vehicle = "suboff70"      duration_s = 120.0   eps = false   link = "mavlink"
    seed = 0                  lockstep = true      rate_hz = 20.0
    gcs_signing_key = "keys/gcs.key"   # optional: MAVLink 2 signing of the GCS command link
    [initial]   depth_m = 100.0  speed_kn = 15.0  heading_deg = 0.0
    [[orders]]  t_s = 10.0  depth_m = 280.0   # + speed_kn, heading_deg, pitch_deg,
                                              #   eps_override = "engage" | "release"
    [[faults]]  t_s = 30.0  kind = "stern_plane_jam"  angle_deg = 25.0   # positive = dive
    [[faults]]  t_s = 30.0  kind = "flooding"  hole_area_m2 = 0.1  compartment = "mid"
    [[faults]]  t_s = 30.0  kind = "sensor_dropout"  channel = "depth_m"  duration_s = 2.0
    [[faults]]  t_s = 30.0  kind = "sensor_bias"  channel = "depth_m"  value = 2.0  duration_s = 9
    [[faults]]  t_s = 30.0  kind = "link_loss"  duration_s = 1.0

Fault kinds: stern_plane_jam, sail_plane_jam, rudder_jam (angle_deg), flooding (hole_area_m2,
compartment: one of the vehicle's compartments), sensor_dropout and sensor_stuck (channel of
:data:`sim.sensors.CHANNELS`, duration_s), sensor_bias (channel, value in the channel's unit,
duration_s), link_loss (duration_s).

Checked against the vehicle file (its ``limits`` table, plane and rudder ``max_rad``,
compartments): the initial speed and speed orders within 0 .. ``limits.speed_max_kn``, the
initial depth and depth orders between the surface (0 m) and ``limits.collapse_depth_m``, pitch
orders within ±90°, jam angles within the surface's ``max_rad``, hole areas ≥ 0, fault times
and durations ≥ 0 — each a :class:`ScenarioError` naming the file and the key.

``gcs_signing_key``: a key file (64 hex digits or 32 raw bytes; a relative path is taken from
the scenario file's folder). With it the GCS signs its orders and the firmware accepts only
validly signed frames on its GCS port, counting the rest (``unsigned``, ``bad_signature``,
``replay``) in ``gcs_rejected``.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path

from subeps.firmware_py.signals import EpsOverride

LINKS = ("mavlink", "can", "inproc")
FAULT_KINDS = ("stern_plane_jam", "sail_plane_jam", "rudder_jam", "flooding", "sensor_dropout",
               "sensor_bias", "sensor_stuck", "link_loss")
SENSOR_FAULTS = {"sensor_dropout": "dropout", "sensor_bias": "bias", "sensor_stuck": "stuck"}
"""Scenario fault kind -> :class:`sim.sensors.SensorFault` kind."""
COMPARTMENTS = ("fwd", "mid", "aft")
SCENARIO_DIR = Path(__file__).with_name("scenarios")
TIME_TOL_S = 1e-9
"""Times this close to an order's or a fault's edge are on it (the steps' floating-point
times)."""

_TOP = {"vehicle": str, "duration_s": float, "eps": bool, "link": str, "seed": int,
        "lockstep": bool, "rate_hz": float, "description": str, "initial": dict,
        "orders": list, "faults": list, "gcs_signing_key": str}
_INITIAL = {"depth_m": float, "speed_kn": float, "heading_deg": float}
_ORDER = {"t_s": float, "depth_m": float, "speed_kn": float, "heading_deg": float,
          "pitch_deg": float, "eps_override": str, "acknowledge": bool}
EPS_OVERRIDE_REQUESTS = {"": int(EpsOverride.UNCHANGED),
                         **{r.name.lower(): int(r) for r in EpsOverride
                            if r is not EpsOverride.UNCHANGED}}
"""A scenario order's ``eps_override`` as the ICD's SUBEPS_EPS_OVERRIDE value."""
_FAULT = {"t_s": float, "kind": str, "angle_deg": float, "hole_area_m2": float,
          "compartment": str, "channel": str, "duration_s": float, "value": float}
_FAULT_NEEDS = {"stern_plane_jam": ("angle_deg",), "sail_plane_jam": ("angle_deg",),
                "rudder_jam": ("angle_deg",), "flooding": ("hole_area_m2", "compartment"),
                "sensor_dropout": ("channel", "duration_s"),
                "sensor_bias": ("channel", "value", "duration_s"),
                "sensor_stuck": ("channel", "duration_s"), "link_loss": ("duration_s",)}


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the key."""


@dataclass(frozen=True)
class Order:
    """An operator order at simulated time ``t_s``; NaN leaves an axis unchanged."""

    t_s: float
    depth_m: float = math.nan
    speed_kn: float = math.nan
    heading_deg: float = math.nan
    pitch_deg: float = math.nan
    eps_override: str = ""
    """"engage" or "release": an EPS override request (firmware_py/override.py) with the order."""
    acknowledge: bool = False
    """The operator acknowledges an ended casualty recovery: control returns to the autopilot."""


@dataclass(frozen=True)
class Fault:
    """A fault injected by the plant at ``t_s`` (see the module docstring for the kinds)."""

    t_s: float
    kind: str
    angle_deg: float = math.nan
    hole_area_m2: float = math.nan
    compartment: str = "mid"
    channel: str = ""
    duration_s: float = math.inf
    value: float = math.nan
    """sensor_bias: the bias, in the channel's unit (m, rad, rad/s, m/s, rpm)."""

    def active(self, t: float) -> bool:
        """Active at time t: from t_s for duration_s, times within 1 ns of an edge taken as on
        it (a step's time k·dt in floating point may fall a hair short of the edge)."""
        return self.t_s - TIME_TOL_S <= t < self.t_s + self.duration_s - TIME_TOL_S


@dataclass(frozen=True)
class Scenario:
    """A validated scenario; ``path`` is the file it came from (for reports)."""

    name: str
    path: str
    vehicle: str = "suboff70"
    duration_s: float = 60.0
    eps: bool = False
    link: str = "mavlink"
    seed: int = 0
    lockstep: bool = True
    rate_hz: float = 20.0
    description: str = ""
    depth_m: float = 100.0
    speed_kn: float = 10.0
    heading_deg: float = 0.0
    orders: tuple[Order, ...] = field(default_factory=tuple)
    faults: tuple[Fault, ...] = field(default_factory=tuple)
    gcs_signing_key: str = ""

    @property
    def signing_key_path(self) -> Path | None:
        """The GCS signing key file (relative to the scenario's folder), or None."""
        if not self.gcs_signing_key:
            return None
        key = Path(self.gcs_signing_key)
        return key if key.is_absolute() else Path(self.path).parent / key

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def steps(self) -> int:
        return int(round(self.duration_s * self.rate_hz))

    def with_link(self, link: str | None) -> Scenario:
        """The same scenario over another link (CLI override)."""
        if link is None:
            return self
        if link not in LINKS:
            raise ScenarioError(f"link {link!r}: expected one of {', '.join(LINKS)}")
        return replace(self, link=link)


def _typed(file: str, key: str, value, kind: type):
    if kind is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(value, kind):
        return value
    raise ScenarioError(f"{file}: {key}: expected {kind.__name__}, got {value!r}")


def _table(file: str, prefix: str, raw: dict, spec: dict) -> dict:
    out = {}
    for key, value in raw.items():
        if key not in spec:
            raise ScenarioError(f"{file}: unknown key {prefix}{key!r}; allowed: "
                                f"{', '.join(sorted(spec))}")
        out[key] = _typed(file, prefix + key, value, spec[key])
    return out


def _finite(file: str, key: str, value: float) -> None:
    if not math.isfinite(value):
        raise ScenarioError(f"{file}: {key}: expected a finite number, got {value!r}")


@lru_cache(maxsize=8)
def vehicle_bounds(vehicle: str) -> dict:
    """The physical ranges a scenario on ``vehicle`` must respect, from its vehicle file."""
    from subeps.sim.schema import SchemaError
    from subeps.sim.vehicle import load_vehicle, vehicle_path

    try:
        path = vehicle_path(vehicle)
        values = load_vehicle(vehicle).values
    except SchemaError as e:
        raise ScenarioError(str(e)) from None
    lim = values.get("limits", {})
    surfaces = {s: math.degrees(values[s]["max_rad"])
                for s in ("stern_plane", "sail_plane", "rudder") if s in values}
    return {"file": str(path), "speed_max_kn": lim.get("speed_max_kn", math.inf),
            "collapse_depth_m": lim.get("collapse_depth_m", math.inf),
            "surface_max_deg": surfaces,
            "compartments": tuple(c["name"] for c in values.get("compartment", ()))
            or COMPARTMENTS}


def _in_range(file: str, key: str, value: float, lo: float, hi: float, what: str) -> None:
    _finite(file, key, value)
    if not lo <= value <= hi:
        raise ScenarioError(f"{file}: {key} = {value:g} is outside {what} [{lo:g}, {hi:g}]")


def check_against_vehicle(sc: Scenario, file: str | None = None) -> None:
    """Raise :class:`ScenarioError` (file and key named) where ``sc`` leaves the physical range
    of its vehicle: speeds beyond ``limits.speed_max_kn``, depths above the surface or past
    ``limits.collapse_depth_m``, jam angles past the surface's ``max_rad``, unknown
    compartments, negative times, durations or hole areas."""
    file = file or sc.path
    b = vehicle_bounds(sc.vehicle)
    vfile = Path(b["file"]).name
    speed = (0.0, b["speed_max_kn"], f"0 .. the vehicle's speed ({vfile} limits.speed_max_kn)")
    depth = (0.0, b["collapse_depth_m"], f"the surface .. the collapse depth ({vfile} "
             "limits.collapse_depth_m)")
    _in_range(file, "initial.speed_kn", sc.speed_kn, *speed)
    _in_range(file, "initial.depth_m", sc.depth_m, *depth)
    _finite(file, "initial.heading_deg", sc.heading_deg)
    for i, o in enumerate(sc.orders):
        where = f"orders[{i}]."
        _in_range(file, where + "t_s", o.t_s, 0.0, math.inf, "the run's time")
        if not math.isnan(o.speed_kn):
            _in_range(file, where + "speed_kn", o.speed_kn, *speed)
        if not math.isnan(o.depth_m):
            _in_range(file, where + "depth_m", o.depth_m, *depth)
        if not math.isnan(o.heading_deg):
            _finite(file, where + "heading_deg", o.heading_deg)
        if not math.isnan(o.pitch_deg):
            _in_range(file, where + "pitch_deg", o.pitch_deg, -90.0, 90.0, "a pitch angle")
    for i, f in enumerate(sc.faults):
        where = f"faults[{i}]."
        _in_range(file, where + "t_s", f.t_s, 0.0, math.inf, "the run's time")
        if f.duration_s < 0 or math.isnan(f.duration_s):
            raise ScenarioError(f"{file}: {where}duration_s = {f.duration_s:g}: expected >= 0")
        if f.kind.endswith("_jam"):
            surface = f.kind[: -len("_jam")]
            m = b["surface_max_deg"].get(surface, 90.0)
            _in_range(file, where + "angle_deg", f.angle_deg, -m, m,
                      f"the {surface}'s travel ({vfile} {surface}.max_rad)")
        elif f.kind == "flooding":
            _in_range(file, where + "hole_area_m2", f.hole_area_m2, 0.0, math.inf, "a hole area")
            if f.compartment not in b["compartments"]:
                raise ScenarioError(f"{file}: {where}compartment: {f.compartment!r} is not a "
                                    f"compartment of {sc.vehicle}; expected one of "
                                    f"{', '.join(b['compartments'])}")
        elif f.kind == "sensor_bias":
            _finite(file, where + "value", f.value)


def parse_scenario(raw: dict, file: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML tree and build the :class:`Scenario` (checked against its
    vehicle: :func:`check_against_vehicle`)."""
    top = _table(file, "", raw, _TOP)
    if top.get("link", "mavlink") not in LINKS:
        raise ScenarioError(f"{file}: link: expected one of {', '.join(LINKS)}")
    if top.get("duration_s", 60.0) <= 0 or top.get("rate_hz", 20.0) <= 0:
        raise ScenarioError(f"{file}: duration_s and rate_hz must be positive")
    initial = _table(file, "initial.", top.pop("initial", {}), _INITIAL)
    orders = []
    for i, o in enumerate(top.pop("orders", [])):
        if not isinstance(o, dict):
            raise ScenarioError(f"{file}: orders[{i}]: expected a table")
        o = _table(file, f"orders[{i}].", o, _ORDER)
        if "t_s" not in o or len(o) < 2:
            raise ScenarioError(f"{file}: orders[{i}]: needs t_s and at least one order")
        if o.get("eps_override", "engage") not in ("engage", "release"):
            raise ScenarioError(f"{file}: orders[{i}].eps_override: expected engage or "
                                "release")
        orders.append(Order(**o))
    faults = []
    for i, f in enumerate(top.pop("faults", [])):
        if not isinstance(f, dict):
            raise ScenarioError(f"{file}: faults[{i}]: expected a table")
        f = _table(file, f"faults[{i}].", f, _FAULT)
        kind = f.get("kind")
        if kind not in FAULT_KINDS or "t_s" not in f:
            raise ScenarioError(f"{file}: faults[{i}].kind: expected t_s and one of "
                                f"{', '.join(FAULT_KINDS)}, got {kind!r}")
        missing = [k for k in _FAULT_NEEDS[kind] if k not in f]
        if missing:
            raise ScenarioError(f"{file}: faults[{i}] ({kind}): missing {', '.join(missing)}")
        if kind in SENSOR_FAULTS:
            from subeps.sim.sensors import CHANNELS

            if f["channel"] not in CHANNELS:
                raise ScenarioError(f"{file}: faults[{i}].channel: expected one of "
                                    f"{', '.join(CHANNELS)}")
        faults.append(Fault(**f))
    name = Path(file).stem
    sc = Scenario(name=name, path=file, orders=tuple(sorted(orders, key=lambda o: o.t_s)),
                  faults=tuple(faults), **top, **initial)
    check_against_vehicle(sc, file)
    return sc


def bundled_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``hil/scenarios/``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario by path, or by bundled name (``depth_change_eps``)."""
    p = Path(path)
    if not p.exists() and (SCENARIO_DIR / f"{p.name}.toml").exists():
        p = SCENARIO_DIR / f"{p.name}.toml"
    if not p.exists():
        raise ScenarioError(f"{p}: no such scenario file, and no bundled scenario of that name; "
                            f"bundled: {', '.join(bundled_scenarios())}")
    try:
        raw = tomllib.loads(p.read_text())
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise ScenarioError(f"{p}: {e}") from e
    return parse_scenario(raw, str(p))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)                 # a TOML basic string
    return repr(v)


def to_toml(sc: Scenario) -> str:
    """TOML text that :func:`parse_scenario` turns back into ``sc`` (e.g. a derived scenario
    for the processes, which load their scenario from a file)."""
    top = {k: getattr(sc, k) for k in _TOP if k not in ("initial", "orders", "faults")}
    if sc.signing_key_path is not None:          # the derived file may live elsewhere
        top["gcs_signing_key"] = str(sc.signing_key_path.resolve())
    lines = [f"{k} = {_toml_value(v)}" for k, v in top.items()]
    lines += ["", "[initial]"] + [f"{k} = {_toml_value(getattr(sc, k))}" for k in _INITIAL]
    for o in sc.orders:
        lines += ["", "[[orders]]"] + [f"{k} = {_toml_value(getattr(o, k))}" for k in _ORDER
                                       if (getattr(o, k) if k in ("eps_override", "acknowledge")
                                           else math.isfinite(getattr(o, k)))]
    for f in sc.faults:
        keep = {"t_s", "kind", *_FAULT_NEEDS[f.kind]}
        if math.isfinite(f.duration_s):
            keep.add("duration_s")
        lines += ["", "[[faults]]"] + [f"{k} = {_toml_value(getattr(f, k))}" for k in _FAULT
                                       if k in keep]
    return "\n".join(lines) + "\n"


def write_scenario(sc: Scenario, path: str | Path) -> Scenario:
    """Write ``sc`` to ``path`` and return it loaded from there (its ``path`` set)."""
    Path(path).write_text(to_toml(sc))
    return load_scenario(path)
