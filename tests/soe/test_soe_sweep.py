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
    """Two speeds, coarse grids, shorter runs: every casualty, nominal and two robust samples,
    in a few seconds."""
    return coarse(default_spec, speeds=(6.0, 18.0, 12.0), search__coarse_step_m=70.0,
                  search__points_per_round=2, jam_rise__duration_s=60.0,
                  sail_jam_dive__duration_s=60.0, sail_jam_rise__duration_s=60.0,
                  flooding__duration_s=200.0)


def test_local_processes_and_dask_give_identical_tables(vehicle, default_spec):
    spec = _tiny(default_spec)

    def table(ex):
        return table_json(build_table(spec, vehicle, sweep(spec, vehicle, ex, progress=False,
                                                           samples=2)))

    local = table(None)
    explicit = table(InProcessExecutor())
    with executor_for(workers=2) as ex:
        procs = table(ex)
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        with executor_for(scheduler=cluster.scheduler_address) as ex:
            dask = table(ex)
    assert local == explicit
    assert procs == local
    assert dask == local
    t = json.loads(local)
    assert t["n_runs"] > 50 and any(z is not None for z in t["z_max_m"])
    assert t["robust"]["samples"] == 2 and t["provenance"]["samples"] == 2


@pytest.fixture(scope="module")
def built(tmp_path_factory, default_spec):
    """The command run on a coarse three-speed spec, with plots."""
    tmp = tmp_path_factory.mktemp("soe")
    spec = _tiny(default_spec)
    spec["speeds"].update(min_kn=4.0, max_kn=20.0, step_kn=8.0)
    spec_file = tmp / "spec.toml"
    spec_file.write_bytes(tomli_w.dumps(_no_none(spec)).encode())
    out = tmp / "out"
    code = cli.main(["soe", "--spec", str(spec_file), "--out", str(out), "--no-progress",
                     "--samples", "2"])
    return code, out, spec


def _no_none(d):
    if isinstance(d, dict):
        return {k: _no_none(v) for k, v in d.items() if v is not None}
    if isinstance(d, list):
        return [_no_none(v) for v in d]
    return d


def test_command_writes_table_csv_histories_and_plots(built, vehicle):
    code, out, spec = built
    assert code == 0
    table = load_table(out / "suboff70.json")
    assert table["schema_version"] == SCHEMA_VERSION == 2
    assert table["vehicle"] == {"name": "suboff70", "sha256": vehicle.sha256,
                                "file": "suboff70.toml"}
    assert table["spec"]["speeds"] == spec["speeds"]
    n = len(table["speed_kn"])
    assert table["speed_kn"] == [4.0, 12.0, 20.0]
    nom, rob = table["nominal"], table["robust"]
    assert table["boundary"] == "robust" and table["z_max_m"] == rob["z_max_m"]
    for t in (nom, rob):
        for key in ("z_max_m", "z_min_m", "limiting_casualty", "limiting_shallow"):
            assert len(t[key]) == n, key
    assert len(table["casualties"]) == 8
    for c in table["casualties"].values():
        assert len(c["z_max_m"]) == len(c["z_min_m"]) == n and c["title"]
    for i in range(n):
        if nom["z_max_m"][i] is not None:
            assert nom["z_min_m"][i] <= nom["z_max_m"][i] <= table["limit_depth_m"]
            lim = nom["limiting_casualty"][i]
            assert lim is None or table["casualties"][lim]["z_max_m"][i] == nom["z_max_m"][i]
            if rob["z_max_m"][i] is not None:                 # inside the nominal
                assert nom["z_min_m"][i] <= rob["z_min_m"][i] <= rob["z_max_m"][i]
                assert rob["z_max_m"][i] <= nom["z_max_m"][i]
        else:
            assert nom["reason"][i] and rob["z_max_m"][i] is None
    prov = table["provenance"]
    assert (prov["vehicle_sha256"], prov["samples"], prov["seed"]) == (vehicle.sha256, 2, 13)
    rows = [r for r in csv.reader(open(out / "suboff70.csv")) if not r[0].startswith("#")]
    assert rows[0][:3] == ["speed_kn", "nominal_z_max_m", "nominal_z_min_m"]
    assert "robust_z_max_m" in rows[0] and len(rows) == n + 1
    header = open(out / "suboff70.csv").readline()
    assert "schema_version=2" in header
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
    bad.write_text("spec_version = 2\nname = 'x'\ndescription = 'x'\nwhatever = 1\n")
    assert cli.main(["--spec", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'whatever'" in err and str(bad) in err
