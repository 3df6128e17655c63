"""The versioned SOE table: JSON (what the firmware loads), CSV, and time-history CSVs.

JSON layout (``schema = "subeps.soe"``, ``schema_version`` = :data:`SCHEMA_VERSION`): plain
per-speed arrays, index i for ``speed_kn[i]``; depths in m (positive down), angles in deg.

- ``provenance``: vehicle name, file and sha256, spec name and sha256 (of its values), samples,
  seed, share, confidence, schema version: what the firmware reports with its limits.
- ``nominal``: the SOE of the vehicle file as it is: ``z_max_m[]`` the deep boundary and
  ``z_min_m[]`` the shallow one (``null`` where no depth is safe, with ``reason[]``),
  ``limiting_casualty[]`` (which casualty sets z_max; ``null`` when every casualty is
  recoverable from the limit depth), ``limiting_cause[]`` (depth, pitch, heel, no_surface …),
  ``limiting_shallow[]`` (``floor`` or a casualty), ``speed_limits``.
- ``robust``: ``null`` (no samples) or the SOE that holds for ``share`` of ``samples``
  perturbed vehicles with ``confidence_achieved`` (order statistic ``order_statistic``):
  ``z_max_m[]``, ``z_min_m[]``, ``limiting_casualty[]`` and ``limiting_cause[]`` (of the
  samples that fail just outside it), ``limiting_shallow[]``, ``speed_limits``,
  ``share_unsafe_at_nominal_z_max[]`` / ``_z_min[]`` (the share of the samples for which the
  nominal boundary fails), and the perturbations drawn.
- ``boundary``: "robust" when there is one, else "nominal"; the top-level ``z_max_m``,
  ``z_min_m``, ``limiting_casualty`` are that boundary's.
- ``casualties.<name>``: per-speed arrays of that casualty's nominal safe band (``z_max_m``
  deep edge, ``z_min_m`` shallow edge, null where it has none), the cause beyond each edge, the
  peak depth, pitch and heel of the edge run, and non-monotone grid points.
- ``vehicle`` {name, sha256, file}, ``spec`` (the values), ``scenarios`` (the casualties as
  run, with their crew laws), ``limit_depth_m``, ``peak_pitch_deg``, ``peak_heel_deg``.

No timings or host names go into the table: it depends only on the spec, the vehicle file,
the number of samples and the seed. Reading tables (any version check) is
:mod:`firmware_py.soe_table`.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from subeps.firmware_py.soe_table import SCHEMA, SCHEMA_VERSION, read_table_json
from subeps.sim.vehicle import Vehicle
from subeps.tools.soe.spec import JAMS, SPEC_VERSION, resolve, spec_sha256

CASUALTY_TITLES = {"jam_dive": "stern-plane jam to dive", "jam_rise": "stern-plane jam to rise",
                   "sail_jam_dive": "sail-plane jam to dive",
                   "sail_jam_rise": "sail-plane jam to rise", "rudder_jam": "rudder jam"}


def casualty_title(name: str) -> str:
    if name.startswith("flooding_"):
        return f"flooding {name.split('_', 1)[1]}"
    return CASUALTY_TITLES.get(name, name)


def speed_limits(speeds: list[float], z_max: list, lim: dict, vmax: float) -> dict:
    """SOE speed limit: the highest grid speed up to which every speed has a safe band."""
    soe_max = None
    for u, z in zip(speeds, z_max, strict=True):
        if z is None:
            break
        soe_max = u
    return {"min_kn": lim["speed_min_kn"],
            "max_kn": None if soe_max is None else min(soe_max, vmax),
            "soe_max_kn": soe_max, "vehicle_max_kn": vmax}


def build_table(spec: dict, vehicle: Vehicle, raw: dict) -> dict:
    """Assemble the table from a sweep (:func:`tools.soe.sweep.sweep`)."""
    res = resolve(spec, vehicle)
    results = raw["results"]
    speeds = [r["speed_kn"] for r in results]
    lim = spec["limits"]
    rob = raw.get("robust")
    nominal = {
        "z_max_m": [r["z_max_m"] for r in results],
        "z_min_m": [r["z_min_m"] for r in results],
        "limiting_casualty": [r["limiting_casualty"] for r in results],
        "limiting_cause": [r["limiting_cause"] for r in results],
        "limiting_shallow": [r["limiting_shallow"] for r in results],
        "reason": [r["reason"] for r in results],
        "speed_limits": speed_limits(speeds, [r["z_max_m"] for r in results], lim,
                                     res.speed_max_kn),
    }
    robust = None
    if rob is not None:
        robust = {k: rob[k] for k in ("samples", "seed", "share", "confidence",
                                      "order_statistic", "confidence_achieved",
                                      "confidence_met", "z_max_m", "z_min_m",
                                      "limiting_casualty", "limiting_cause",
                                      "limiting_shallow", "share_unsafe_at_nominal_z_max",
                                      "share_unsafe_at_nominal_z_min", "n_runs", "n_steps",
                                      "rounds")}
        robust["speed_limits"] = speed_limits(speeds, rob["z_max_m"], lim, res.speed_max_kn)
        robust["perturbations"] = spec["robust"]["perturbation"]
    chosen = robust if robust is not None else nominal
    provenance = {"vehicle_name": vehicle.name, "vehicle_file": vehicle.path.name,
                  "vehicle_sha256": vehicle.sha256, "spec_name": spec["name"],
                  "spec_sha256": spec_sha256(spec), "spec_version": SPEC_VERSION,
                  "samples": 0 if rob is None else rob["samples"],
                  "seed": None if rob is None else rob["seed"],
                  "share": None if rob is None else rob["share"],
                  "confidence": None if rob is None else rob["confidence"],
                  "schema_version": SCHEMA_VERSION}
    table: dict = {
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "provenance": provenance,
        "vehicle": {"name": vehicle.name, "sha256": vehicle.sha256, "file": vehicle.path.name},
        "spec_name": spec["name"],
        "limit_depth_m": res.limit_depth_m,
        "peak_pitch_deg": spec["criteria"]["peak_pitch_deg"],
        "peak_heel_deg": spec["criteria"]["peak_heel_deg"],
        "floor_m": lim["floor_m"],
        "speed_kn": speeds,
        "boundary": "robust" if robust is not None else "nominal",
        "z_max_m": chosen["z_max_m"],
        "z_min_m": chosen["z_min_m"],
        "limiting_casualty": chosen["limiting_casualty"],
        "speed_limits": chosen["speed_limits"],
        "pitch_max_deg": [lim["pitch_max_deg"] for _ in results],
        "pitch_min_deg": [lim["pitch_min_deg"] for _ in results],
        "nominal": nominal,
        "robust": robust,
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

        kind = res.scenarios[name].kind
        table["casualties"][name] = {
            "title": casualty_title(name),
            "kind": kind,
            "section": res.judges[name].section,
            "surface": spec[name]["surface"] if name in JAMS else None,
            "compartment": name.split("_", 1)[1] if kind == "flooding" else None,
            "z_max_m": [b["z_bottom_m"] if b["exists"] else None for b in bands],
            "z_max_open": [b["bottom_open"] for b in bands],
            "z_max_cause": [b["bottom_cause"] for b in bands],
            "z_min_m": [b["z_top_m"] if b["exists"] else None for b in bands],
            "z_min_open": [b["top_open"] for b in bands],
            "z_min_cause": [b["top_cause"] for b in bands],
            "edge_z0_m": [edge(b, "bottom_run", "z0_m") for b in bands],
            "peak_depth_m": [edge(b, "bottom_run", "peak_depth_m") for b in bands],
            "min_depth_m": [edge(b, "top_run", "min_depth_m") for b in bands],
            "t_peak_depth_s": [edge(b, "bottom_run", "t_peak_depth_s") for b in bands],
            "pitch_min_deg": [edge(b, "bottom_run", "pitch_min_deg") for b in bands],
            "pitch_max_deg": [edge(b, "bottom_run", "pitch_max_deg") for b in bands],
            "heel_max_deg": [edge(b, "bottom_run", "heel_max_deg") for b in bands],
            "run_end": [edge(b, "bottom_run", "end") for b in bands],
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


CSV_COLUMNS = ("speed_kn", "z_max_m", "z_min_m", "limiting_casualty", "limiting_cause",
               "limiting_shallow")
ROBUST_COLUMNS = ("z_max_m", "z_min_m", "limiting_casualty")
CASUALTY_COLUMNS = ("z_max_m", "z_min_m", "peak_depth_m", "pitch_min_deg", "pitch_max_deg",
                    "heel_max_deg", "z_max_cause", "z_min_cause")


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def write_csv(table: dict, path: Path) -> None:
    """One row per speed (nominal, robust, then each casualty); '#' header lines carry the
    schema, the provenance and the spec."""
    cas = list(table["casualties"])
    rob = table["robust"]
    prov = table["provenance"]
    with open(path, "w", newline="") as f:
        f.write(f"# schema={table['schema']} schema_version={table['schema_version']} "
                f"boundary={table['boundary']}\n")
        f.write(f"# vehicle={prov['vehicle_name']} sha256={prov['vehicle_sha256']} "
                f"spec={prov['spec_name']} spec_sha256={prov['spec_sha256']} "
                f"samples={prov['samples']} seed={prov['seed']} share={prov['share']} "
                f"confidence={prov['confidence']}\n")
        f.write(f"# limit_depth_m={table['limit_depth_m']!r} "
                f"peak_pitch_deg={table['peak_pitch_deg']!r} "
                f"peak_heel_deg={table['peak_heel_deg']!r} "
                f"speed_max_kn={table['speed_limits']['max_kn']!r}\n")
        f.write(f"# spec={json.dumps(table['spec'], separators=(',', ':'))}\n")
        w = csv.writer(f)
        w.writerow([*(f"nominal_{k}" if k != "speed_kn" else k for k in CSV_COLUMNS),
                    *(f"robust_{k}" for k in ROBUST_COLUMNS),
                    *(f"{c}_{k}" for c in cas for k in CASUALTY_COLUMNS), "reason"])
        nom = table["nominal"]
        for i, u in enumerate(table["speed_kn"]):
            row = [_cell(u)] + [_cell(nom[k][i]) for k in CSV_COLUMNS[1:]]
            row += [_cell(None if rob is None else rob[k][i]) for k in ROBUST_COLUMNS]
            for c in cas:
                row += [_cell(table["casualties"][c][k][i]) for k in CASUALTY_COLUMNS]
            row.append(nom["reason"][i])
            w.writerow(row)


def history_name(speed_kn: float, casualty: str, edge: str) -> str:
    return f"{casualty}_{edge}_{speed_kn:05.2f}kn.csv"


def write_histories(raw: dict, folder: Path) -> list[Path]:
    """The edge runs that bound the SOE at each speed as CSV time histories (all states and
    inputs)."""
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
    """Read a table as a dict, with the firmware loader's checks (schema, version, keys)."""
    return read_table_json(path)
