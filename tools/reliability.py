"""Reliability matrix: faults and bad input against the SIL, measured; rewrites RELIABILITY.md.

``python -m subeps.tools.reliability`` runs (a few minutes, loopback only):

* the pytest items that already prove a row (decoder fuzzing, value validation, signing,
  determinism, log survival...), by test id, and records pass/fail and time;
* SIL runs with the real processes where the plant talks to the firmware's HIL port through
  :class:`hil.netem.NetemProxy` (loss, delay, duplication, reordering, blackouts, per
  direction), and ``kill -9`` of either process, measuring from ``plant.csv``, the firmware's
  summary and the proxy counters what each side did and when;

and writes ``RELIABILITY.md`` (``--out`` for another path, ``--quick`` skips pytest items).

The plant runs as ``python -m subeps.hil.plant_process --reply-timeout 0.05`` (the stock 2 s per
missing frame makes a 10 %-loss run take minutes); the firmware gets the same
``--reply-timeout`` so its lockstep idle timeout agrees. Runs without kills or restarts can use
``hil.sil.run_processes(..., plant_via=hil.sil.NetemRoute(...))`` instead of ``run_impaired``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from subeps.hil.netem import Impairment, NetemProxy
from subeps.hil.sil import read_line

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 20.0
KNOT = 0.514444
FAST_REPLY_TIMEOUT_S = 0.05


# ---------------------------------------------------------------- scenario text
def scenario_text(duration_s: float, *, seed: int = 3, lockstep: bool = True,
                  orders: list[dict] | None = None, faults: list[dict] | None = None,
                  depth_m: float = 100.0, speed_kn: float = 10.0) -> str:
    """A suboff70 MAVLink scenario file (no orders by default: hold the live state)."""
    lines = ['vehicle = "suboff70"', f"duration_s = {duration_s:.1f}", 'link = "mavlink"',
             f"seed = {seed}", f"lockstep = {'true' if lockstep else 'false'}",
             f"rate_hz = {RATE_HZ}", "[initial]", f"depth_m = {depth_m}",
             f"speed_kn = {speed_kn}"]
    for table, rows in (("orders", orders or []), ("faults", faults or [])):
        for r in rows:
            lines.append(f"[[{table}]]")
            for k, v in r.items():
                lines.append(f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {float(v)!r}")
    return "\n".join(lines) + "\n"


def random_scenario(duration_s: float, seed: int) -> tuple[str, list[dict], list[dict]]:
    """Random operator orders every 40–120 s and random non-overlapping sensor dropouts and
    link losses (0.2–3 s, ≥ 8 s apart) on channels the firmware validates."""
    rng = random.Random(seed)
    orders, faults = [], []
    t = 5.0
    while t < duration_s - 10:
        o = {"t_s": round(t, 2)}
        axis = rng.random()
        if axis < 0.5:
            o["depth_m"] = round(rng.uniform(60.0, 200.0), 1)
        elif axis < 0.75:
            o["speed_kn"] = round(rng.uniform(6.0, 14.0), 1)
        else:
            o["heading_deg"] = round(rng.uniform(-180.0, 180.0), 1)
        orders.append(o)
        t += rng.uniform(40.0, 120.0)
    t = 20.0
    channels = ("depth_m", "pitch_rad", "speed_mps", "q_radps", "yaw_rad", "shaft_rpm")
    while t < duration_s - 10:
        d = round(rng.uniform(0.2, 3.0), 2)
        if rng.random() < 0.5:
            faults.append({"t_s": round(t, 2), "kind": "link_loss", "duration_s": d})
        else:
            faults.append({"t_s": round(t, 2), "kind": "sensor_dropout",
                           "channel": rng.choice(channels), "duration_s": d})
        t += d + rng.uniform(8.0, 60.0)
    return scenario_text(duration_s, seed=seed, orders=orders, faults=faults), orders, faults


# ---------------------------------------------------------------- processes
def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def spawn(args: list[str], err: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE,
                            stderr=open(err, "w"), text=True, env=_env(),  # noqa: SIM115
                            cwd=str(ROOT), start_new_session=True)


def kill_tree(proc: subprocess.Popen | None) -> None:
    """SIGKILL one child we started (by its pid) and reap it."""
    if proc is None:
        return
    if proc.poll() is None:
        try:
            os.kill(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        pass
    if proc.stdout:
        proc.stdout.close()


def rss_mb(proc: subprocess.Popen) -> float:
    try:
        import psutil

        return psutil.Process(proc.pid).memory_info().rss / 2**20
    except Exception:  # noqa: BLE001 - gone or psutil missing
        return math.nan


@dataclass
class Event:
    """At simulated time ``t_s``: ``kill_firmware``, ``restart_firmware`` or ``kill_plant``."""

    t_s: float
    action: str
    done_wall: float = math.nan


@dataclass
class RunResult:
    out: Path
    plant_rc: int | None
    firmware_rcs: list[int | None]
    wall_s: float
    netem: dict
    events: list[Event]
    rss: list[tuple[float, float, float]] = field(default_factory=list)  # (t_sim, plant, fw)
    firmware_exit_after_plant_kill_s: float = math.nan
    timed_out: bool = False


class Gcs:
    """Minimal ground station: heartbeat, reads the simulated time, sends due orders."""

    def __init__(self, port: int, orders: list[dict]) -> None:
        from subeps.hil.icd.messages import Heartbeat
        from subeps.hil.links.mavlink_udp import MavlinkUdpLink

        self.link = MavlinkUdpLink(peer=("127.0.0.1", port), system_id=255, component_id=190,
                                   target=(1, 1))
        self.link.send(Heartbeat(mav_type=6))
        self.pending = sorted(orders, key=lambda o: o["t_s"])
        self.t_sim = -1.0
        self.texts: list[str] = []

    def poll(self, timeout_s: float) -> None:
        from subeps.hil.icd.messages import OperatorOrder, StatusText, VehicleTelemetry

        msg = self.link.recv(timeout_s)
        while msg is not None:
            if isinstance(msg, VehicleTelemetry):
                self.t_sim = msg.time_usec * 1e-6
            elif isinstance(msg, StatusText):
                self.texts.append(msg.text)
            msg = self.link.recv(0.0)
        while self.pending and self.pending[0]["t_s"] <= self.t_sim + 1e-6:
            o = self.pending.pop(0)
            self.link.send(OperatorOrder(o.get("depth_m", math.nan), o.get("speed_kn", math.nan),
                                         o.get("heading_deg", math.nan), math.nan))

    def close(self) -> None:
        self.link.close()


def run_impaired(text: str, out: Path, up: Impairment | None = None,
                 down: Impairment | None = None, seed: int = 0, orders: list[dict] | None = None,
                 events: list[Event] | None = None, reply_timeout_s: float = FAST_REPLY_TIMEOUT_S,
                 timeout_s: float = 120.0, rss_every_s: float = math.inf) -> RunResult:
    """Firmware and plant as processes, the plant through a NetemProxy to the firmware.

    Firmware logs go to ``out/fw`` (``out/fw2`` after a restart), the plant's to ``out``.
    ``events`` fire when the GCS sees their simulated time (within one telemetry period).
    """
    out.mkdir(parents=True, exist_ok=True)
    scen = out / "scenario.toml"
    scen.write_text(text)
    events = sorted(events or [], key=lambda e: e.t_s)
    fws: list[subprocess.Popen] = []
    plant = None
    proxy = None
    gcs = None
    rss: list[tuple[float, float, float]] = []
    start = time.monotonic()
    fw_exit_after_kill = math.nan
    timed_out = False
    try:
        def start_fw(folder: str, port: int = 0) -> tuple[subprocess.Popen, int, int]:
            (out / folder).mkdir(exist_ok=True)
            p = spawn(["-m", "subeps.hil.firmware_process", "--scenario", str(scen), "--link",
                       "mavlink", "--port", str(port), "--out", str(out / folder),
                       "--reply-timeout", str(reply_timeout_s)],
                      out / f"{folder}.err")
            fws.append(p)
            kv = dict(x.split("=", 1) for x in read_line(p, "READY").split()[1:3])
            return p, int(kv["hil"]), int(kv["gcs"])

        fw, hil_port, gcs_port = start_fw("fw")
        proxy = NetemProxy(("127.0.0.1", hil_port), up, down, seed, idle_stop_s=timeout_s,
                           max_run_s=timeout_s + 30).start()
        gcs = Gcs(gcs_port, orders or [])
        plant = spawn(["-m", "subeps.hil.plant_process", "--scenario", str(scen), "--link",
                       "mavlink", "--port", str(proxy.listen[1]), "--out", str(out),
                       "--reply-timeout", str(reply_timeout_s)], out / "plant.err")
        last_rss = -math.inf
        plant_killed_at = math.nan
        deadline = start + timeout_s
        while time.monotonic() < deadline:
            gcs.poll(0.02)
            if events and gcs.t_sim >= events[0].t_s:
                e = events.pop(0)
                e.done_wall = time.monotonic() - start
                if e.action == "kill_firmware":
                    os.kill(fw.pid, signal.SIGKILL)
                    fw.wait(5.0)
                elif e.action == "restart_firmware":
                    gcs.close()
                    fw, _, gcs_port = start_fw("fw2", hil_port)
                    gcs = Gcs(gcs_port, [])
                    gcs.t_sim = e.t_s
                elif e.action == "kill_plant":
                    os.kill(plant.pid, signal.SIGKILL)
                    plant.wait(5.0)
                    plant_killed_at = time.monotonic()
            if gcs.t_sim - last_rss >= rss_every_s:
                last_rss = gcs.t_sim
                rss.append((gcs.t_sim, rss_mb(plant), rss_mb(fw)))
            if events and events[0].action == "restart_firmware" and fw.poll() is not None:
                gcs.t_sim += 1.0 / RATE_HZ       # no telemetry while no firmware runs:
                time.sleep(reply_timeout_s)      # the plant steps one frame per timeout
            if not math.isnan(plant_killed_at):
                if fw.poll() is not None:
                    fw_exit_after_kill = time.monotonic() - plant_killed_at
                    break
            elif plant.poll() is not None:
                break
        else:
            timed_out = True
        if plant.poll() is None and math.isnan(plant_killed_at):
            plant.wait(max(deadline - time.monotonic(), 1.0))
        for p in fws:
            if p.poll() is None:
                try:
                    p.wait(15.0)
                except subprocess.TimeoutExpired:
                    pass
    finally:
        for p in (plant, *fws):
            kill_tree(p)
        if gcs is not None:
            gcs.close()
        if proxy is not None:
            proxy.stop()
    rep = proxy.report() if proxy is not None else {}
    (out / "netem.json").write_text(json.dumps(rep, indent=2, default=str) + "\n")
    return RunResult(out, plant.returncode if plant else None, [p.returncode for p in fws],
                     time.monotonic() - start, rep, [], rss, fw_exit_after_kill, timed_out)


# ---------------------------------------------------------------- reading the results
def plant_rows(out: Path) -> dict:
    from subeps.hil.sil import read_csv

    return read_csv(out / "plant.csv")


def stale_episodes(pl: dict) -> list[dict]:
    """Runs of stale steps: start time, length, and when the planes went to zero."""
    t, stale = pl["t_s"], pl["stale"]
    eps, i, n = [], 0, len(t)
    while i < n:
        if stale[i]:
            j = i
            while j < n and stale[j]:
                j += 1
            zero = [k for k in range(i, j) if pl["stern_plane_cmd_rad"][k] == 0.0
                    and pl["sail_plane_cmd_rad"][k] == 0.0 and pl["rudder_cmd_rad"][k] == 0.0]
            held = all(pl["stern_plane_cmd_rad"][k] == pl["stern_plane_cmd_rad"][i - 1]
                       for k in range(i, zero[0] if zero else j)) if i > 0 else True
            eps.append({"t_s": float(t[i]), "steps": j - i,
                        "planes_zero_after_s": float(t[zero[0]] - t[i] + 1 / RATE_HZ)
                        if zero else math.nan, "held_before_zero": held})
            i = j
        else:
            i += 1
    return eps


def fw_summary(folder: Path) -> dict:
    p = folder / "firmware_summary.json"
    return json.loads(p.read_text()) if p.exists() else {}


def readable_logs(out: Path) -> dict[str, str]:
    """What is left of each log: frames/rows readable, or 'absent'."""
    from pymavlink import mavutil

    from subeps.hil.links.tlog import register_dialect

    res = {}
    for name in ("plant.csv", "fw/firmware.csv", "fw/firmware.tlog", "fw2/firmware.csv",
                 "fw2/firmware.tlog"):
        p = out / name
        if not p.exists():
            if not name.startswith("fw2") or (out / "fw2").exists():
                res[name] = "absent"
            continue
        if p.suffix == ".csv":
            res[name] = f"{max(len(p.read_text().splitlines()) - 1, 0)} rows"
        else:
            mavutil.set_dialect(register_dialect())
            conn = mavutil.mavlink_connection(str(p), dialect="subeps_dialect")
            good = bad = 0
            last = 0.0
            while (m := conn.recv_match()) is not None:
                if m.get_type() == "BAD_DATA":
                    bad += 1
                else:
                    good += 1
                    if m.get_type() == "HIL_ACTUATOR_CONTROLS":
                        last = m.time_usec * 1e-6
            conn.close()
            res[name] = f"{good} frames, {bad} bad, last actuator t={last:.2f}s"
    return res


# ---------------------------------------------------------------- the matrix
PYTEST_ROWS = [
    ("Decoders", "MAVLink: random bytes never raise, next frame decodes",
     "tests/links/test_icd_mavlink_wire.py::test_random_bytes_never_raise_and_next_frame_decodes"),
    ("Decoders", "MAVLink: each corruption (bit flip, truncation) rejected and counted",
     "tests/links/test_icd_mavlink_wire.py::test_corrupted_frame_is_rejected_and_counted"),
    ("Decoders", "MAVLink: garbage / truncated / bad CRC / unknown id counted by reason",
     "tests/links/test_icd_mavlink_wire.py::test_each_reject_reason_is_counted"),
    ("Decoders", "MAVLink: mixed stream (junk, truncated, oversized, bad CRC, bad length, "
     "unknown id) around valid frames: all valid decode, every reject counted",
     "tests/reliability/test_decoders_fuzz.py::test_mavlink_mixed_stream"),
    ("Decoders", "MAVLink over UDP: garbage datagrams counted, link survives",
     "tests/links/test_link_mavlink_udp.py::test_garbage_datagrams_are_counted_and_link_survives"),
    ("Decoders", "CAN: random (id, data) never raise, counted, next message decodes",
     "tests/links/test_icd_can_codec.py::test_random_frames_never_raise"),
    ("Decoders", "CAN: counter jump / repeat / lost frame / header mismatch rejected",
     "tests/links/test_icd_can_codec.py::test_counter_jump_is_rejected_then_resynchronised"),
    ("Decoders", "CAN: mixed stream (bad CRC, wrong DLC, bad counter, unknown / extended id) "
     "around valid messages: all valid decode, every reject counted",
     "tests/reliability/test_decoders_fuzz.py::test_can_mixed_stream"),
    ("Values", "NaN, 50 m depth jump, pitch 90°+: rejected, counted, held last good",
     "tests/firmware/test_failsafe.py::test_nan_and_implausible_values_are_rejected_and_counted"),
    ("Values", "stale frames: safe state within 0.5 s timeout, resume after",
     "tests/firmware/test_failsafe.py::test_stale_frames_enter_and_leave_the_safe_state"),
    ("Values", "fuzzed vectors (any length, NaN, ±inf, ±1e12): tick never raises, commands in "
     "limits", "tests/firmware/test_failsafe.py::test_no_input_makes_the_tick_raise"),
    ("Values", "end to end (plant + firmware node): NaN / ±inf / 50 m jump / pitch 90° / "
     "out-of-range frames in flight",
     "tests/reliability/test_values_e2e.py::test_bad_values_end_to_end"),
    ("Links", "scenario link_loss 1.5 s + depth dropout 2 s (lockstep): failsafe at +0.5 s",
     "tests/sil/test_sil_processes.py::test_link_loss_and_sensor_dropout_inproc"),
    ("Links", "netem proxy: seeded, loss/dup/reorder/delay/blackout counted, stops by itself",
     "tests/reliability/test_netem.py"),
    ("Links", "real time (other engineer's test): link loss enters and leaves the failsafe",
     "tests/sil/test_realtime.py::test_realtime_link_loss_enters_and_leaves_failsafe"),
    ("Links", "processes through the proxy, 10 % loss each way: stale steps = frames lost",
     "tests/reliability/test_links_impaired.py::"
     "test_ten_percent_loss_each_way_is_counted_and_held"),
    ("Processes", "kill -9 firmware, restart on the same port: hold 0.5 s, planes zero, "
     "resume without a jump", "tests/reliability/test_links_impaired.py::"
     "test_kill_firmware_then_restart_resumes_without_a_jump"),
    ("Processes", "kill -9 plant: firmware commands the safe state (planes 0, slow ahead), "
     "exits after a bounded time, logs lose ≤ 1 s", "tests/reliability/test_links_impaired.py::"
     "test_kill_plant_firmware_commands_the_safe_state"),
    ("Security", "signed operator link: unsigned rejected",
     "tests/links/test_icd_mavlink_wire.py::test_unsigned_frames_rejected_when_signing_required"),
    ("Security", "wrong key rejected",
     "tests/links/test_icd_mavlink_wire.py::test_wrongly_signed_frames_rejected"),
    ("Security", "replay rejected", "tests/links/test_icd_mavlink_wire.py::"
     "test_replayed_frames_rejected"),
    ("Security", "forged timestamp cannot advance the stream",
     "tests/links/test_icd_mavlink_wire.py::test_forged_frame_cannot_advance_stream_timestamp"),
    ("Security", "keys from a file (hex or raw), not code",
     "tests/links/test_icd_mavlink_wire.py::test_key_files"),
    ("Security", "signing required over UDP", "tests/links/test_link_mavlink_udp.py::"
     "test_signing_required_over_udp"),
    ("Security", "SIL with gcs_signing_key: unsigned order rejected and counted, signed one "
     "applied (other engineer's test; 'not run' if absent)",
     "tests/sil/test_signing.py::test_unsigned_order_rejected_signed_applied"),
    ("Security", "EPS override request crosses the MAVLink wire intact",
     "tests/reliability/test_security.py::test_override_survives_the_wire"),
    ("Security", "EPS override not from the signed link (arm + confirm sent): DENIED twice, "
     "commands identical to no request, both denials logged and counted",
     "tests/reliability/test_security.py::"
     "test_override_without_authentication_changes_nothing_and_is_logged"),
    ("Security", "EPS override from the signed link: first ENGAGE only arms (commands "
     "unchanged), confirm engages (soft limit passed, 290 m hard limit kept), RELEASE "
     "restores; every step logged",
     "tests/reliability/test_security.py::"
     "test_signed_arm_and_confirm_engages_and_every_step_is_logged"),
    ("Security", "EPS override over real UDP processes: signed GCS link engages and logs; "
     "unsigned GCS link denied and logged",
     "tests/sil/test_signing.py"),
    ("Security", "EPS override procedure: confirm too soon rejected, arm lapses after 10 s, "
     "override expires after 600 s, renew, release, bad clock never engages",
     "tests/firmware/test_override.py"),
    ("Security", "unsigned HIL udpin end: any local sender of one valid frame takes the "
     "actuator stream (gap, measured)",
     "tests/reliability/test_security.py::test_unsigned_hil_udpin_follows_any_sender"),
    ("Security", "CAN: unknown / extended (29-bit) id, remote and error frames rejected "
     "(no source field in the DBC frames: the id is the source)",
     "tests/reliability/test_decoders_fuzz.py::test_can_mixed_stream"),
    ("Determinism", "two lockstep runs, same seed: byte-identical plant.csv, firmware.csv, "
     "firmware.tlog", "tests/sil/test_sil_processes.py::test_lockstep_runs_are_deterministic"),
    ("Processes", "killed log writer: .tlog and CAN .log readable to the last frame",
     "tests/links/test_link_logs.py::test_killed_writer_leaves_readable_logs"),
    ("Soak", "10 simulated minutes, random orders and faults, lockstep: no crash, faults "
     "accounted", "tests/reliability/test_soak.py::test_soak_short"),
    ("Regression", "0.78 s link loss during a 13 kn dive (2 h soak, seed 22, t = 359.89 s): "
     "no FLOOD_RECOVERY (was a false emergency blow at 377.9 s)",
     "tests/reliability/test_soak.py::test_short_link_loss_during_a_dive_is_not_flooding"),
    ("Regression", "8 s actuator-link outage (lockstep, down): no JAM_RECOVERY (was a false "
     "crash stop + blow at 9.65 s)",
     "tests/reliability/test_links_impaired.py::test_actuator_link_outage_is_not_a_jam"),
    ("Casualty", "flooding (0.05 m², 4-16 kn, 60-250 m) detected from the heaviness observer "
     "within 10 s; hard manoeuvres with sensor noise and a plane-feedback bias are not "
     "flooding", "tests/firmware/test_flooding.py"),
]


def run_pytest(ids: list[str], tmp: Path) -> dict[str, tuple[str, float]]:
    """Outcome ('pass'/'FAIL'/'skip') and seconds for each id (a file id: all its tests)."""
    xml = tmp / "junit.xml"
    subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                    f"--junitxml={xml}", f"--basetemp={tmp / 'pytest'}", *ids], cwd=ROOT,
                   env=_env(), capture_output=True, timeout=900)
    cases = []
    for tc in ET.parse(xml).getroot().iter("testcase"):
        path = tc.get("classname", "").replace(".", "/") + ".py"
        status = "pass"
        if tc.find("failure") is not None or tc.find("error") is not None:
            status = "FAIL"
        elif tc.find("skipped") is not None:
            sk = tc.find("skipped")
            status = ("xfail: bug present" if "xfail" in (sk.get("type", "") +
                                                         sk.get("message", "")) else "skip")
        cases.append((f"{path}::{tc.get('name')}", status, float(tc.get("time", 0))))
    res = {}
    for i in ids:
        mine = [c for c in cases if c[0] == i or c[0].startswith(i + "::")
                or c[0].split("[")[0] == i]
        if not mine:
            res[i] = ("not run", 0.0)
        else:
            worst = "FAIL" if any(c[1] == "FAIL" for c in mine) else mine[0][1]
            res[i] = (f"{worst} ({len(mine)})" if len(mine) > 1 else worst,
                      sum(c[2] for c in mine))
    return res


def _fmt(x: float, unit: str = "s") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f} {unit}"


def link_cases() -> list[tuple[str, str, dict]]:
    """(name, expected, run kwargs) for the impaired-link runs (20 s scenarios)."""
    cases = []
    for p in (0.01, 0.10, 0.50):
        for d in ("up", "down"):
            imp = {d: Impairment(loss=p)}
            cases.append((f"lockstep, {p:.0%} loss {d}",
                          "each lost frame = one stale plant step (hold last command); "
                          "no firmware failsafe", {"duration": 20.0, **imp}))
    cases.append(("lockstep, 20 ms ± 10 ms delay both ways",
                  "no stale steps (delay < reply timeout 50 ms)",
                  {"duration": 20.0, "up": Impairment(delay_s=0.01, jitter_s=0.01),
                   "down": Impairment(delay_s=0.01, jitter_s=0.01)}))
    cases.append(("lockstep, 120 ms delay down (> 50 ms reply timeout)",
                  "every reply late: all steps stale, planes zero after 0.5 s",
                  {"duration": 5.0, "down": Impairment(delay_s=0.12)}))
    cases.append(("lockstep, 20 % duplication both ways",
                  "duplicates ignored: no stale steps, same trajectory (a duplicated sensor "
                  "frame is ticked again by the lockstep firmware: extra ticks)",
                  {"duration": 20.0, "up": Impairment(duplicate=0.2),
                   "down": Impairment(duplicate=0.2)}))
    for label, rt in (("lockstep", True), ("real time", False)):
        cases.append((f"{label}, 20 % reordering both ways",
                      "late frames discarded (plant: wrong seq; firmware: older seq); in "
                      "lockstep one frame is in flight, so a reorder is a ≤ 10 ms hold",
                      {"duration": 10.0 if not rt else 20.0, "lockstep": rt,
                       "up": Impairment(reorder=0.2, hold_max_s=0.01),
                       "down": Impairment(reorder=0.2, hold_max_s=0.01)}))
    for label, n in (("0.5 s", 10), ("5 s", 100)):
        for d in ("up", "down"):
            cases.append((f"real time, total loss {label} {d} from t=3 s",
                          "up: firmware (own clock in real time) goes safe 0.5 s after the "
                          "last frame; down: plant holds 0.5 s, then planes/rudder zero",
                          {"duration": 10.0 if n == 10 else 14.0, "lockstep": False,
                           d: Impairment(blackouts=((60, n),))}))
    for d in ("up", "down"):
        cases.append((f"lockstep, total loss forever {d} from t=3 s",
                      "plant: hold 0.5 s then planes zero to the end; firmware (up): safe "
                      "state after idle timeout + 0.5 s, exits LOST_RUN_S later",
                      {"duration": 12.0, d: Impairment(blackouts=((60, math.inf),))}))
    cases.append(("lockstep, total loss 8 s down from t=3 s, then the link comes back",
                  "plant: hold 0.5 s, planes zero; firmware: back to normal control when "
                  "its commands arrive again",
                  {"duration": 20.0, "down": Impairment(blackouts=((60, 160),))}))
    cases.append(("lockstep with the stock 2 s reply timeout, 3 sensor frames lost in a row "
                  "(t=5 s)", "3 stale steps, then the run goes on",
                  {"duration": 6.0, "reply_timeout_s": 2.0,
                   "up": Impairment(blackouts=((100, 3),))}))
    return cases


ORDERS = [{"t_s": 1.0, "depth_m": 110.0}]      # a 10 m depth change, so commands matter
_REFERENCE: dict[tuple[float, bool], dict] = {}


def reference(duration: float, lockstep: bool, tmp: Path) -> dict:
    """plant.csv of an unimpaired run of the same scenario (lockstep runs are deterministic)."""
    key = (duration, lockstep)
    if key not in _REFERENCE:
        out = tmp / f"ref_{duration:g}_{int(lockstep)}"
        run_impaired(scenario_text(duration, lockstep=lockstep, orders=ORDERS), out,
                     orders=ORDERS, timeout_s=90.0)
        _REFERENCE[key] = plant_rows(out)
    return _REFERENCE[key]


def run_link_case(name: str, kw: dict, tmp: Path, i: int) -> dict:
    import numpy as np

    kw = dict(kw)
    duration, lockstep = kw.pop("duration"), kw.pop("lockstep", True)
    text = scenario_text(duration, lockstep=lockstep, orders=ORDERS)
    r = run_impaired(text, tmp / f"link{i}", seed=i, timeout_s=90.0, orders=ORDERS, **kw)
    pl = plant_rows(r.out)
    ref = reference(duration, lockstep, tmp)
    n = min(len(ref["t_s"]), len(pl["t_s"]))
    ps = json.loads((r.out / "plant_stats.json").read_text())
    fs = fw_summary(r.out / "fw")
    eps = stale_episodes(pl)
    zero = [e["planes_zero_after_s"] for e in eps if not math.isnan(e["planes_zero_after_s"])]
    st = r.netem["stats"]
    val = fs.get("counters", {}).get("validator", {}).get("frame", {})
    fs_events = [e for e in fs.get("events", []) if "failsafe" in e]
    return {
        "steps": ps["steps"], "stale_steps": ps["stale_steps"],
        "episodes": len(eps), "longest_stale_s": max((e["steps"] for e in eps), default=0)
        / RATE_HZ, "planes_zero_after_s": min(zero) if zero else math.nan,
        "held_ok": all(e["held_before_zero"] for e in eps),
        "fw_ticks": fs.get("ticks", "absent"), "fw_failsafe_events": len(fs_events),
        "fw_time_regressions": val.get("time_regressions", 0),
        "fw_rc": r.firmware_rcs[0], "plant_rc": r.plant_rc, "plant_error": ps.get("error"),
        "netem_up": st["up"], "netem_down": st["down"], "wall_s": r.wall_s,
        "max_depth_dev_m": float(np.abs(pl["depth_m"][:n] - ref["depth_m"][:n]).max()),
        "max_pitch_dev_deg": float(np.degrees(np.abs(pl["pitch_rad"][:n]
                                                     - ref["pitch_rad"][:n]).max())),
        "fw_failsafe_t": [(e["t_s"], ",".join(e["failsafe"]) or "clear") for e in fs_events],
        "fw_modes": [(e["t_s"], e["mode"]) for e in fs.get("events", []) if "mode" in e],
        "final_depth_m": float(pl["depth_m"][-1]),
    }


def describe_link(m: dict) -> str:
    up, dn = m["netem_up"], m["netem_down"]
    bits = [f"{m['steps']} steps, {m['stale_steps']} stale in {m['episodes']} episodes "
            f"(longest {m['longest_stale_s']:.2f} s)"]
    if not math.isnan(m["planes_zero_after_s"]):
        bits.append(f"planes zero {m['planes_zero_after_s']:.2f} s after the first stale step")
    bits.append("held last command before that" if m["held_ok"] else "NOT held")
    bits.append(f"firmware: {m['fw_ticks']} ticks, {m['fw_failsafe_events']} failsafe events, "
                f"{m['fw_time_regressions']} time regressions, rc={m['fw_rc']}")
    net = []
    for d, s in (("up", up), ("down", dn)):
        x = {k: v for k, v in s.items() if k not in ("rx", "tx") and v}
        net.append(f"{d} rx {s.get('rx', 0)} tx {s.get('tx', 0)} {x or ''}".strip())
    bits.append("proxy: " + "; ".join(net))
    if m["fw_failsafe_t"]:
        bits.append("firmware failsafe at " + ", ".join(f"t={t:.2f} s {n}" for t, n in
                                                         m["fw_failsafe_t"][:4]))
    if m["fw_modes"]:
        bits.append("modes " + ", ".join(f"t={t:.2f} s {n}" for t, n in m["fw_modes"][:4]))
    bits.append(f"vs the unimpaired run: max |Δdepth| {m['max_depth_dev_m']:.2f} m, "
                f"|Δpitch| {m['max_pitch_dev_deg']:.2f}°; final depth "
                f"{m['final_depth_m']:.1f} m; plant rc={m['plant_rc']}")
    return "; ".join(bits)


def run_process_cases(tmp: Path) -> list[tuple[str, str, str]]:
    rows = []
    # kill -9 firmware, then restart on the same HIL port
    text = scenario_text(20.0)
    r = run_impaired(text, tmp / "killfw", events=[Event(5.0, "kill_firmware"),
                                                   Event(8.0, "restart_firmware")],
                     timeout_s=90.0)
    pl = plant_rows(r.out)
    eps = stale_episodes(pl)
    jumps = command_jump_at_resume(pl, eps)
    fs2 = fw_summary(r.out / "fw2")
    rows.append(("kill -9 firmware at t≈5 s, restart at t≈8 s (lockstep)",
                 "plant holds 0.5 s then planes zero; restarted firmware resumes from the "
                 "live state without a command jump",
                 f"{len(pl['t_s'])} steps; stale episodes "
                 + ", ".join(f"t={e['t_s']:.2f} s × {e['steps']} steps, planes zero after "
                             f"{_fmt(e['planes_zero_after_s'])}, held before: "
                             f"{e['held_before_zero']}" for e in eps)
                 + f"; restarted firmware ticks {fs2.get('ticks', 'absent')}, first "
                 f"commands after resume: max |Δstern| {jumps['stern_deg']:.2f}°, |Δsail| "
                 f"{jumps['sail_deg']:.2f}°, |Δrpm| {jumps['rpm']:.1f} per step (normal max "
                 f"{jumps['normal_stern_deg']:.2f}°/step); logs: "
                 + ", ".join(f"{k}: {v}" for k, v in readable_logs(r.out).items())))
    # kill -9 plant
    r = run_impaired(scenario_text(20.0), tmp / "killplant", events=[Event(5.0, "kill_plant")],
                     timeout_s=60.0)
    fs = fw_summary(r.out / "fw")
    rows.append(("kill -9 plant at t≈5 s (lockstep)",
                 "firmware fails safe",
                 f"firmware exits rc={r.firmware_rcs[0]} after "
                 f"{_fmt(r.firmware_exit_after_plant_kill_s)} of silence (idle + LOST_RUN_S) "
                 f"having ticked {fs.get('ticks', '?')} frames and raised "
                 f"{len([e for e in fs.get('events', []) if 'failsafe' in e])} failsafe "
                 f"events, {fs.get('lost_ticks', 0)} own-clock ticks with the plant lost, "
                 f"final mode {final_mode(r.out / 'fw')}; "
                 "logs: " + ", ".join(f"{k}: {v}" for k, v in readable_logs(r.out).items())))
    return rows


def final_mode(folder: Path) -> str:
    """The last firmware.csv row: mode and plane / rpm commands."""
    p = folder / "firmware.csv"
    if not p.exists():
        return "absent"
    from subeps.hil.sil import read_csv

    fw = read_csv(p)
    if not len(fw["t_s"]):
        return "no rows"
    m = int(fw["mode"][-1])
    return (f"{['NORMAL', 'FAILSAFE', 'JAM_RECOVERY', 'FLOOD_RECOVERY'][m]} at "
            f"t={fw['t_s'][-1]:.2f} s (stern {fw['stern_plane_cmd_rad'][-1]:g}, sail "
            f"{fw['sail_plane_cmd_rad'][-1]:g}, rpm {fw['rpm_cmd'][-1]:g})")


def command_jump_at_resume(pl: dict, eps: list[dict]) -> dict:
    """Largest per-step command change in the 2 s after the longest stale episode ends, and
    the largest per-step change in normal running before it (from step 10)."""
    import numpy as np

    t = pl["t_s"]
    res = {"stern_deg": math.nan, "sail_deg": math.nan, "rpm": math.nan,
           "normal_stern_deg": math.nan}
    if not eps:
        return res
    gap = max(eps, key=lambda e: e["steps"])      # the outage (not a startup hiccup)
    end = int(round((gap["t_s"] + gap["steps"] / RATE_HZ) * RATE_HZ))
    first = int(round(gap["t_s"] * RATE_HZ))
    w = slice(max(end - 1, 0), min(end + int(2 * RATE_HZ), len(t)))
    d = {k: np.abs(np.diff(pl[k][w])) for k in ("stern_plane_cmd_rad", "sail_plane_cmd_rad",
                                                 "rpm_cmd")}
    res["stern_deg"] = float(np.degrees(d["stern_plane_cmd_rad"].max(initial=0)))
    res["sail_deg"] = float(np.degrees(d["sail_plane_cmd_rad"].max(initial=0)))
    res["rpm"] = float(d["rpm_cmd"].max(initial=0))
    if first > 12:
        res["normal_stern_deg"] = float(np.degrees(np.abs(np.diff(
            pl["stern_plane_cmd_rad"][10:first])).max()))
    return res


def _with_minutes(soak: dict) -> dict:
    rss = [x for x in soak["rss"] if x[0] >= 120.0]
    return {**soak, "soak_minutes": max((rss[-1][0] - rss[0][0]) / 60.0, 1e-9) if rss else 1.0}


def soak_section(title: str, soak: dict, test: str) -> list[str]:
    """Markdown lines for one soak run's measured ``soak.json``."""
    soak = _with_minutes(soak)
    g = soak["rss_growth_mb"]
    return [f"## {title} (measured by `{test}`)", "",
            f"{soak['expected_steps'] / RATE_HZ / 60:.0f} simulated minutes in "
            f"{soak['wall_s']:.0f} s wall, lockstep: {soak['orders']} random orders (all "
            f"received, {soak['order_timeouts']} timeouts), {soak['faults']} random "
            f"faults ({len(soak['unaccounted'])} unaccounted), {soak['lost_frames']} "
            f"link-loss frames (expected {soak['expected_lost']}), "
            f"{soak['failsafe_entries']} failsafe entries, modes {soak['modes']}, loop "
            f"errors {soak['loop_errors']}, plant rc {soak['plant_rc']}, firmware rc "
            f"{soak['firmware_rcs']}. RSS growth after {120:.0f} s warm-up: plant "
            f"{g['plant']:.1f} MB, firmware {g['firmware']:.1f} MB (≈ "
            f"{g['plant'] / soak['soak_minutes'] * 60:.1f} / "
            f"{g['firmware'] / soak['soak_minutes'] * 60:.1f} MB per simulated hour; "
            "target ≤ 1 MB). The 2 h run is "
            "`python -m pytest -m slow tests/reliability/test_soak.py::test_soak_2h` "
            "(its soak.json goes into this report with `--soak-json`).", ""]


