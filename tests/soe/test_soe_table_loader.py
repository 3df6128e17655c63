"""The one SOE-table loader (firmware_py/soe_table.py): robust by default, nominal on request,
old versions and malformed files refused naming the file and the key, no sim/tools imports."""

from __future__ import annotations

import ast
import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from subeps.firmware_py import soe_table
from subeps.firmware_py.soe_table import SoeTableError, load_soe_table


def _table() -> dict:
    n = 3
    bound = lambda zmax, zmin, lim: {  # noqa: E731
        "z_max_m": zmax, "z_min_m": zmin, "limiting_casualty": lim,
        "limiting_shallow": ["floor"] * n, "speed_limits": {"min_kn": 2.0, "max_kn": 12.0}}
    return {
        "schema": "subeps.soe", "schema_version": 2,
        "provenance": {"vehicle_name": "suboff70", "vehicle_file": "suboff70.toml",
                       "vehicle_sha256": "ab" * 32, "spec_name": "default",
                       "spec_sha256": "cd" * 32, "samples": 200, "seed": 13, "share": 0.95,
                       "confidence": 0.9, "schema_version": 2},
        "speed_kn": [4.0, 8.0, 12.0], "limit_depth_m": 300.0,
        "pitch_max_deg": [20.0] * n, "pitch_min_deg": [-20.0] * n,
        "nominal": bound([200.0, 230.0, None], [18.0, 18.0, None],
                         ["flooding_fwd", "flooding_fwd", "jam_rise"]),
        "robust": bound([170.0, 200.0, None], [20.0, 18.0, None],
                        ["flooding_fwd", "flooding_aft", None]),
        "casualties": {"flooding_fwd": {"title": "flooding fwd", "z_max_m": [200.0, 230.0, 260],
                                        "z_min_m": [18.0, 18.0, 18.0]},
                       "flooding_aft": {"title": "flooding aft", "z_max_m": [230.0, 240.0, 290],
                                        "z_min_m": [18.0, 18.0, 18.0]},
                       "jam_rise": {"title": "jam", "z_max_m": [300.0, 300.0, None],
                                    "z_min_m": [18.0, 18.0, None]}},
    }


def _write(tmp_path, t: dict) -> Path:
    p = tmp_path / "t.json"
    p.write_text(json.dumps(t))
    return p


def test_robust_by_default_nominal_on_request(tmp_path):
    p = _write(tmp_path, _table())
    t = load_soe_table(path=p)
    assert t.boundary == "robust" and t.available == ("robust", "nominal")
    assert t.speed_kn == (4.0, 8.0, 12.0) and t.z_max_m[:2] == (170.0, 200.0)
    assert math.isnan(t.z_max_m[2]) and math.isnan(t.z_min_m[2]) and t.safe == (True, True, False)
    assert t.limiting_casualty == ("flooding_fwd", "flooding_aft", None)
    assert t.casualties["flooding_aft"].z_max_m[0] == 230.0
    assert t.provenance.samples == 200 and t.provenance.seed == 13
    assert "robust 0.95 share" in t.provenance.summary()
    n = load_soe_table(path=p, boundary="nominal")
    assert n.z_max_m[:2] == (200.0, 230.0) and n.limiting_casualty[2] == "jam_rise"
    with pytest.raises(dataclass_frozen_error()):
        t.boundary = "nominal"


def dataclass_frozen_error():
    import dataclasses
    return dataclasses.FrozenInstanceError


