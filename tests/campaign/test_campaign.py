"""A small campaign end to end: totals from the verdicts, the report, the failure files, the same
campaign.json in process / on processes / on Dask / resumed, Ctrl-C keeps what was done."""

from __future__ import annotations

import json

import pytest
from campaign_records import SHORT, write_spec

from subeps.hil.loop import run
from subeps.hil.scenario import load_scenario
from subeps.tools.campaign import cli
from subeps.tools.campaign import run as campaign_run
from subeps.tools.campaign.report import clopper_pearson
from subeps.tools.campaign.verdict import FAILURE_CLASSES, judge

RUNS = 100          # the default suite's campaign: RUNS runs of SHORT["run__duration_s"] seconds
IDENTITY_RUNS = 8   # runs of the executor / resume identity tests
SEED = 11


@pytest.fixture(scope="module")
def small(tmp_path_factory, short_spec_path):
    out = tmp_path_factory.mktemp("campaign") / "small"
    doc, interrupted = cli.campaign("suboff70", RUNS, SEED, out, str(short_spec_path),
                                    progress=False, quiet=True)
    assert not interrupted
    return doc, out


def test_totals_are_the_counts_of_the_verdicts(small) -> None:
    doc, _ = small
    v = doc["verdicts"]
    t = doc["totals"]
    assert doc["complete"] and doc["done"] == RUNS == len(v) == t["runs"]
    assert [x["index"] for x in v] == list(range(RUNS))
    for cls in ("soe_exit", "false_alarm", "missed", "late", "misidentified", "failed_recovery",
                "loop_error"):
        assert t[cls]["count"] == sum(cls in x["failures"] for x in v), cls
    casualty = [x for x in v if x["detection"]]
    assert t["missed"]["n"] == sum(x["detection"]["must_detect"] for x in casualty)
    assert t["failed_recovery"]["n"] == sum(x["recovery"]["inside_soe_at_onset"]
                                            for x in casualty)
    orders = [o for x in v for o in x["restriction"]["orders"]]
    assert t["restriction"]["n"] == len(orders) > 0
    assert t["restriction"]["count"] == sum(not o["reached"] for o in orders)
    assert t["failing_runs"] == len(doc["failures"]) == sum(bool(x["failures"]) for x in v)
    assert t["counters"]["ticks"] == RUNS * SHORT["run__duration_s"] * 20
    assert 0.45 < len(casualty) / RUNS < 0.75               # the spec's 60 % share
    for x in v:
        assert set(x["failures"]) <= set(FAILURE_CLASSES)
    # the bounds: 0 in n bounds the rate by ≈ 3/n (one-sided 95 %)
    assert clopper_pearson(0, RUNS)["upper95"] == pytest.approx(1 - 0.05 ** (1 / RUNS))
    b = t["false_alarm"]
    assert b["ci95"][0] <= b["rate"] <= b["ci95"][1] and b["rate"] <= b["upper95"]


def test_report_files_and_plots(small) -> None:
    doc, out = small
    assert json.loads((out / "campaign.json").read_text()) == doc
    md = (out / "campaign.md").read_text()
    assert "SOE exit" in md and "failed recovery" in md and "| casualty |" in md
    assert (out / "campaign_soe.png").stat().st_size > 10_000
    assert (out / "campaign_hist.png").stat().st_size > 10_000
    run_facts = json.loads((out / "campaign_run.json").read_text())
    assert run_facts["us_per_tick"] > 0 and run_facts["ticks"] > 0
    files = sorted((out / "failures").glob("*.toml"))
    assert len(files) == len(doc["failures"])


def test_failure_files_replay_in_process_with_the_same_verdict(small, env, vspec) -> None:
    doc, out = small
    by_name = {x["name"]: x for x in doc["verdicts"]}
    for f in doc["failures"][:4]:
        sc = load_scenario(out / f["file"])
        assert f"run {f['index']} failed" in sc.description
        v = judge(run(sc), env, vspec)
        ref = by_name[sc.name]
        assert v["failures"] == ref["failures"]
        for key in ("exit", "false_alarm", "detection", "recovery", "restriction"):
            assert v[key] == ref[key], key


def _fresh(tmp_path, spec_path, name, **kw) -> bytes:
    out = tmp_path / name
    cli.campaign("suboff70", IDENTITY_RUNS, SEED, out, str(spec_path), progress=False,
                 plots=False, quiet=True, **kw)
    return (out / "campaign.json").read_bytes()


