"""A failure file replays with the same verdict in process, over MAVLink and over CAN (the SIL
processes in lockstep, judged from their logs by ``hil.loop.record_from_logs``)."""

from __future__ import annotations

import pytest

from subeps.hil.loop import record_from_logs, run
from subeps.hil.scenario import Fault, Order, Scenario, load_scenario, write_scenario
from subeps.hil.sil import run_sil
from subeps.tools.campaign import cli
from subeps.tools.campaign.verdict import judge

# A failing run as the campaign writes it: 30 s at 16 kn from 120 m, where the SOE allows about
# 56 m (an exit in normal mode whatever the firmware does: it starts outside), a depth order, a
# sensor bias and a stern-plane jam to rise.
FAILING = Scenario(name="run_replay", path="run_replay.toml", duration_s=30.0, eps=True,
                   link="inproc", seed=123, depth_m=120.0, speed_kn=16.0, heading_deg=30.0,
                   orders=(Order(5.0, depth_m=140.0),),
                   faults=(Fault(15.0, "stern_plane_jam", angle_deg=-20.0),
                           Fault(10.0, "sensor_bias", channel="pitch_rad", value=0.01,
                                 duration_s=20.0)))


def _same(a: dict, b: dict) -> None:
    """Same verdict: the classes and every boolean fact equal, numbers within the 6 significant
    digits of the SIL's CSV logs."""
    assert a["failures"] == b["failures"]
    d, e = a["detection"], b["detection"]
    for k in ("detected", "missed", "late", "misidentified", "must_detect", "response"):
        assert d[k] == e[k], k
    assert a["recovery"]["failed"] == b["recovery"]["failed"]
    assert a["recovery"]["peak_depth_m"] == pytest.approx(b["recovery"]["peak_depth_m"], abs=0.01)
    assert a["exit"]["soe_exit_s"] == b["exit"]["soe_exit_s"]
    assert a["exit"]["worst_soe_margin_m"] == pytest.approx(b["exit"]["worst_soe_margin_m"],
                                                            abs=0.01)
    assert a["restriction"]["restricted"] == b["restriction"]["restricted"]
    assert a["false_alarm"]["count"] == b["false_alarm"]["count"]


@pytest.fixture(scope="module")
def failure_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("failures") / "run_replay.toml"
    return write_scenario(FAILING, path)


@pytest.fixture(scope="module")
def reference(failure_file, env, vspec):
    v = judge(run(failure_file), env, vspec)
    assert "soe_exit" in v["failures"] and v["detection"]["detected"]
    return v


@pytest.mark.parametrize("link", ["inproc", "mavlink", "can"])
def test_replay_over_each_link_gives_the_same_verdict(failure_file, reference, env, vspec,
                                                      tmp_path, link) -> None:
    sc = load_scenario(failure_file.path).with_link(link)
    out = tmp_path / link
    run_sil(sc, out, make_plot=False)
    _same(judge(record_from_logs(out, sc), env, vspec), reference)


def test_campaign_replay_command_judges_a_file(failure_file, tmp_path, capsys) -> None:
    rc = cli.main(["campaign", "--replay", failure_file.path, "--link", "inproc", "--out",
                   str(tmp_path / "r")])
    assert rc == 1                                   # the run fails a verdict class
    assert '"missed"' in capsys.readouterr().out
    assert (tmp_path / "r" / "verdict.json").exists()
