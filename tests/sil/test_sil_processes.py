"""SIL with real separate processes on 127.0.0.1: MAVLink and CAN lockstep runs, determinism,
the jam crash stop, link loss, and the logs (readable by pymavlink / cantools)."""

from __future__ import annotations

import json

from subeps.hil.scenario import load_scenario
from subeps.hil.sil import DETERMINISTIC_KEYS, run_sil

ORDER_M = 110.0
STEPS = 80 * 20
RUN = {"make_plot": False, "timeout_s": 30.0}  # bounded wall time per run


def check_physics(s: dict) -> None:
    assert s["steps"] == STEPS and s["ticks"] == STEPS
    assert s["dropped_frames"] == 0 and s["rejected_frames"] == 0
    assert s["orders_received"] == 1 and s["order_timeouts"] == 0
    assert abs(s["final_depth_m"] - ORDER_M) < 3.0, s["final_depth_m"]
    assert s["max_depth_m"] < ORDER_M + 3.0 and s["min_depth_m"] > 99.0
    assert s["max_abs_pitch_deg"] < 10.0
    assert 11.5 < s["max_speed_kn"] < 12.5
    assert s["modes"] == [] and s["firmware_loop_errors"] == 0 and not s["plant_error"]
    assert not s["timed_out"] and s["min_soe_margin_m"] > 0 and s["soe_exits"] == []


def test_mavlink_lockstep_sil(short_scenario, tmp_path) -> None:
    from pymavlink import mavutil

    from subeps.hil.links.tlog import register_dialect

    s = run_sil(load_scenario(short_scenario("mavlink")), tmp_path / "run", **RUN)
    check_physics(s)
    assert s["link"] == "mavlink" and s["lockstep"] and s["gcs_heartbeats"] >= 70
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["ticks"] == STEPS
    mavutil.set_dialect(register_dialect())
    conn = mavutil.mavlink_connection(str(tmp_path / "run" / "firmware.tlog"),
                                      dialect="subeps_dialect")
    counts: dict[str, int] = {}
    sub_hb = 0
    while (m := conn.recv_match()) is not None:
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        if m.get_type() == "HEARTBEAT" and m.type == 12:
            sub_hb += 1
    conn.close()
    assert counts.get("BAD_DATA", 0) == 0
    assert counts["HIL_ACTUATOR_CONTROLS"] == STEPS and counts["SUBEPS_HIL_PLANT"] == STEPS
    assert counts["COMMAND_LONG"] == 1 and counts["COMMAND_ACK"] == 1
    assert sub_hb == STEPS // 20
    assert counts["SUBEPS_BALLAST_STATUS"] == STEPS // 20          # 1 Hz
    assert s["ballast_status_msgs"] == STEPS // 20 and s["min_hp_air_bar"] == 250.0
    from subeps.tools.decode import decode

    files = {f.name: f for f in decode(tmp_path / "run" / "firmware.tlog", tmp_path / "dec")}
    assert "tlog.png" in files and "VFR_HUD.csv" in files
    assert len(files["HIL_ACTUATOR_CONTROLS.csv"].read_text().splitlines()) == STEPS + 1


def test_realtime_mode_paces_with_the_wall_clock(short_scenario, tmp_path) -> None:
    p = short_scenario("mavlink", duration=4.0, extra="")
    p.write_text(p.read_text().replace('seed = 7', 'seed = 7\nlockstep = false'))
    s = run_sil(load_scenario(p), tmp_path / "run", **RUN)
    assert not s["lockstep"] and s["steps"] == 80 and not s["plant_error"]
    assert 0.8 < s["realtime_factor"] < 1.1
    assert s["dropped_frames"] < 5               # the newest command arrives within a step


def test_can_lockstep_sil(short_scenario, tmp_path) -> None:
    from subeps.tools.decode import can_tables

    s = run_sil(load_scenario(short_scenario("can")), tmp_path / "run", **RUN)
    check_physics(s)
    assert s["link"] == "can"
    tables = can_tables(tmp_path / "run" / "firmware_can.log")
    assert len(tables["ACT_HDR"]) == STEPS and "UNDECODED" not in tables
    assert [r["seq"] for r in tables["ACT_HDR"]][:5] == [0, 1, 2, 3, 4]


def test_lockstep_runs_are_deterministic(short_scenario, tmp_path) -> None:
    sc = load_scenario(short_scenario("mavlink", duration=20.0))
    a = run_sil(sc, tmp_path / "a", **RUN)
    b = run_sil(sc, tmp_path / "b", **RUN)
    assert {k: a[k] for k in DETERMINISTIC_KEYS} == {k: b[k] for k in DETERMINISTIC_KEYS}
    for name in ("plant.csv", "firmware.csv", "firmware.tlog"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


def test_jam_triggers_crash_stop(tmp_path) -> None:
    src = load_scenario("jam_at_speed").path
    text = open(src).read().replace("duration_s = 90.0", "duration_s = 45.0")
    p = tmp_path / "jam.toml"
    p.write_text(text)
    s = run_sil(load_scenario(p), tmp_path / "run", **RUN)
    assert s["jam_recovery"], s["modes"]
    t_jam = next(e["t_s"] for e in s["modes"] if e["mode"] == "JAM_RECOVERY")
    assert 20.0 < t_jam < 25.0                       # 2 s persistence after the 20 s jam
    assert any(t.startswith("MODE JAM_RECOVERY") for t in s["statustexts"])
    assert s["min_speed_kn"] < 6.0                   # crash stop: full astern from 12 kn
    assert s["max_depth_m"] < 140.0


def test_link_loss_and_sensor_dropout_inproc(tmp_path) -> None:
    s = run_sil(load_scenario("sensor_and_link_loss").with_link("inproc"), tmp_path,
                make_plot=True)
    assert s["lost_frames"] == 30 and s["dropped_frames"] == 30     # 1.5 s at 20 Hz
    fs_modes = [e["t_s"] for e in s["modes"] if e["mode"] == "FAILSAFE"]
    assert len(fs_modes) == 2 and abs(fs_modes[0] - 20.5) < 0.2 and abs(fs_modes[1] - 40.5) < 0.2
    assert (tmp_path / "sil.png").stat().st_size > 10_000


def test_flooding_blow_shows_in_ballast_fields(tmp_path) -> None:
    s = run_sil(load_scenario("flooding_at_depth").with_link("inproc"), tmp_path,
                make_plot=False)
    assert s["flood_recovery"]
    assert s["min_mbt_water_frac"] < 0.1 and s["min_hp_air_bar"] < 200.0   # blown with HP air
    from subeps.hil.sil import read_csv

    pl = read_csv(tmp_path / "plant.csv")
    assert pl["mbt_fwd_water_frac"][0] == 1.0 and pl["hp_air_bar"][0] == 250.0
