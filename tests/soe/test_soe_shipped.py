"""The SOE shipped with the firmware (firmware_py/data/soe/suboff70.*) is the default SOE of the
current suboff70 vehicle file, in the layout the firmware loads."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from subeps.tools.soe.spec import load_spec, speed_grid
from subeps.tools.soe.table import SCHEMA_VERSION, load_table

SHIPPED = Path(__file__).resolve().parents[2] / "firmware_py" / "data" / "soe"
REBUILD = ("rebuild it: subeps soe --out runs/soe && "
           "cp runs/soe/suboff70.json runs/soe/suboff70.csv runs/soe/suboff70.png "
           "firmware_py/data/soe/")


@pytest.fixture(scope="module")
def table():
    return load_table(SHIPPED / "suboff70.json")


def test_shipped_table_is_of_the_current_vehicle_file_and_default_spec(table, vehicle):
    assert table["schema_version"] == SCHEMA_VERSION
    assert table["vehicle_sha256"] == table["vehicle"]["sha256"]
    assert table["vehicle"]["sha256"] == vehicle.sha256, (
        f"the shipped SOE was built for another suboff70.toml; {REBUILD}")
    # the spec as stored (JSON) is the default spec's values
    assert table["spec"] == json.loads(json.dumps(load_spec())), f"spec changed; {REBUILD}"


def test_shipped_table_layout(table):
    speeds = table["speed_kn"]
    assert speeds == speed_grid(table["spec"])
    n = len(speeds)
    for key in ("z_max_m", "z_min_m", "limiting_casualty", "limiting_shallow", "pitch_max_deg",
                "pitch_min_deg", "reason"):
        assert len(table[key]) == n, key
    assert table["limit_depth_m"] == 300.0 and table["peak_pitch_deg"] == 45.0
    names = set(table["casualties"])
    assert names == {"jam_dive", "flooding", "jam_rise"}
    for i in range(n):
        zmax, zmin = table["z_max_m"][i], table["z_min_m"][i]
        if zmax is None:
            assert zmin is None and table["reason"][i]
            continue
        assert table["spec"]["limits"]["floor_m"] <= zmin <= zmax <= table["limit_depth_m"]
        lim = table["limiting_casualty"][i]
        assert lim is None or lim in names
        # the combined deep boundary is no deeper than any casualty's
        for c in ("jam_dive", "flooding"):
            assert zmax <= table["casualties"][c]["z_max_m"][i]
        assert zmin >= table["casualties"]["jam_rise"]["z_min_m"][i]
    lim = table["speed_limits"]
    assert lim["min_kn"] <= lim["max_kn"] <= lim["vehicle_max_kn"]


def test_shipped_csv_and_plot_exist(table):
    csv_text = (SHIPPED / "suboff70.csv").read_text()
    assert f"sha256={table['vehicle']['sha256']}" in csv_text
    assert len([r for r in csv_text.splitlines() if r and not r.startswith("#")]) == \
        len(table["speed_kn"]) + 1
    assert (SHIPPED / "suboff70.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
