"""The one loader of SOE tables (``subeps soe`` output): for the firmware, the SIL and the tools.

A pure data loader (json and validation only; it imports nothing of sim, tools or hil).
:func:`load_soe_table` returns a frozen :class:`SoeTable` with the chosen boundary (the robust
one by default, ``boundary="nominal"`` for the SOE of the unperturbed vehicle file), each
casualty's own boundaries, the limiting casualty per speed and the table's provenance (vehicle
sha256, spec name and sha256, samples, seed, share, schema version), which the EPS reports
with its limits. Old schema versions and malformed files are refused with a
:class:`SoeTableError` naming the file and the key.

Depths are in m (positive down), speeds in kn. A speed with no safe depth has
``z_max_m = z_min_m = nan`` (and ``safe[i] = False``).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

SCHEMA = "subeps.soe"
SCHEMA_VERSION = 2
BOUNDARIES = ("robust", "nominal")
DATA_DIR = Path(__file__).with_name("data") / "soe"


class SoeTableError(ValueError):
    """An SOE table file is missing, of another schema version, or malformed."""


@dataclass(frozen=True)
class Provenance:
    """Where a table comes from: enough to rebuild it bit for bit."""

    vehicle_name: str
    vehicle_file: str
    vehicle_sha256: str
    spec_name: str
    spec_sha256: str
    samples: int
    seed: int | None
    share: float | None
    confidence: float | None
    schema_version: int

    def summary(self) -> str:
        """One line for status messages and logs."""
        rob = (f"robust {self.share:g} share / {self.confidence:g} confidence of "
               f"{self.samples} samples, seed {self.seed}" if self.samples else "nominal only")
        return (f"SOE {self.vehicle_name} sha256 {self.vehicle_sha256[:12]} spec "
                f"{self.spec_name} {self.spec_sha256[:12]} ({rob}), schema {self.schema_version}")


@dataclass(frozen=True)
class CasualtyBoundary:
    """One casualty's nominal safe band per speed (nan: none, or not bounded on that side:
    ``z_max_open`` / ``z_min_open``)."""

    name: str
    title: str
    z_max_m: tuple[float, ...]
    z_min_m: tuple[float, ...]


@dataclass(frozen=True)
class SoeTable:
    """A loaded SOE table: the chosen boundary and what it rests on."""

    path: str
    boundary: str
    speed_kn: tuple[float, ...]
    z_max_m: tuple[float, ...]
    z_min_m: tuple[float, ...]
    safe: tuple[bool, ...]
    limiting_casualty: tuple[str | None, ...]
    limiting_shallow: tuple[str | None, ...]
    speed_min_kn: float
    speed_max_kn: float | None
    pitch_max_deg: tuple[float, ...]
    pitch_min_deg: tuple[float, ...]
    limit_depth_m: float
    casualties: dict[str, CasualtyBoundary]
    provenance: Provenance
    available: tuple[str, ...]
    sha256: str
    """sha256 of the table file's bytes, as read (hex)."""

    @property
    def table_id(self) -> int:
        """The table's id on the wire: :func:`table_id` of its file's sha256."""
        return table_id(self.sha256)


def table_id(sha256_hex: str) -> int:
    """The uint32 that names an SOE table on the wire (EPS status ``soe_table_id``): the first
    4 bytes of the table file's sha256, big-endian, i.e. its first 8 hex digits."""
    return int.from_bytes(bytes.fromhex(sha256_hex)[:4], "big")


def _err(path, key: str, what: str) -> SoeTableError:
    return SoeTableError(f"{path}: key {key!r}: {what}")


def read_table_json(path: str | Path) -> dict:
    """The table file as a dict, after the schema and version checks (no deep validation)."""
    return _read_table(Path(path))[0]


