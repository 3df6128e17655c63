"""The real processes through the impairment proxy (hil/netem.py) and kill -9 of either one.

Lockstep, suboff70 at 10 kn / 100 m holding its live state, the plant's lockstep reply timeout
50 ms (``--reply-timeout 0.05``, the firmware told the same). Every run goes through
``hil.sil.run_processes`` (``tools.reliability.run_impaired``: a ``NetemRoute`` for the proxy,
a ``watch`` hook for the kills), is bounded by a timeout, and every child process is killed in
its ``finally``. The full matrix (1/10/50 % per direction, delay, duplication, reordering,
0.5 s / 5 s / forever blackouts, real time) is ``python -m subeps.tools.reliability``; the slow
test below runs the blackouts.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from subeps.firmware_py.signals import Mode
from subeps.hil.netem import Impairment
from subeps.hil.sil import read_run
from subeps.tools.reliability import (
    RATE_HZ,
    RESTART,
    Event,
    command_jump_at_resume,
    firmware_rows,
    fw_summary,
    plant_rows,
    readable_logs,
    run_impaired,
    scenario_text,
    stale_episodes,
)

rows = pytest.mark.reliability


def rows_of(log: str) -> int:
    return int(log.split()[0])


@rows(area="Links", row="processes through the proxy, 10 % loss each way",
      expected="each lost frame, either way, is exactly one stale plant step (last command "
               "held); no firmware failsafe")
def test_ten_percent_loss_each_way_is_counted_and_held(tmp_path) -> None:
    r = run_impaired(scenario_text(15.0), tmp_path, up=Impairment(loss=0.1),
                     down=Impairment(loss=0.1), seed=11, timeout_s=60.0)
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    fs = fw_summary(tmp_path)
    up, down = r.netem["stats"]["up"], r.netem["stats"]["down"]
    assert r.plant_rc == 0 and r.firmware_rcs == [0] and not r.timed_out
    assert ps["steps"] == 300 and up["rx"] == 300
    assert up["lost"] > 10 and down["lost"] > 10
    # each lost frame, either way, is exactly one stale plant step
    assert ps["stale_steps"] == up["lost"] + down["lost"]
    assert fs["ticks"] == up["tx"] == down["rx"]
    eps = stale_episodes(plant_rows(tmp_path))
    assert all(e["held_before_zero"] for e in eps)                  # last command held
    assert all(math.isnan(e["planes_zero_after_s"]) for e in eps if e["steps"] <= 10)
    assert not [e for e in fs["events"] if "failsafe" in e]          # no firmware failsafe


@rows(area="Processes", row="kill -9 firmware at t≈5 s, restart on the same HIL port at t≈8 s",
      expected="plant holds 0.5 s, then planes zero; the restarted firmware resumes from the "
               "live state without a command jump; the killed one's records survive")
def test_kill_firmware_then_restart_resumes_without_a_jump(tmp_path) -> None:
    r = run_impaired(scenario_text(20.0), tmp_path, timeout_s=90.0,
                     events=[Event(5.0, "kill_firmware"), Event(8.0, "restart_firmware")])
    assert r.plant_rc == 0 and r.firmware_rcs == [-9, 0] and not r.timed_out
    assert [e.action for e in r.events] == ["kill_firmware", "restart_firmware"]
    pl = plant_rows(tmp_path)
    assert len(pl) == 400
    eps = stale_episodes(pl)
    gap = max(eps, key=lambda e: e["steps"])
    assert 4.9 < gap["t_s"] < 6.0 and gap["steps"] > 40
    assert gap["held_before_zero"]                                  # held 0.5 s ...
    assert abs(gap["planes_zero_after_s"] - (0.5 + 1 / RATE_HZ)) < 1e-6   # ... then zero
    j = command_jump_at_resume(pl, eps)
    assert j["stern_deg"] < 3.0 and j["sail_deg"] < 3.0             # no jump on resume
    logs = readable_logs(tmp_path)
    # killed at t≈5 s: the records keep all but at most the last simulated second (20 rows)
    assert 80 <= rows_of(logs["firmware_log.bin"]) <= 115, logs
    assert not (tmp_path / "firmware.csv").exists()                 # written only at a clean end
    assert fw_summary(tmp_path)["ticks"] >= 80                      # periodic summary survives
    assert "0 bad" in logs["firmware.tlog"]
    restarted = firmware_rows(tmp_path / RESTART)
    assert rows_of(logs[f"{RESTART}/firmware_log.bin"]) == len(restarted) > 150
    assert (tmp_path / RESTART / "firmware.csv").exists()
    assert restarted["t_s"][0] > 7.5 and restarted["t_s"][-1] == pytest.approx(19.95)
    assert abs(pl["z_m"] - 100.0).max() < 5.0


@rows(area="Processes", row="kill -9 plant at t≈5 s (lockstep)",
      expected="firmware commands the safe state (planes 0, slow ahead), exits rc 3 after its "
               "idle timeout + LOST_RUN_S; the records lose ≤ 1 s")
def test_kill_plant_firmware_commands_the_safe_state(tmp_path) -> None:
    """kill -9 of the plant at t≈5 s: after the lockstep idle timeout (max(2.5 × 50 ms, 1 s))
    the firmware ticks on its own clock with stale sensors, commands the safe state (planes 0,
    slow ahead), and exits rc 3 LOST_RUN_S = 5 s later; the logs keep all but ≤ 1 s."""
    from subeps.hil.firmware_process import LOST_RUN_S, lockstep_idle_s

    r = run_impaired(scenario_text(20.0), tmp_path, timeout_s=60.0,
                     events=[Event(5.0, "kill_plant")])
    assert r.plant_rc == -9
    assert r.firmware_rcs == [3] and not r.timed_out
    exit_s = lockstep_idle_s(0.05) + LOST_RUN_S
    assert exit_s - 0.5 < r.firmware_exit_after_plant_kill_s < exit_s + 3.0
    logs = readable_logs(tmp_path)
    assert 80 <= rows_of(logs["plant_truth.bin"]) <= 115, logs      # ≤ 1 s of rows lost
    assert not (tmp_path / "plant.csv").exists()
    assert "0 bad" in logs["firmware.tlog"]
    fs = fw_summary(tmp_path)
    assert fs["lost_ticks"] >= 40                                   # ticked on with no plant
    assert 95 + fs["lost_ticks"] <= fs["ticks"] <= 110 + fs["lost_ticks"]
    assert any("sensor_stale" in e.get("failsafe", []) for e in fs["events"]), fs["events"]
    fw = firmware_rows(tmp_path)
    assert len(fw) == fs["ticks"]
    last = slice(-10, None)
    assert (fw["mode"][last] == Mode.FAILSAFE).all()
    for k in ("stern_plane_cmd_rad", "sail_plane_cmd_rad", "rudder_cmd_rad"):
        assert (fw[k][last] == 0.0).all(), k                        # planes / rudder zero
    assert (fw["rpm_cmd"][last] > 0).all() and len(set(fw["rpm_cmd"][last])) == 1  # slow ahead


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["up", "down"])
@pytest.mark.parametrize("frames", [10, 100, math.inf])
def test_lockstep_blackout(tmp_path, direction, frames) -> None:
    """0.5 s / 5 s / forever from t = 3 s. Reply timeout 20 ms, so a 100-frame sensor outage
    is 2 s of wall time, over the firmware's 1 s idle timeout: it ticks on its own clock until
    frames return (the plant stepping on meanwhile)."""
    imp = {direction: Impairment(blackouts=((60, frames),))}
    r = run_impaired(scenario_text(12.0), tmp_path, timeout_s=90.0, reply_timeout_s=0.02,
                     **imp)
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    pl = plant_rows(tmp_path)
    n = int(min(frames, 240 - 60))
    stale = pl["stale"] != 0
    assert ps["steps"] == 240
    assert stale[60:60 + n].all() and not stale[60 + n:].any()
    assert stale[10:60].sum() == 0      # (the first ticks may miss 20 ms while JIT warms)
    eps = [e for e in stale_episodes(pl) if e["t_s"] > 1.0]
    assert eps[0]["t_s"] == pytest.approx(3.0) and eps[0]["held_before_zero"]
    if n > 10:
        assert eps[0]["planes_zero_after_s"] == pytest.approx(0.55)
    # the ground station stops the firmware when the plant reports its last step (rc 0);
    # without frames for good (up, forever) it has taken the plant as lost by then: own-clock
    # ticks with stale sensors, the safe state (exiting rc 3 by itself is the kill -9 test's)
    from subeps.hil.firmware_process import lockstep_idle_s

    assert r.firmware_rcs == [0]
    fs = fw_summary(tmp_path)
    lost = direction == "up" and n * 0.02 > lockstep_idle_s(0.02) + 0.5   # + the 0.5 s timeout
    assert (fs["lost_ticks"] > 0) == (direction == "up" and n * 0.02 > lockstep_idle_s(0.02))
    modes = [e["mode"] for e in fs["events"] if "mode" in e]
    assert ("FAILSAFE" in modes) == lost, modes
    if lost and frames < math.inf:
        assert modes[-1] == "NORMAL"             # frames are back: resumed


@rows(area="Regression", row="8 s actuator-link outage (lockstep, down) during a depth change",
      expected="no casualty detected (the failure: JAM_RECOVERY, a false crash stop + blow, "
               "at 9.65 s)")
def test_actuator_link_outage_is_not_a_jam(tmp_path) -> None:
    """8 s without actuator frames (t = 3…11 s), then the link returns; the failure guarded
    against: JAM_RECOVERY at t = 9.65 s, the boat blown ~5 m up after the link is back."""
    r = run_impaired(scenario_text(20.0, orders=[{"t_s": 1.0, "depth_m": 110.0}]), tmp_path,
                     down=Impairment(blackouts=((60, 160),)), timeout_s=60.0)
    assert r.plant_rc == 0 and r.firmware_rcs == [0]
    assert r.netem["stats"]["down"]["blackout"] == 160
    fs = fw_summary(tmp_path)
    modes = [e["mode"] for e in fs["events"] if "mode" in e]
    assert "RECOVERY" not in modes and fs["counters"]["casualty"] == "NONE", modes
    fw = firmware_rows(tmp_path)
    assert (fw["casualty"] == 0).all() and (fw["blow_fwd"] == 0).all()


def _scenario(tmp_path, text: str):
    from subeps.hil.scenario import load_scenario

    p = tmp_path / "scenario.toml"
    p.write_text(text)
    return load_scenario(p)


@rows(area="Links", row="lockstep, 20 % duplication up, through run_sil",
      expected="every seq ticked once, each duplicate skipped and counted, the proxy counters "
               "in summary.json")
def test_lockstep_duplicates_are_skipped_and_counted_through_run_sil(tmp_path) -> None:
    """subeps.hil.sil.run_sil with the plant routed through a NetemRoute (20 % duplication up):
    every seq is ticked once, each duplicate counted, the proxy counters in summary.json."""
    from subeps.hil.sil import NetemRoute, run_sil

    route = NetemRoute(up=Impairment(duplicate=0.2), seed=5, max_run_s=60.0)
    s = run_sil(_scenario(tmp_path, scenario_text(8.0)), tmp_path / "run", timeout_s=60.0,
                make_plot=False, plant_via=route, reply_timeout_s=0.05)
    up = s["proxy"]["stats"]["up"]
    fs = fw_summary(tmp_path / "run")
    assert up["duplicated"] > 10
    assert s["steps"] == s["ticks"] == 160                 # no extra ticks
    assert fs["duplicate_frames"] == up["duplicated"]
    assert s["firmware_loop_errors"] == 0 and not s["timed_out"]


@rows(area="Links", row="real time: no sensor frames for 5 s and 20 % reordering up",
      expected="the firmware keeps ticking, goes safe ≈ 0.5 s after the last frame, resumes "
               "when frames return, counts the reordered frames")
def test_realtime_sensor_outage_fails_safe_and_resumes(tmp_path) -> None:
    """Real time, no sensor frames for 5 s (t = 3…8 s) and 20 % reordering up: the firmware
    keeps ticking (no exit), goes safe ≈ 0.5 s after the last frame, resumes when frames return,
    and counts the reordered frames."""
    from subeps.hil.sil import NetemRoute, run_sil

    route = NetemRoute(up=Impairment(blackouts=((60, 100),), reorder=0.2, hold_max_s=0.12),
                       seed=7, max_run_s=60.0)
    s = run_sil(_scenario(tmp_path, scenario_text(12.0, lockstep=False)), tmp_path / "run",
                timeout_s=60.0, make_plot=False, plant_via=route)
    fs = fw_summary(tmp_path / "run")
    assert s["proxy"]["stats"]["up"]["blackout"] == 100
    assert s["firmware_rc"] == 0
    fails = [(e["t_s"], e["failsafe"]) for e in s["failsafes"]]
    stale = [t for t, names in fails if "sensor_stale" in names]
    assert stale and 3.2 < stale[0] < 4.0, fails
    assert fails[-1][1] == [] and fails[-1][0] > 7.9, fails   # cleared once frames are back
    assert fs["reordered_frames"] > 0
    _, log = read_run(tmp_path / "run")
    assert np.all(np.diff(log["t_s"]) > 0)                    # own clock: never backwards
