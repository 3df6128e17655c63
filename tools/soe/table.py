"""The versioned SOE table: JSON (what the firmware loads), CSV, and time-history CSVs.

JSON layout (``schema = "subeps.soe"``, ``schema_version`` = :data:`SCHEMA_VERSION`): plain
per-speed arrays, index i for ``speed_kn[i]``; depths in m (positive down), angles in deg.

- ``speed_kn[]``; ``z_max_m[]`` the combined deep boundary and ``z_min_m[]`` the shallow one
  (``null`` where no depth is safe, with ``reason[]``); ``limiting_casualty[]`` (which casualty
  sets z_max; ``null`` when every casualty is recoverable from the limit depth) and
  ``limiting_shallow[]`` (``floor`` or a casualty); ``pitch_max_deg[]`` / ``pitch_min_deg[]``
  the operating pitch limits; ``speed_limits`` {min_kn, max_kn}.
- ``casualties.<name>``: per-speed arrays of that casualty's safe band (``z_max_m`` deep edge,
  ``z_min_m`` shallow edge, null where it has none), the cause beyond each edge, the peak depth
  and pitch of the edge run, and non-monotone grid points.
- ``vehicle`` {name, sha256, file} (also flat: ``vehicle_name``, ``vehicle_sha256``),
  ``spec`` (the values), ``scenarios`` (the casualties as
  run), ``limit_depth_m``, ``peak_pitch_deg``.

No timings or host names go into the table: it depends only on the spec and the vehicle file.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from subeps.sim.vehicle import Vehicle
from subeps.tools.soe.spec import SPEC_VERSION, resolve

SCHEMA_VERSION = 1
CASUALTY_TITLES = {"jam_dive": "jam to dive", "flooding": "flooding", "jam_rise": "jam to rise"}


def _deg(rad):
    return None if rad is None else math.degrees(rad)


def build_table(spec: dict, vehicle: Vehicle, raw: dict) -> dict:
    """Assemble the table from a sweep (:func:`tools.soe.sweep.sweep`)."""
    res = resolve(spec, vehicle)
    results = raw["results"]
    speeds = [r["speed_kn"] for r in results]
    lim = spec["limits"]
    # SOE speed limit: the highest grid speed up to which every speed has a safe depth band.
    soe_max = None
    for r in results:
        if not r["safe"]:
            break
        soe_max = r["speed_kn"]
    speed_max = None if soe_max is None else min(soe_max, res.speed_max_kn)
    table: dict = {
        "schema": "subeps.soe",
        "schema_version": SCHEMA_VERSION,
        "vehicle": {"name": vehicle.name, "sha256": vehicle.sha256, "file": vehicle.path.name},
        "vehicle_name": vehicle.name,
        "vehicle_sha256": vehicle.sha256,
        "spec_version": SPEC_VERSION,
        "spec_name": spec["name"],
        "limit_depth_m": res.limit_depth_m,
        "peak_pitch_deg": spec["criteria"]["peak_pitch_deg"],
        "speed_kn": speeds,
        "z_max_m": [r["z_max_m"] for r in results],
        "z_min_m": [r["z_min_m"] for r in results],
        "limiting_casualty": [r["limiting_casualty"] for r in results],
        "limiting_shallow": [r["limiting_shallow"] for r in results],
        "reason": [r["reason"] for r in results],
        "pitch_max_deg": [lim["pitch_max_deg"] for _ in results],
        "pitch_min_deg": [lim["pitch_min_deg"] for _ in results],
        "speed_limits": {"min_kn": lim["speed_min_kn"], "max_kn": speed_max,
                         "soe_max_kn": soe_max, "vehicle_max_kn": res.speed_max_kn},
        "casualties": {},
        "scenarios": {k: s.as_dict() for k, s in res.scenarios.items()},
        "spec": spec,
        "n_runs": raw["n_runs"],
        "n_steps": raw["n_steps"],
    }
    for name in res.scenarios:
        bands = [r["casualties"][name] for r in results]

        def edge(b, key, field):
            run = b.get(key)
            return None if run is None else run[field]

        deep = name != "jam_rise"
        table["casualties"][name] = {
            "title": CASUALTY_TITLES[name],
            "z_max_m": [b["z_bottom_m"] if b["exists"] else None for b in bands],
            "z_max_open": [b["bottom_open"] for b in bands],
            "z_max_cause": [b["bottom_cause"] for b in bands],
            "z_min_m": [b["z_top_m"] if b["exists"] else None for b in bands],
            "z_min_open": [b["top_open"] for b in bands],
            "z_min_cause": [b["top_cause"] for b in bands],
            "edge_z0_m": [edge(b, "bottom_run" if deep else "top_run", "z0_m") for b in bands],
            "peak_depth_m": [edge(b, "bottom_run" if deep else "top_run", "peak_depth_m")
                             for b in bands],
            "min_depth_m": [edge(b, "bottom_run" if deep else "top_run", "min_depth_m")
                            for b in bands],
            "t_peak_depth_s": [edge(b, "bottom_run" if deep else "top_run", "t_peak_depth_s")
                               for b in bands],
            "pitch_min_deg": [edge(b, "bottom_run" if deep else "top_run", "pitch_min_deg")
                              for b in bands],
            "pitch_max_deg": [edge(b, "bottom_run" if deep else "top_run", "pitch_max_deg")
                              for b in bands],
            "run_end": [edge(b, "bottom_run" if deep else "top_run", "end") for b in bands],
            "nonmonotone_safe_m": [b["nonmonotone_safe_m"] for b in bands],
            "reason": [b["reason"] for b in bands],
            "grid_m": bands[0]["grid_m"] if bands else [],
            "grid_safe": [b["grid_safe"] for b in bands],
            "n_runs": [b["n_runs"] for b in bands],
        }
    return table


def table_json(table: dict) -> str:
    """The table as JSON text (floats exact: shortest repr)."""
    return json.dumps(table, indent=1, allow_nan=False) + "\n"


CSV_COLUMNS = ("speed_kn", "z_max_m", "z_min_m", "limiting_casualty", "limiting_shallow",
               "pitch_max_deg", "pitch_min_deg")
CASUALTY_COLUMNS = ("z_max_m", "z_min_m", "peak_depth_m", "min_depth_m", "pitch_min_deg",
                    "pitch_max_deg", "z_max_cause", "z_min_cause")


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_csv(table: dict, path: Path) -> None:
    """One row per speed; '#' header lines carry the schema, vehicle, sha256 and the spec."""
    cas = list(table["casualties"])
    with open(path, "w", newline="") as f:
        f.write(f"# schema={table['schema']} schema_version={table['schema_version']}\n")
        f.write(f"# vehicle={table['vehicle']['name']} sha256={table['vehicle']['sha256']}\n")
        f.write(f"# limit_depth_m={table['limit_depth_m']!r} "
                f"peak_pitch_deg={table['peak_pitch_deg']!r} "
                f"speed_max_kn={table['speed_limits']['max_kn']!r}\n")
        f.write(f"# spec={json.dumps(table['spec'], separators=(',', ':'))}\n")
        w = csv.writer(f)
        w.writerow([*CSV_COLUMNS, *(f"{c}_{k}" for c in cas for k in CASUALTY_COLUMNS),
                    "reason"])
        for i in range(len(table["speed_kn"])):
            row = [_cell(table[k][i]) for k in CSV_COLUMNS]
            for c in cas:
                row += [_cell(table["casualties"][c][k][i]) for k in CASUALTY_COLUMNS]
            row.append(table["reason"][i])
            w.writerow(row)


def history_name(speed_kn: float, casualty: str, edge: str) -> str:
    return f"{casualty}_{edge}_{speed_kn:05.2f}kn.csv"


def write_histories(raw: dict, folder: Path) -> list[Path]:
    """Each casualty's edge runs at each speed as CSV time histories (all states and inputs);
    the header line says whether the run is the limiting one at its speed."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for r in raw["results"]:
        for h in r["histories"].values():
            p = folder / history_name(r["speed_kn"], h["casualty"], h["edge"])
            with open(p, "w", newline="") as f:
                f.write(f"# {h['casualty']} at {r['speed_kn']!r} kn from z0 = {h['z0_m']!r} m "
                        f"({h['edge']} edge of its safe band"
                        f"{', the limiting run at this speed' if h['limiting'] else ''}), "
                        f"run end: {h['end']}\n")
                w = csv.writer(f)
                w.writerow(h["columns"])
                for row in h["rows"]:
                    w.writerow([repr(float(x)) for x in row])
            paths.append(p)
    return paths


def write_outputs(table: dict, raw: dict, out: Path, stem: str) -> dict[str, Path]:
    """Write ``<stem>.json``, ``<stem>.csv`` and ``histories/`` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / f"{stem}.json", "csv": out / f"{stem}.csv",
             "histories": out / "histories"}
    paths["json"].write_text(table_json(table))
    write_csv(table, paths["csv"])
    write_histories(raw, paths["histories"])
    return paths


def load_table(path: str | Path) -> dict:
    """Read a table and check its schema version."""
    t = json.loads(Path(path).read_text())
    if t.get("schema") != "subeps.soe" or t.get("schema_version") != SCHEMA_VERSION:
        raise ValueError(f"{path}: not a subeps.soe table of schema_version {SCHEMA_VERSION}")
    return t