def _read_table(p: Path) -> tuple[dict, str]:
    """(the table file as a dict, the sha256 of its bytes), after the schema checks."""
    try:
        raw = p.read_bytes()
        d = json.loads(raw.decode())
    except FileNotFoundError:
        raise SoeTableError(f"{p}: no such SOE table (build it with `subeps soe`)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SoeTableError(f"{p}: not a JSON SOE table: {e}") from None
    if not isinstance(d, dict):
        raise SoeTableError(f"{p}: not a JSON SOE table (top level is not an object)")
    if d.get("schema") != SCHEMA:
        raise _err(p, "schema", f"expected {SCHEMA!r}, got {d.get('schema')!r}")
    v = d.get("schema_version")
    if v != SCHEMA_VERSION:
        raise _err(p, "schema_version", f"{v!r} is not supported: this firmware reads "
                   f"schema_version {SCHEMA_VERSION} (robust and nominal boundaries, every "
                   "casualty, provenance); rebuild the table with `subeps soe`")
    return d, hashlib.sha256(raw).hexdigest()


def _floats(p, key: str, values, n: int, allow_none: bool = True) -> tuple[float, ...]:
    if not isinstance(values, list) or len(values) != n:
        raise _err(p, key, f"expected a list of {n} numbers (one per speed)")
    out = []
    for i, z in enumerate(values):
        if z is None and allow_none:
            out.append(math.nan)
        elif isinstance(z, int | float) and not isinstance(z, bool) and math.isfinite(z):
            out.append(float(z))
        else:
            raise _err(p, f"{key}[{i}]", f"expected a finite number{' or null' * allow_none}, "
                       f"got {z!r}")
    return tuple(out)


def _names(p, key: str, values, n: int) -> tuple[str | None, ...]:
    if not isinstance(values, list) or len(values) != n or not all(
            v is None or isinstance(v, str) for v in values):
        raise _err(p, key, f"expected a list of {n} names or nulls (one per speed)")
    return tuple(values)


def _section(p, d: dict, key: str) -> dict:
    s = d.get(key)
    if not isinstance(s, dict):
        raise _err(p, key, "missing or not an object")
    return s


def load_soe_table(vehicle: str = "suboff70", path: str | Path | None = None,
                   boundary: str = "robust") -> SoeTable:
    """Load and validate an SOE table (default: the shipped ``data/soe/<vehicle>.json``).

    ``boundary``: "robust" (default; the table must have been built with samples) or
    "nominal". Raises :class:`SoeTableError` naming the file and the key on any problem.
    """
    p = Path(path) if path is not None else DATA_DIR / f"{vehicle}.json"
    if boundary not in BOUNDARIES:
        raise SoeTableError(f"{p}: boundary must be one of {BOUNDARIES}, got {boundary!r}")
    d, sha256 = _read_table(p)
    speeds = d.get("speed_kn")
    if not isinstance(speeds, list) or not speeds:
        raise _err(p, "speed_kn", "expected a non-empty list of speeds")
    n = len(speeds)
    speed = _floats(p, "speed_kn", speeds, n, allow_none=False)
    if any(b <= a for a, b in zip(speed, speed[1:], strict=False)):
        raise _err(p, "speed_kn", "speeds must increase strictly")
    available = tuple(b for b in BOUNDARIES if isinstance(d.get(b), dict))
    if boundary not in available:
        raise _err(p, boundary, f"this table has no {boundary} boundary (it has "
                   f"{', '.join(available) or 'none'}); build it with `subeps soe --samples N` "
                   "for a robust one, or load boundary='nominal'")
    sec = _section(p, d, boundary)
    z_max = _floats(p, f"{boundary}.z_max_m", sec.get("z_max_m"), n)
    z_min = _floats(p, f"{boundary}.z_min_m", sec.get("z_min_m"), n)
    for i, (lo, hi) in enumerate(zip(z_min, z_max, strict=True)):
        if math.isnan(lo) != math.isnan(hi):
            raise _err(p, f"{boundary}.z_min_m[{i}]", "null on one boundary only")
        if not math.isnan(lo) and not 0.0 <= lo <= hi:
            raise _err(p, f"{boundary}.z_min_m[{i}]", f"shallow boundary {lo} m not within "
                       f"[0, z_max = {hi} m]")
    lim = _names(p, f"{boundary}.limiting_casualty", sec.get("limiting_casualty"), n)
    lim_s = _names(p, f"{boundary}.limiting_shallow", sec.get("limiting_shallow"), n)
    sl = sec.get("speed_limits")
    if not isinstance(sl, dict) or not isinstance(sl.get("min_kn"), int | float) or not (
            sl.get("max_kn") is None or isinstance(sl.get("max_kn"), int | float)):
        raise _err(p, f"{boundary}.speed_limits", "expected {min_kn, max_kn} numbers")
    limit = d.get("limit_depth_m")
    if not isinstance(limit, int | float) or not limit > 0:
        raise _err(p, "limit_depth_m", f"expected a positive number, got {limit!r}")
    pitch_max = _floats(p, "pitch_max_deg", d.get("pitch_max_deg"), n, allow_none=False)
    pitch_min = _floats(p, "pitch_min_deg", d.get("pitch_min_deg"), n, allow_none=False)
    cas = {}
    for name, c in _section(p, d, "casualties").items():
        if not isinstance(c, dict):
            raise _err(p, f"casualties.{name}", "not an object")
        cas[name] = CasualtyBoundary(
            name, str(c.get("title", name)),
            _floats(p, f"casualties.{name}.z_max_m", c.get("z_max_m"), n),
            _floats(p, f"casualties.{name}.z_min_m", c.get("z_min_m"), n))
    unknown = sorted({x for x in lim if x is not None} - set(cas))
    if unknown:
        raise _err(p, f"{boundary}.limiting_casualty", f"names unknown casualties {unknown}")
    pv = _section(p, d, "provenance")
    try:
        prov = Provenance(
            vehicle_name=str(pv["vehicle_name"]), vehicle_file=str(pv["vehicle_file"]),
            vehicle_sha256=str(pv["vehicle_sha256"]), spec_name=str(pv["spec_name"]),
            spec_sha256=str(pv["spec_sha256"]), samples=int(pv["samples"]),
            seed=None if pv["seed"] is None else int(pv["seed"]),
            share=None if pv["share"] is None else float(pv["share"]),
            confidence=None if pv["confidence"] is None else float(pv["confidence"]),
            schema_version=int(pv["schema_version"]))
    except (KeyError, TypeError, ValueError) as e:
        raise _err(p, "provenance", f"incomplete or mistyped ({e!r}); expected vehicle_name, "
                   "vehicle_file, vehicle_sha256, spec_name, spec_sha256, samples, seed, share, "
                   "confidence, schema_version") from None
    if boundary == "robust" and prov.samples <= 0:
        raise _err(p, "provenance.samples", "a robust boundary needs samples > 0")
    return SoeTable(
        path=str(p), boundary=boundary, speed_kn=speed, z_max_m=z_max, z_min_m=z_min,
        safe=tuple(not math.isnan(z) for z in z_max), limiting_casualty=lim,
        limiting_shallow=lim_s, speed_min_kn=float(sl["min_kn"]),
        speed_max_kn=None if sl["max_kn"] is None else float(sl["max_kn"]),
        pitch_max_deg=pitch_max, pitch_min_deg=pitch_min, limit_depth_m=float(limit),
        casualties=cas, provenance=prov, available=available, sha256=sha256)
