"""SIL with real separate processes on 127.0.0.1: MAVLink and CAN lockstep runs, determinism
without an order gate, the same trajectories in process and over the links, the jam crash stop
and its acknowledgement, link loss, and the logs (readable by pymavlink / cantools)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from subeps.hil.records import LOG, TRUTH, read_records
from subeps.hil.scenario import load_scenario
from subeps.hil.sil import DETERMINISTIC_KEYS, read_run, run_sil

ORDER_M = 110.0
STEPS = 80 * 20
RUN = {"make_plot": False, "timeout_s": 30.0}  # bounded wall time per run
ACK_S = 66.0             # the jam test's acknowledgement, after its recovery has ended

# Several orders (one between two ticks, one on a tick whose float32 stamp on the wire lies just
# after it, one that turns a pitch order back into a depth order), a sensor dropout, a link loss
# and a stern-plane jam: everything that reaches the firmware at a simulated time.
BUSY = """\
vehicle = "suboff70"
duration_s = 16.0
link = "{link}"
seed = 11
[initial]
depth_m = 100.0
speed_kn = 12.0
[[orders]]
t_s = 1.03
depth_m = 110.0
[[orders]]
t_s = 2.2
heading_deg = 10.0
[[orders]]
t_s = 3.0
speed_kn = 11.0
heading_deg = 20.0
[[orders]]
t_s = 4.5
pitch_deg = -3.0
[[orders]]
t_s = 6.0
depth_m = 105.0
[[orders]]
t_s = 14.0
acknowledge = true
[[faults]]
t_s = 5.0
kind = "sensor_dropout"
channel = "depth_m"
duration_s = 1.0
[[faults]]
t_s = 7.0
kind = "link_loss"
duration_s = 0.7
[[faults]]
t_s = 9.0
kind = "stern_plane_jam"
angle_deg = 20.0
"""


def busy_scenario(tmp_path, link: str):
    p = tmp_path / f"busy_{link}.toml"
    p.write_text(BUSY.format(link=link))
    return load_scenario(p)


def check_physics(s: dict) -> None:
    assert s["steps"] == STEPS and s["ticks"] == STEPS
    assert s["dropped_frames"] == 0 and s["rejected_frames"] == 0
    assert s["orders_received"] == 1
    assert abs(s["final_depth_m"] - ORDER_M) < 3.0, s["final_depth_m"]
    assert s["max_depth_m"] < ORDER_M + 3.0 and s["min_depth_m"] > 99.0
    assert s["max_abs_pitch_deg"] < 10.0
    assert 11.5 < s["max_speed_kn"] < 12.5
    assert s["modes"] == [] and s["firmware_loop_errors"] == 0 and not s["plant_error"]
    assert not s["timed_out"] and s["min_soe_margin_m"] > 0 and s["soe_exits"] == []
    assert s["firmware_rc"] == 0 and s["plant_rc"] == 0


def check_order_applied_at_its_time(out) -> None:
    """The stamped order (t = 1 s, 110 m) is in the firmware's log from exactly that tick."""
    _, log = read_run(out)
    first = int(np.flatnonzero(log["order_depth_m"] == ORDER_M)[0])
    assert log["t_s"][first] == pytest.approx(1.0, abs=1e-9)
    assert (log["order_depth_m"][first:] == ORDER_M).all()
    fs = json.loads((out / "firmware_summary.json").read_text())
    assert fs["orders_received"] == fs["orders_applied"] == 1
    assert [e for e in fs["events"] if "order" in e] == [{"t_s": pytest.approx(1.0),
                                                          "order": {"depth_m": ORDER_M}}]


def test_mavlink_lockstep_sil(short_scenario, tmp_path) -> None:
    from pymavlink import mavutil

    from subeps.hil.links.tlog import register_dialect

    s = run_sil(load_scenario(short_scenario("mavlink")), tmp_path / "run", **RUN)
    check_physics(s)
    check_order_applied_at_its_time(tmp_path / "run")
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
    assert s["modes"] == []                      # stopped when the plant ends: no failsafe


def test_can_lockstep_sil(short_scenario, tmp_path) -> None:
    from subeps.tools.decode import can_tables

    s = run_sil(load_scenario(short_scenario("can")), tmp_path / "run", **RUN)
    check_physics(s)
    check_order_applied_at_its_time(tmp_path / "run")
    assert s["link"] == "can"
    tables = can_tables(tmp_path / "run" / "firmware_can.log")
    assert len(tables["ACT_HDR"]) == STEPS and "UNDECODED" not in tables
    assert [r["seq"] for r in tables["ACT_HDR"]][:5] == [0, 1, 2, 3, 4]


@pytest.mark.reliability(area="Determinism",
                         row="two MAVLink lockstep runs of a scenario with six orders, a "
                             "dropout, a link loss and a jam (no order gate: orders stamped)",
                         expected="byte-identical plant_truth.bin, firmware_log.bin, CSVs and "
                                  "firmware.tlog")
