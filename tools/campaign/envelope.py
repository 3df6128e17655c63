"""What the verdicts judge against: the shipped SOE table, the SOE spec's criteria, the EPS margins.

Three sources, each read by one small function so that a change of source is one line:

* :func:`read_soe_table` — the firmware's SOE table (``firmware_py/data/soe/<vehicle>.json``:
  per speed the deep and shallow boundaries, the limiting casualty, the pitch limits);
* :func:`read_soe_criteria` — the SOE spec (``tools/soe/default_spec.toml`` through
  :func:`subeps.tools.soe.spec.load_spec`): limit depth (default: the vehicle's
  ``limits.test_depth_m``), peak-pitch criterion, broach depth, each casualty's detection delay,
  the flooding hole and the jam angle;
* :func:`read_eps_margins` — the EPS configuration (``firmware_py/data/eps_<vehicle>.toml``:
  depth margins, speed margin, pitch limit and margin, the pitch-order guard band) and the
  autopilot's depth-rate reference and speed-reference acceleration
  (``autopilot_<vehicle>.toml``), which say how fast a depth or a speed order can be reached;
* :func:`read_plane_authority` — the plant itself: per speed, the pitch both planes hold at
  full rise, which says which pitch orders the boat can reach at all (at 3 kn 2.8° with the
  stern planes alone: the planes reverse at 3.9 kn).

Boundaries between the table's speeds are interpolated linearly and held flat beyond its ends
(as the SIL summary does); depths are positive down.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from subeps.firmware_py.signals import KNOT_MPS


def _firmware_data() -> Path:
    import subeps.firmware_py

    return Path(subeps.firmware_py.__file__).with_name("data")


def read_soe_table(vehicle: str) -> dict:
    """The shipped SOE table of ``vehicle`` through the one loader
    (:func:`subeps.firmware_py.soe_table.load_soe_table`): its robust boundary, the one the
    firmware's EPS limits to, with the table's provenance."""
    from subeps.firmware_py.soe_table import DATA_DIR, load_soe_table

    p = DATA_DIR / f"{vehicle}.json"
    t = load_soe_table(vehicle, p)
    return {"path": str(p), "sha256": hashlib.sha256(p.read_bytes()).hexdigest(),
            "boundary": t.boundary, "provenance": t.provenance.summary(),
            "speed_kn": list(t.speed_kn),
            "z_max_m": [z if ok else -1.0 for z, ok in zip(t.z_max_m, t.safe, strict=True)],
            "z_min_m": [z if ok else 0.0 for z, ok in zip(t.z_min_m, t.safe, strict=True)],
            "pitch_max_deg": list(t.pitch_max_deg), "pitch_min_deg": list(t.pitch_min_deg),
            "limiting_casualty": list(t.limiting_casualty)}


def read_soe_criteria(vehicle_values: dict, spec_path: str | Path | None = None) -> dict:
    """Criteria of the SOE spec the table was built with (limit depth, pitch, delays, hole)."""
    from subeps.tools.soe.spec import DEFAULT_SPEC, load_spec

    spec = load_spec(spec_path)
    crit = spec["criteria"]
    limit = crit["limit_depth_m"]
    if limit is None:
        limit = float(vehicle_values["limits"]["test_depth_m"])
    delays = {c: float(spec[c]["detection_delay_s"]) for c in (
        "jam_dive", "jam_rise", "sail_jam_dive", "sail_jam_rise", "rudder_jam", "flooding")}
    return {"path": str(spec_path or DEFAULT_SPEC), "limit_depth_m": float(limit),
            "peak_pitch_deg": float(crit["peak_pitch_deg"]), "broach_m": float(crit["broach_m"]),
            "surface_m": float(crit["surface_m"]),
            "detection_delay_s": delays,
            "hole_area_m2": float(spec["flooding"]["hole_area_m2"]),
            "jam_deg": float(spec["jam_dive"]["jam_deg"]),
            "rise_jam_deg": float(spec["jam_rise"]["jam_deg"])}


def read_eps_margins(vehicle: str) -> dict:
    """The EPS margins and the autopilot's depth-rate reference of ``vehicle``, as the
    firmware itself loads them (its parameter record: the one reader of its data files)."""
    from subeps.firmware_py.firmware import load_params

    p = load_params(vehicle, eps_enabled=True)[0]
    eps, ap = p["eps"], p["autopilot"]
    keys = ("depth_margin_m", "depth_shallow_margin_m", "speed_margin_mps", "pitch_max_rad",
            "pitch_margin_rad", "pitch_order_depth_band_m")
    return {**{k: float(eps[k]) for k in keys},
            "depth_rate_per_speed2": float(ap["depth_rate_per_speed2"]),
            "depth_rate_limit_mps": float(ap["depth_rate_limit_mps"]),
            "depth_rate_min_mps": float(ap["depth_rate_min_mps"]),
            "speed_accel_mps2": float(ap["speed_accel_mps2"])}


AUTHORITY_HOLD_S = 60.0
"""How long the planes are held at full rise for :func:`read_plane_authority` (the pitch has
settled at the slow speeds where it binds: 2.8° at 3 kn, 5.7° at 4 kn with the stern planes)."""


def read_plane_authority(vehicle: str, depth_m: float = 150.0) -> dict:
    """Per speed of the grid 1-20 kn: the largest pitch (deg) the boat reaches from level trim
    at ``depth_m`` with both planes held at full rise for :data:`AUTHORITY_HOLD_S` — the
    largest pitch order it can fly at that speed (by symmetry also nose down)."""
    from subeps.sim.trim import trim_level
    from subeps.sim.vehicle import load_vehicle

    v = load_vehicle(vehicle)
    iu, si = v.input_index, v.state_index
    speeds = np.arange(1.0, 20.0 + 1e-9, 1.0)
    X, U = [], []
    for kn in speeds:
        tr = trim_level(v, speed_kn=float(kn), depth_m=depth_m)
        u = tr.u.copy()
        for plane in ("stern_plane", "sail_plane"):
            u[iu[f"{plane}_cmd_rad"]] = -v.values[plane]["max_rad"]     # full rise
        X.append(tr.x)
        U.append(u)
    dt, X, U = 0.05, np.array(X), np.array(U)
    peak = X[:, si["theta_rad"]].copy()
    for _ in range(int(round(AUTHORITY_HOLD_S))):          # 1 s at a time: the largest pitch
        X = v.step_batch(X, U, dt=dt, n=20)                 # (fast boats pitch past 45° and
        peak = np.maximum(peak, X[:, si["theta_rad"]])      # climb out of the model's range)
    return {"speed_kn": speeds.tolist(), "pitch_deg": np.degrees(peak).tolist(),
            "hold_s": AUTHORITY_HOLD_S, "depth_m": depth_m}


@dataclass(frozen=True)
class Envelope:
    """The SOE table with the criteria and margins; boundaries as functions of speed (kn)."""

    vehicle: str
    speed_kn: np.ndarray
    z_max_m: np.ndarray
    z_min_m: np.ndarray
    pitch_max_deg: float
    pitch_min_deg: float
    criteria: dict
    margins: dict
    limits: dict             # the vehicle file's limits (test, collapse depth, speed)
    compartments: tuple[str, ...]
    surface_max_deg: dict    # plane / rudder travel
    table: dict              # read_soe_table's provenance (path, sha256, limiting casualty)
    authority: dict          # read_plane_authority

    def z_max(self, u_kn):
        return np.interp(u_kn, self.speed_kn, self.z_max_m)

    def z_min(self, u_kn):
        return np.interp(u_kn, self.speed_kn, self.z_min_m)

    def z_hi(self, u_kn):
        """Deep boundary less the EPS depth margin."""
        return self.z_max(u_kn) - self.margins["depth_margin_m"]

    def z_lo(self, u_kn):
        """Shallow boundary plus the EPS shallow margin."""
        return self.z_min(u_kn) + self.margins["depth_shallow_margin_m"]

    @property
    def speed_margin_kn(self) -> float:
        return self.margins["speed_margin_mps"] / KNOT_MPS

    @property
    def pitch_inside_deg(self) -> float:
        """The pitch limit less the EPS pitch margin."""
        m = self.margins
        return math.degrees(m["pitch_max_rad"] - m["pitch_margin_rad"])

    def pitch_authority_deg(self, u_kn):
        """The largest pitch the planes hold at speed ``u_kn`` (:func:`read_plane_authority`)."""
        a = self.authority
        return np.interp(u_kn, a["speed_kn"], a["pitch_deg"])

    def depth_rate_mps(self, u_mps):
        """The autopilot's reference depth rate at speed ``u_mps``."""
        m = self.margins
        return np.minimum(m["depth_rate_limit_mps"],
                          np.maximum(m["depth_rate_min_mps"],
                                     m["depth_rate_per_speed2"] * u_mps ** 2))

    def provenance(self) -> dict:
        """What the verdicts were judged against (for campaign.json)."""
        return {"soe_table": {"path": Path(self.table["path"]).name,
                              "sha256": self.table["sha256"],
                              "boundary": self.table["boundary"],
                              "provenance": self.table["provenance"]},
                "criteria": self.criteria | {"path": Path(self.criteria["path"]).name},
                "eps_margins": self.margins, "vehicle_limits": self.limits,
                "plane_authority": self.authority,
                "pitch_limits_deg": [self.pitch_min_deg, self.pitch_max_deg]}


@lru_cache(maxsize=4)
def load_envelope(vehicle: str = "suboff70") -> Envelope:
    """The envelope of ``vehicle`` (cached per process)."""
    from subeps.sim.vehicle import load_vehicle

    values = load_vehicle(vehicle).values
    t = read_soe_table(vehicle)
    return Envelope(
        vehicle=vehicle, speed_kn=np.array(t["speed_kn"]), z_max_m=np.array(t["z_max_m"]),
        z_min_m=np.array(t["z_min_m"]), pitch_max_deg=min(t["pitch_max_deg"]),
        pitch_min_deg=max(t["pitch_min_deg"]), criteria=read_soe_criteria(values),
        margins=read_eps_margins(vehicle), limits=dict(values["limits"]),
        compartments=tuple(c["name"] for c in values["compartment"]),
        surface_max_deg={s: math.degrees(values[s]["max_rad"])
                         for s in ("stern_plane", "sail_plane", "rudder")},
        table=t, authority=read_plane_authority(vehicle))
