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
    [[faults]]  t_s = 30.0  kind = "link_loss"  duration_s = 1.0

Fault kinds: stern_plane_jam, sail_plane_jam, rudder_jam (angle_deg), flooding (hole_area_m2,
compartment fwd|mid|aft), sensor_dropout (channel of :data:`sim.sensors.CHANNELS`,
duration_s), link_loss (duration_s).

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
from pathlib import Path

LINKS = ("mavlink", "can", "inproc")
FAULT_KINDS = ("stern_plane_jam", "sail_plane_jam", "rudder_jam", "flooding", "sensor_dropout",
               "link_loss")
COMPARTMENTS = ("fwd", "mid", "aft")
SCENARIO_DIR = Path(__file__).with_name("scenarios")

_TOP = {"vehicle": str, "duration_s": float, "eps": bool, "link": str, "seed": int,
        "lockstep": bool, "rate_hz": float, "description": str, "initial": dict,
        "orders": list, "faults": list, "gcs_signing_key": str}
_INITIAL = {"depth_m": float, "speed_kn": float, "heading_deg": float}
_ORDER = {"t_s": float, "depth_m": float, "speed_kn": float, "heading_deg": float,
          "pitch_deg": float, "eps_override": str, "acknowledge": bool}
EPS_OVERRIDE_REQUESTS = {"": 0, "engage": 1, "release": 2}
"""A scenario order's ``eps_override`` as the ICD's SUBEPS_EPS_OVERRIDE value."""
_FAULT = {"t_s": float, "kind": str, "angle_deg": float, "hole_area_m2": float,
          "compartment": str, "channel": str, "duration_s": float}
_FAULT_NEEDS = {"stern_plane_jam": ("angle_deg",), "sail_plane_jam": ("angle_deg",),
                "rudder_jam": ("angle_deg",), "flooding": ("hole_area_m2", "compartment"),
                "sensor_dropout": ("channel", "duration_s"), "link_loss": ("duration_s",)}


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

    def active(self, t: float) -> bool:
        return self.t_s <= t < self.t_s + self.duration_s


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


def parse_scenario(raw: dict, file: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML tree and build the :class:`Scenario`."""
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
        if kind == "flooding" and f["compartment"] not in COMPARTMENTS:
            raise ScenarioError(f"{file}: faults[{i}].compartment: expected one of "
                                f"{', '.join(COMPARTMENTS)}")
        if kind == "sensor_dropout":
            from subeps.sim.sensors import CHANNELS

            if f["channel"] not in CHANNELS:
                raise ScenarioError(f"{file}: faults[{i}].channel: expected one of "
                                    f"{', '.join(CHANNELS)}")
        faults.append(Fault(**f))
    name = Path(file).stem
    return Scenario(name=name, path=file, orders=tuple(sorted(orders, key=lambda o: o.t_s)),
                    faults=tuple(faults), **top, **initial)


def load_scenario(path: str | Path) -> Scenario:
    """Load a scenario by path, or by bundled name (``depth_change_eps``)."""
    p = Path(path)
    if not p.exists() and (SCENARIO_DIR / f"{p.name}.toml").exists():
        p = SCENARIO_DIR / f"{p.name}.toml"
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