def test_lockstep_runs_are_deterministic(tmp_path) -> None:
    """No order gate: the GCS sends every order stamped before the plant starts, so two runs
    give byte-identical logs whatever the wall-clock timing of either process."""
    sc = busy_scenario(tmp_path, "mavlink")
    a = run_sil(sc, tmp_path / "a", **RUN)
    b = run_sil(sc, tmp_path / "b", **RUN)
    assert {k: a[k] for k in DETERMINISTIC_KEYS} == {k: b[k] for k in DETERMINISTIC_KEYS}
    assert a["orders_received"] == len(sc.orders) and a["casualties"], a["casualties"]
    for name in (f"{TRUTH}.bin", f"{LOG}.bin", "plant.csv", "firmware.csv", "firmware.tlog"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    assert len(read_records(tmp_path / "a" / f"{TRUTH}.bin")) == sc.steps


def _transitions(events: list[dict]) -> list[tuple]:
    """Mode, casualty and failsafe changes (in tick order; within a tick by kind)."""
    return sorted((e["t_s"], k, str(e[k])) for e in events
                  for k in ("mode", "casualty", "failsafe") if k in e)


@pytest.mark.reliability(area="Determinism",
                         row="hil.loop.run(wire=mavlink / can) against the processes over that "
                             "link",
                         expected="bit-identical truth and firmware-log records, the same events")
@pytest.mark.parametrize("link", ["mavlink", "can"])
def test_same_trajectories_in_process_and_over_the_links(tmp_path, link) -> None:
    """hil.loop.run(sc, wire=link) passes every frame through the link's codec; the processes
    over that link give the same truth and firmware log, bit for bit, and the same events."""
    from subeps.hil.loop import run

    sc = busy_scenario(tmp_path, link)
    s = run_sil(sc, tmp_path / "proc", **RUN)
    rec = run(sc, wire=link)
    truth, log = read_run(tmp_path / "proc")
    assert len(truth) == len(log) == len(rec.truth) == sc.steps
    assert truth.dtype == rec.truth.dtype and log.dtype == rec.log.dtype
    for name, a, b in (("truth", truth, rec.truth), ("log", log, rec.log)):
        differ = [f for f in a.dtype.names if a[f].tobytes() != b[f].tobytes()]
        assert differ == [], (name, differ)
    fs = json.loads((tmp_path / "proc" / "firmware_summary.json").read_text())
    assert _transitions(fs["events"]) == _transitions(rec.events)
    assert s["casualties"] and s["lost_frames"] == rec.plant_stats["lost_frames"] == 14
    # the codec matters: without it (float64 frames) the run is a different one
    bare = run(sc)
    assert bare.truth.tobytes() != rec.truth.tobytes()


@pytest.mark.reliability(area="Casualty",
                         row="stern-plane jam at 12 kn (processes over MAVLink)",
                         expected="detected within 5 s, crash stop, recovery ends in HOLD "
                                  "until the operator's acknowledgement")
def test_jam_triggers_crash_stop_and_waits_for_the_acknowledgement(tmp_path) -> None:
    """The stern planes jam at 20° dive at 12 kn, t = 20 s: the crash stop backs the boat up
    until it is above 20 m (the SOE's recovery, ≈ 40 s), then holds it safe until the
    operator's acknowledgement at ACK_S hands it back to the autopilot."""
    src = load_scenario("jam_at_speed").path
    text = open(src).read().replace("duration_s = 90.0", "duration_s = 70.0")
    p = tmp_path / "jam.toml"
    p.write_text(text + f"\n[[orders]]\nt_s = {ACK_S}\nacknowledge = true\n")
    s = run_sil(load_scenario(p), tmp_path / "run", **RUN)
    assert s["jam_recovery"], s["casualties"]
    # detected as a stern jam, named by its direction once the plane has stopped
    assert [e["casualty"] for e in s["casualties"]] == ["STERN_JAM", "STERN_JAM_DIVE"]
    t_jam = s["casualties"][0]["t_s"]
    assert t_jam < s["casualties"][1]["t_s"]
    assert 20.0 < t_jam < 25.0                       # persistence after the 20 s jam
    assert [e["mode"] for e in s["modes"]] == ["RECOVERY", "HOLD", "NORMAL"], s["modes"]
    assert s["modes"][0]["t_s"] == t_jam
    t_hold, t_ack = s["modes"][1]["t_s"], s["modes"][2]["t_s"]
    assert t_jam < t_hold < ACK_S and t_ack == pytest.approx(ACK_S)   # held until acknowledged
    assert any(t.startswith("CASUALTY STERN_JAM_DIVE") for t in s["statustexts"])
    assert any(t.startswith("MODE RECOVERY") for t in s["statustexts"])
    assert any(t.startswith("acknowledged STERN_JAM_DIVE") for t in s["statustexts"])
    assert s["min_speed_kn"] < 6.0                   # crash stop: full astern from 12 kn
    assert s["max_depth_m"] < 140.0


@pytest.mark.reliability(area="Links",
                         row="scenario link loss 1.5 s + depth dropout 2 s (lockstep)",
                         expected="30 frames lost and stale; failsafe 0.5 s after each")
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
    truth, _ = read_run(tmp_path)
    assert truth["mbt_fwd_water_frac"][0] == 1.0 and truth["hp_air_bar"][0] == 250.0
