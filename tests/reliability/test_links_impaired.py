"""The real processes through the impairment proxy (hil/netem.py) and kill -9 of either one.

Lockstep, suboff70 at 10 kn / 100 m holding its live state, the plant's lockstep reply timeout
50 ms (``python -m subeps.hil.plant_process --reply-timeout 0.05``, the firmware told the same).
Every run is bounded (timeout) and every child process is killed in ``run_impaired``'s ``finally``.
The full matrix (1/10/50 % per direction, delay, duplication, reordering, 0.5 s / 5 s /
forever blackouts, real time) is
``python -m subeps.tools.reliability``; the slow test below runs the blackouts.
"""

from __future__ import annotations

import json
import math

import pytest

from subeps.hil.netem import Impairment
from subeps.tools.reliability import (
    RATE_HZ,
    Event,
    command_jump_at_resume,
    fw_summary,
    plant_rows,
    readable_logs,
    run_impaired,
    scenario_text,
    stale_episodes,
)


def test_ten_percent_loss_each_way_is_counted_and_held(tmp_path) -> None:
    r = run_impaired(scenario_text(15.0), tmp_path, up=Impairment(loss=0.1),
                     down=Impairment(loss=0.1), seed=11, timeout_s=60.0)
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    fs = fw_summary(tmp_path / "fw")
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


def test_kill_firmware_then_restart_resumes_without_a_jump(tmp_path) -> None:
    r = run_impaired(scenario_text(20.0), tmp_path, timeout_s=90.0,
                     events=[Event(5.0, "kill_firmware"), Event(8.0, "restart_firmware")])
    assert r.plant_rc == 0 and r.firmware_rcs[0] == -9 and r.firmware_rcs[1] == 0
    pl = plant_rows(tmp_path)
    eps = stale_episodes(pl)
    gap = max(eps, key=lambda e: e["steps"])
    assert 4.9 < gap["t_s"] < 6.0 and gap["steps"] > 40
    assert gap["held_before_zero"]                                  # held 0.5 s ...
    assert abs(gap["planes_zero_after_s"] - (0.5 + 1 / RATE_HZ)) < 1e-6   # ... then zero
    j = command_jump_at_resume(pl, eps)
    assert j["stern_deg"] < 3.0 and j["sail_deg"] < 3.0             # no jump on resume
    logs = readable_logs(tmp_path)
    # killed at t≈5 s: the live CSV has all but at most the last simulated second (20 rows)
    assert 80 <= int(logs["fw/firmware.csv"].split()[0]) <= 115, logs
    assert fw_summary(tmp_path / "fw")["ticks"] >= 80              # periodic summary survives
    assert "0 bad" in logs["fw/firmware.tlog"]
    assert logs["fw2/firmware.csv"].endswith("rows")
    assert abs(pl["depth_m"] - 100.0).max() < 5.0


def test_kill_plant_firmware_commands_the_safe_state(tmp_path) -> None:
    """kill -9 of the plant at t≈5 s: after the lockstep idle timeout (max(2.5 × 50 ms, 1 s))
    the firmware ticks on its own clock with stale sensors, commands the safe state (planes 0,
    slow ahead), and exits rc 3 LOST_RUN_S = 5 s later; the logs keep all but ≤ 1 s."""
    from subeps.firmware_py.io import MODE_FAILSAFE
    from subeps.hil.firmware_process import LOST_RUN_S, lockstep_idle_s
    from subeps.hil.sil import read_csv

    r = run_impaired(scenario_text(20.0), tmp_path, timeout_s=60.0,
                     events=[Event(5.0, "kill_plant")])
    assert r.plant_rc == -9
    assert r.firmware_rcs == [3]
    exit_s = lockstep_idle_s(0.05) + LOST_RUN_S
    assert exit_s - 0.5 < r.firmware_exit_after_plant_kill_s < exit_s + 3.0
    logs = readable_logs(tmp_path)
    assert 80 <= int(logs["plant.csv"].split()[0]) <= 115, logs     # ≤ 1 s of rows lost
    assert "0 bad" in logs["fw/firmware.tlog"]
    fs = fw_summary(tmp_path / "fw")
    assert fs["lost_ticks"] >= 40                                   # ticked on with no plant
    assert 95 + fs["lost_ticks"] <= fs["ticks"] <= 110 + fs["lost_ticks"]
    assert any("SENSOR_STALE" in ",".join(e.get("failsafe", [])).upper()
               for e in fs["events"]), fs["events"]
    fw = read_csv(tmp_path / "fw" / "firmware.csv")
    last = slice(-10, None)
    assert (fw["mode"][last] == MODE_FAILSAFE).all()
    for k in ("stern_plane_cmd_rad", "sail_plane_cmd_rad", "rudder_cmd_rad"):
        assert (fw[k][last] == 0.0).all(), k                        # planes / rudder zero
    assert (fw["rpm_cmd"][last] > 0).all() and len(set(fw["rpm_cmd"][last])) == 1  # slow ahead


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["up", "down"])
@pytest.mark.parametrize("frames", [10, 100, math.inf])
def test_lockstep_blackout(tmp_path, direction, frames) -> None:
    """0.5 s / 5 s / forever from t = 3 s. Reply timeout 20 ms, so a 100-frame sensor outage
    is 2 s of wall time, under the firmware's 5 s IDLE_TIMEOUT_S."""
    imp = {direction: Impairment(blackouts=((60, frames),))}
    r = run_impaired(scenario_text(12.0), tmp_path, timeout_s=90.0, reply_timeout_s=0.02,
                     **imp)
    ps = json.loads((tmp_path / "plant_stats.json").read_text())
    pl = plant_rows(tmp_path)
    n = int(min(frames, 240 - 60))
    assert ps["steps"] == 240
    assert pl["stale"][60:60 + n].all() and not pl["stale"][60 + n:].any()
    assert pl["stale"][10:60].sum() == 0    # (the first ticks may miss 20 ms while JIT warms)
    eps = [e for e in stale_episodes(pl) if e["t_s"] > 1.0]
    assert eps[0]["t_s"] == pytest.approx(3.0) and eps[0]["held_before_zero"]
    if n > 10:
        assert eps[0]["planes_zero_after_s"] == pytest.approx(0.55)
    if direction == "up" and frames == math.inf:
        assert r.firmware_rcs == [3]             # never gets its last frame: safe, then exits
    else:
        assert r.firmware_rcs == [0]


def test_actuator_link_outage_is_not_a_jam(tmp_path) -> None:
    """8 s without actuator frames (t = 3…11 s), then the link returns: measured today
    JAM_RECOVERY at t = 9.65 s and the boat blown ~5 m up after the link is back."""
    orders = [{"t_s": 1.0, "depth_m": 110.0}]
    r = run_impaired(scenario_text(20.0, orders=orders), tmp_path, orders=orders,
                     down=Impairment(blackouts=((60, 160),)), timeout_s=60.0)
    assert r.plant_rc == 0
    modes = [e["mode"] for e in fw_summary(tmp_path / "fw")["events"] if "mode" in e]
    assert "JAM_RECOVERY" not in modes, modes


def _scenario(tmp_path, text: str):
    from subeps.hil.scenario import load_scenario

    p = tmp_path / "scenario.toml"
    p.write_text(text)
    return load_scenario(p)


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
