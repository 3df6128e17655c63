"""The SOE shipped with the firmware (firmware_py/data/soe/suboff70.*) is the default SOE of the
current suboff70 vehicle file, robust over 200 samples, in the layout the firmware loads."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from subeps.firmware_py.soe_table import load_soe_table
from subeps.tools.soe.spec import load_spec, spec_sha256, speed_grid
from subeps.tools.soe.table import SCHEMA_VERSION, load_table

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "firmware_py" / "data" / "soe"
REBUILD = ("rebuild it with the README's command: subeps soe --samples 200 --out runs/soe && "
           "cp runs/soe/suboff70.json runs/soe/suboff70.csv runs/soe/suboff70.png "
           "firmware_py/data/soe/")


@pytest.fixture(scope="module")
def table():
    return load_table(SHIPPED / "suboff70.json")


def test_shipped_table_is_of_the_current_vehicle_file_and_default_spec(table, vehicle):
    assert table["schema_version"] == SCHEMA_VERSION
    prov = table["provenance"]
    assert prov["vehicle_sha256"] == table["vehicle"]["sha256"] == vehicle.sha256, (
        f"the shipped SOE was built for another suboff70.toml; {REBUILD}")
    spec = load_spec()
    # the spec as stored (JSON) is the default spec's values
    assert table["spec"] == json.loads(json.dumps(spec)), f"spec changed; {REBUILD}"
    assert prov["spec_sha256"] == spec_sha256(spec), f"spec changed; {REBUILD}"
    assert prov["samples"] >= 200 and prov["seed"] == spec["robust"]["seed"], REBUILD


def test_the_readme_command_is_the_one_that_builds_it():
    readme = (ROOT / "README.md").read_text()
    assert re.search(r"subeps soe --samples 200 --out runs/soe && cp "
                     r"runs/soe/suboff70\.\{json,csv,png\} firmware_py/data/soe/", readme)


def test_shipped_table_layout(table):
    speeds = table["speed_kn"]
    assert speeds == speed_grid(table["spec"])
    n = len(speeds)
    nom, rob = table["nominal"], table["robust"]
    assert table["boundary"] == "robust" and rob["confidence_met"]
    assert rob["samples"] >= 200 and rob["confidence_achieved"] >= rob["confidence"]
    for t in (nom, rob):
        for key in ("z_max_m", "z_min_m", "limiting_casualty", "limiting_shallow"):
            assert len(t[key]) == n, key
    assert table["limit_depth_m"] == 300.0 and table["peak_pitch_deg"] == 45.0
    names = set(table["casualties"])
    assert names == {"jam_dive", "jam_rise", "sail_jam_dive", "sail_jam_rise", "rudder_jam",
                     "flooding_fwd", "flooding_mid", "flooding_aft"}
    for i in range(n):
        zmax, zmin = nom["z_max_m"][i], nom["z_min_m"][i]
        if zmax is None:
            assert zmin is None and nom["reason"][i] and rob["z_max_m"][i] is None
            continue
        assert table["spec"]["limits"]["floor_m"] <= zmin <= zmax <= table["limit_depth_m"]
        lim = nom["limiting_casualty"][i]
        assert lim is None or lim in names
        for c, d in table["casualties"].items():       # no deeper than any casualty's edge
            if not d["z_max_open"][i]:
                assert zmax <= d["z_max_m"][i], c
        if rob["z_max_m"][i] is not None:               # robust inside nominal
            assert zmin <= rob["z_min_m"][i] <= rob["z_max_m"][i] <= zmax
            assert rob["limiting_casualty"][i] in names
    lim = table["speed_limits"]
    assert lim["min_kn"] <= lim["max_kn"] <= lim["vehicle_max_kn"]


def test_the_firmware_loads_it_robust_by_default(table):
    t = load_soe_table("suboff70")
    assert t.boundary == "robust" and t.provenance.samples == table["provenance"]["samples"]
    assert [None if z != z else z for z in t.z_max_m] == table["robust"]["z_max_m"]
    n = load_soe_table("suboff70", boundary="nominal")
    assert [None if z != z else z for z in n.z_max_m] == table["nominal"]["z_max_m"]


def test_shipped_csv_and_plot_exist(table):
    csv_text = (SHIPPED / "suboff70.csv").read_text()
    assert f"sha256={table['vehicle']['sha256']}" in csv_text
    assert f"samples={table['provenance']['samples']}" in csv_text
    assert len([r for r in csv_text.splitlines() if r and not r.startswith("#")]) == \
        len(table["speed_kn"]) + 1
    assert (SHIPPED / "suboff70.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
