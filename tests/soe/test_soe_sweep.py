"""The sweep, the table and the command: same tables on every executor, files a firmware loads."""

from __future__ import annotations

import argparse
import csv
import json

import pytest
import tomli_w
from soe_specs import coarse

from subeps.tools.soe import cli
from subeps.tools.soe.sweep import InProcessExecutor, executor_for, sweep
from subeps.tools.soe.table import SCHEMA_VERSION, build_table, load_table, table_json


def _tiny(default_spec):
    """Two speeds, coarse grids: a full three-casualty sweep in about a second."""
    return coarse(default_spec, speeds=(6.0, 18.0, 12.0), search__coarse_step_m=70.0,
                  search__points_per_round=2, jam_rise__coarse_step_m=30.0)


def test_local_processes_and_dask_give_identical_tables(vehicle, default_spec):
    spec = _tiny(default_spec)
    local = table_json(build_table(spec, vehicle, sweep(spec, vehicle, progress=False)))
    explicit = table_json(build_table(spec, vehicle, sweep(spec, vehicle, InProcessExecutor(),
                                                           progress=False)))
    with executor_for(workers=2) as ex:
        procs = table_json(build_table(spec, vehicle, sweep(spec, vehicle, ex, progress=False)))
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        with executor_for(scheduler=cluster.scheduler_address) as ex:
            dask = table_json(build_table(spec, vehicle, sweep(spec, vehicle, ex,
                                                               progress=False)))
    assert local == explicit
    assert procs == local
    assert dask == local
    t = json.loads(local)
    assert t["n_runs"] > 50 and any(z is not None for z in t["z_max_m"])


@pytest.fixture(scope="module")
def built(tmp_path_factory, default_spec):
    """The command run on a coarse three-speed spec, with plots."""
    tmp = tmp_path_factory.mktemp("soe")
    spec = coarse(default_spec, speeds=(4.0, 20.0, 8.0))
    spec_file = tmp / "spec.toml"
    raw = {k: v for k, v in spec.items()}
    raw["criteria"] = {k: v for k, v in spec["criteria"].items() if v is not None}
    raw["limits"] = {k: v for k, v in spec["limits"].items() if v is not None}
    for c in ("jam_dive", "jam_rise", "flooding"):
        raw[c] = {k: v for k, v in spec[c].items() if v is not None}
    spec_file.write_bytes(tomli_w.dumps(raw).encode())
    out = tmp / "out"
    code = cli.main(["soe", "--spec", str(spec_file), "--out", str(out), "--no-progress"])
    return code, out, spec


def test_command_writes_table_csv_histories_and_plots(built, vehicle):
    code, out, spec = built
    assert code == 0
    table = load_table(out / "suboff70.json")
    assert table["schema_version"] == SCHEMA_VERSION
    assert table["vehicle"] == {"name": "suboff70", "sha256": vehicle.sha256,
                                "file": "suboff70.toml"}
    assert table["spec"]["speeds"] == spec["speeds"]
    n = len(table["speed_kn"])
    assert table["speed_kn"] == [4.0, 12.0, 20.0]
    for key in ("z_max_m", "z_min_m", "limiting_casualty", "limiting_shallow",
                "pitch_max_deg", "pitch_min_deg", "reason"):
        assert len(table[key]) == n, key
    for name, c in table["casualties"].items():
        assert name in ("jam_dive", "flooding", "jam_rise")
        assert len(c["z_max_m"]) == len(c["z_min_m"]) == n
    for i in range(n):
        if table["z_max_m"][i] is not None:
            assert table["z_min_m"][i] <= table["z_max_m"][i] <= table["limit_depth_m"]
            lim = table["limiting_casualty"][i]
            assert lim is None or table["casualties"][lim]["z_max_m"][i] == table["z_max_m"][i]
        else:
            assert table["reason"][i]
    rows = [r for r in csv.reader(open(out / "suboff70.csv")) if not r[0].startswith("#")]
    assert rows[0][:3] == ["speed_kn", "z_max_m", "z_min_m"] and len(rows) == n + 1
    header = open(out / "suboff70.csv").readline()
    assert "schema_version=1" in header
    assert vehicle.sha256 in open(out / "suboff70.csv").read(2000)
    hist = sorted((out / "histories").glob("*.csv"))
    assert hist and all(h.stat().st_size > 1000 for h in hist)
    for png in ("suboff70.png", "suboff70_histories.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = json.loads((out / "soe_run.json").read_text())
    assert run["wall_s"] > 0 and run["n_speeds"] == n


def test_register_adds_the_soe_subcommand():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    cli.register(sub)
    args = parser.parse_args(["soe", "--vehicle", "suboff70", "--workers", "2", "--no-plots",
                              "--out", "x"])
    assert args.func is cli.run and args.workers == 2 and args.no_plots and args.spec is None
    with pytest.raises(SystemExit):
        parser.parse_args(["soe", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"])


def test_bad_spec_exits_2_with_the_message(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("spec_version = 1\nname = 'x'\ndescription = 'x'\nwhatever = 1\n")
    assert cli.main(["--spec", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'whatever'" in err and str(bad) in err