def test_processes_dask_and_resume_give_the_same_campaign_json(tmp_path, short_spec_path,
                                                               monkeypatch) -> None:
    ref = _fresh(tmp_path, short_spec_path, "inproc")
    assert _fresh(tmp_path, short_spec_path, "procs", workers=2) == ref
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        assert _fresh(tmp_path, short_spec_path, "dask", chunk=2,
                      scheduler=cluster.scheduler_address) == ref
    # Ctrl-C after 5 runs: the report of those 5, exit 130; --resume flies the rest
    real = campaign_run.run_one

    def interrupt_at_5(spec, vehicle, seed, index):
        if index == 5:
            raise KeyboardInterrupt
        return real(spec, vehicle, seed, index)

    monkeypatch.setattr(campaign_run, "run_one", interrupt_at_5)
    out = tmp_path / "resumed"
    args = ["campaign", "--runs", str(IDENTITY_RUNS), "--seed", str(SEED), "--spec",
            str(short_spec_path), "--out", str(out), "--no-progress", "--no-plots"]
    assert cli.main(args) == 130
    part = json.loads((out / "campaign.json").read_text())
    assert not part["complete"] and part["done"] == 5
    monkeypatch.setattr(campaign_run, "run_one", real)
    assert cli.main(args) == 2                     # a second start without --resume refuses
    assert cli.main([*args, "--resume"]) == 0
    assert (out / "campaign.json").read_bytes() == ref


def test_resume_refuses_another_seed_or_spec(tmp_path, short_spec_path) -> None:
    out = tmp_path / "c"
    base = ["campaign", "--runs", "1", "--spec", str(short_spec_path), "--out", str(out),
            "--no-progress", "--no-plots"]
    assert cli.main([*base, "--seed", "1"]) == 0
    assert cli.main([*base, "--seed", "2", "--resume"]) == 2
    other = write_spec(tmp_path / "other.toml", **{**SHORT, "orders__beyond_share": 0.1})
    assert cli.main(["campaign", "--runs", "1", "--spec", str(other), "--out", str(out),
                     "--seed", "1", "--resume", "--no-progress", "--no-plots"]) == 2
    assert cli.main(["campaign", "--runs", "1", "--out", str(tmp_path / "n"), "--resume"]) == 2


def test_bad_input_is_a_clear_error(tmp_path, capsys) -> None:
    assert cli.main(["campaign", "--out", str(tmp_path / "x")]) == 2
    bad = write_spec(tmp_path / "bad.toml", orders__inside_share=0.9)
    assert cli.main(["campaign", "--runs", "3", "--spec", str(bad), "--out",
                     str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "orders.inside_share" in err
    assert cli.main(["campaign", "--replay", str(tmp_path / "nope.toml")]) == 2


@pytest.mark.slow
def test_ten_thousand_run_campaign(tmp_path) -> None:
    """The full campaign: 10,000 runs of the default spec (300 s each) on two processes
    (about 3 h at ≈270 µs per tick; 30 min at the 50 µs budget)."""
    out = tmp_path / "c10k"
    doc, interrupted = cli.campaign("suboff70", 10_000, 1, out, workers=2, progress=False,
                                    quiet=True)
    t = doc["totals"]
    assert not interrupted and doc["complete"] and t["runs"] == 10_000
    assert t["soe_exit"]["count"] == sum("soe_exit" in v["failures"] for v in doc["verdicts"])
    assert t["loop_error"]["count"] == 0


def test_bench_campaign_prints_us_per_tick_and_runs_per_second(tmp_path, capsys) -> None:
    from subeps.tools.cli import main

    out = tmp_path / "bench.json"
    assert main(["bench", "campaign", "--runs", "2", "--duration", "10", "--repeats", "2",
                 "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["us_per_closed_loop_tick"]["repeats"] == 2
    assert 0 < r["verdict_us_per_tick"]["median"] < r["us_per_closed_loop_tick"]["median"]
    assert r["runs_per_s_of_300s_one_core"]["median"] > 0
    assert main(["bench", "campaign", "--runs", "1", "--duration", "10", "--repeats", "1",
                 "--out", str(tmp_path / "b2.json"), "--baseline", str(out)]) == 0
    assert "vs baseline" in capsys.readouterr().out