def test_old_and_malformed_tables_are_refused_naming_file_and_key(tmp_path):
    # the layout of a schema-1 table (one boundary, three casualties, no provenance)
    old = {"schema": "subeps.soe", "schema_version": 1, "vehicle_sha256": "ab" * 32,
           "speed_kn": [2.0, 3.0], "z_max_m": [276.0, 282.4], "z_min_m": [18.0, 18.0],
           "limiting_casualty": ["flooding", "flooding"], "casualties": {}}
    p = tmp_path / "old.json"
    p.write_text(json.dumps(old))
    with pytest.raises(SoeTableError, match=r"old\.json: key 'schema_version': 1 is not "
                                            r"supported.*rebuild the table with `subeps soe`"):
        load_soe_table(path=p)
    cases = [
        (lambda t: t.pop("robust"), r"key 'robust': this table has no robust boundary"),
        (lambda t: t["robust"]["z_max_m"].pop(), r"key 'robust\.z_max_m': expected a list of 3"),
        (lambda t: t["robust"]["z_min_m"].__setitem__(0, 250.0),
         r"key 'robust\.z_min_m\[0\]': shallow boundary 250\.0 m not within"),
        (lambda t: t["robust"]["z_max_m"].__setitem__(1, "deep"),
         r"key 'robust\.z_max_m\[1\]': expected a finite number"),
        (lambda t: t["provenance"].pop("spec_sha256"), r"key 'provenance': incomplete"),
        (lambda t: t.__setitem__("speed_kn", [4.0, 4.0, 12.0]), r"key 'speed_kn'.*increase"),
        (lambda t: t["robust"]["limiting_casualty"].__setitem__(0, "kraken"),
         r"limiting_casualty'.*kraken"),
        (lambda t: t.__setitem__("schema", "other"), r"key 'schema'"),
    ]
    for change, message in cases:
        t = copy.deepcopy(_table())
        change(t)
        with pytest.raises(SoeTableError, match=message):
            load_soe_table(path=_write(tmp_path, t))
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(SoeTableError, match=r"bad\.json: not a JSON SOE table"):
        load_soe_table(path=tmp_path / "bad.json")
    with pytest.raises(SoeTableError, match=r"nowhere\.json: no such SOE table"):
        load_soe_table(path=tmp_path / "nowhere.json")
    with pytest.raises(SoeTableError, match=r"boundary must be one of"):
        load_soe_table(path=_write(tmp_path, _table()), boundary="optimistic")


def test_the_loader_is_pure_data():
    """No import of sim, tools or hil: the firmware never imports them."""
    src = Path(soe_table.__file__).read_text()
    names = [a.name for n in ast.walk(ast.parse(src)) if isinstance(n, ast.Import)
             for a in n.names]
    names += [n.module or "" for n in ast.walk(ast.parse(src)) if isinstance(n, ast.ImportFrom)]
    # standard library only (hashlib: the table id is the file's sha256)
    assert set(names) <= {"__future__", "json", "math", "dataclasses", "pathlib", "hashlib"}, names
    code = ("import sys, subeps.firmware_py.soe_table as t; t.load_soe_table(); "
            "print(any(m.startswith(('subeps.sim', 'subeps.tools', 'subeps.hil')) "
            "for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


def test_the_other_readers_go_through_it(tmp_path):
    """The EPS's reader (eps_data.load_soe_table) keeps its dict shape (no safe depth: z_max −1,
    z_min 0); the SIL's soe_boundary and the tools' load_table read through the same checks."""
    from subeps.firmware_py.eps_data import load_soe_table as eps_load
    from subeps.hil.sil import soe_boundary
    from subeps.tools.soe.table import load_table

    p = _write(tmp_path, _table())
    d = eps_load(path=p)
    assert d["speed_kn"] == [4.0, 8.0, 12.0] and d["z_max_m"] == [170.0, 200.0, -1.0]
    assert d["z_min_m"] == [20.0, 18.0, 0.0]
    assert d["provenance"].vehicle_sha256 == "ab" * 32
    assert eps_load(path=p, boundary="nominal")["z_max_m"] == [200.0, 230.0, -1.0]
    assert d["provenance"].spec_name == "default"
    spd, zmax, zmin, note = soe_boundary("suboff70")
    assert note.startswith("SOE suboff70.json (robust") and len(spd) == len(zmax) == len(zmin)
    bad = _table()
    bad["schema_version"] = 1
    with pytest.raises(SoeTableError, match="schema_version"):
        load_table(_write(tmp_path, bad))