def write_markdown(path: Path, pyres: dict, link_rows: list, proc_rows: list,
                   wall_s: float, soak: dict | None = None,
                   soak_2h: dict | None = None) -> None:
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Reliability matrix",
        "",
        f"Regenerated by `python -m subeps.tools.reliability` on {now} ({wall_s:.0f} s wall). "
        "Every "
        "fault and bad input tried, what the design says should happen, and what was measured. "
        "Runs are loopback only (127.0.0.1); SIL runs use suboff70 at 10 kn / 100 m, 20 Hz, "
        "no orders (hold the live state), MAVLink HIL link through `hil/netem.py`, the plant's "
        f"lockstep reply timeout {FAST_REPLY_TIMEOUT_S * 1000:.0f} ms "
        "(`python -m subeps.hil.plant_process --reply-timeout`, default 2 s; the firmware gets the "
        "same value, its lockstep idle timeout is max(2.5 × that, 1 s)). "
        "`up` = plant → firmware (sensor frames), `down` = firmware → plant (actuator frames).",
        "",
        "Documented behaviour being checked: the plant holds the last command for "
        "`STALE_HOLD_S` = 0.5 s without a fresh actuator frame, then planes and rudder go to "
        "zero while rpm and valves keep their last value (`hil/plant_process.py`); the firmware "
        "enters its safe state (planes 0, slow ahead) when no valid sensor value is newer than "
        "0.5 s (`firmware_py/sensor_limits.toml` `frame.timeout`) and resumes from the live "
        "state (`firmware_py/firmware.py`).",
        "",
    ]
    if pyres:
        lines += ["## Proven by tests (run by the tool through pytest)", "",
                  "| area | fault / bad input | test | outcome | time |", "|---|---|---|---|---|"]
        for area, what, tid in PYTEST_ROWS:
            outcome, secs = pyres.get(tid, ("not run", 0.0))
            lines.append(f"| {area} | {what} | `{tid}` | {outcome} | {secs:.1f} s |")
        lines.append("")
    for title, run, test in ((f"Soak, {(soak or {}).get('expected_steps', 0) / RATE_HZ / 60:.0f} "
                              "simulated minutes", soak, "test_soak_short"),
                             ("Soak, 2 simulated hours", soak_2h, "test_soak_2h")):
        if run:
            lines += soak_section(title, run, test)
    lines += ["## Links through the impairment proxy (measured)", "",
              "| fault | expected | measured |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in link_rows]
    lines += ["", "## Processes (measured)", "", "| fault | expected | measured |",
              "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in proc_rows]
    lines += ["", "## Known gaps (see the measured rows)", "",
              *(f"- {g}" for g in KNOWN_GAPS), ""]
    path.write_text("\n".join(lines))


KNOWN_GAPS = [
    "Lockstep: the firmware's clock is the sensor-frame stream; when that stream stops on the "
    "wire (proxy `up` blackout, plant killed) the firmware waits `lockstep_idle_s` = max(2.5 × "
    "the plant's reply timeout, 1 s) (5 s with the stock 2 s; 1 s here), then ticks on its own "
    "clock with stale sensors and commands the safe state 0.5 s later (sent with the last "
    "answered seq, so a live lockstep plant ignores it: the plant's own 0.5 s hold then planes "
    "zero still protects it); after `LOST_RUN_S` = 5 s more of silence it exits (rc 3). "
    "A 3-frame loss with the stock 2 s reply timeout (6 s of silence) therefore takes the "
    "firmware through the safe state and back (measured row above).",
    "Logs are written as the run goes and flushed once per simulated second (`plant.csv`, "
    "`firmware.csv`; `firmware_summary.json` rewritten atomically at the same cadence): a "
    "`kill -9` loses at most the last simulated second (the `.tlog` and CAN `.log` writers "
    "flush every frame and lose at most the torn last record).",
    "EPS override (firmware_py/override.py, README \"EPS override procedure\"): only over "
    "the signed operator link, arm + confirm within 1-10 s, 600 s then it expires; while "
    "engaged the hard limits (290 m, ±30°, 20 kn) still hold. In-process runs (no GCS link) "
    "treat the scenario's own orders as the local console, i.e. authenticated.",
    "The HIL MAVLink link is unsigned and its firmware end learns its peer from any valid "
    "frame: a third local process can take over the actuator stream.",
    "The first one or two lockstep replies can take longer than a 20–50 ms reply timeout "
    "(first-tick latency), which shows as 1–2 stale steps at t < 0.2 s in the runs above.",
    "Real time: a frame older than (or equal to) the newest one is counted "
    "(`reordered_frames` / `duplicate_frames` in the firmware summary) and not used; without "
    "frames the firmware keeps ticking in its safe state until its clock passes the run's end "
    "+ 1 s (wall-bounded), and resumes if frames return.",
    "Lockstep: a sensor frame with seq <= the last one (duplicate or late reorder) is skipped "
    "and counted (`duplicate_frames`).",
]


def main_matrix(args: argparse.Namespace) -> int:
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="subeps_rel_") as d:
        tmp = Path(d)
        pyres = {} if args.quick else run_pytest([r[2] for r in PYTEST_ROWS], tmp)
        soak = None
        for f in sorted((tmp / "pytest").glob("**/soak.json")):
            soak = json.loads(f.read_text())
        soak_2h = json.loads(Path(args.soak_json).read_text()) if args.soak_json else None
        link_rows = []
        for i, (name, expected, kw) in enumerate(link_cases()):
            print(f"[{i + 1}] {name}", flush=True)
            try:
                m = run_link_case(name, kw, tmp, i)
                link_rows.append((name, expected, describe_link(m)))
            except Exception as e:  # noqa: BLE001 - a broken run is a measured outcome too
                link_rows.append((name, expected, f"run failed: {type(e).__name__}: {e}"))
        print("[processes]", flush=True)
        try:
            proc_rows = run_process_cases(tmp)
        except Exception as e:  # noqa: BLE001
            proc_rows = [("process kills", "", f"run failed: {type(e).__name__}: {e}")]
    write_markdown(Path(args.out), pyres, link_rows, proc_rows, time.monotonic() - start,
                   soak, soak_2h)
    print(f"wrote {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="python -m subeps.tools.reliability", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(ROOT / "RELIABILITY.md"))
    p.add_argument("--quick", action="store_true", help="skip the pytest items")
    p.add_argument("--soak-json", help="soak.json of a test_soak_2h run to report as well")
    return main_matrix(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
