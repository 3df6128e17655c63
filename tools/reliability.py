"""Reliability matrix: faults and bad input against the SIL, measured; rewrites RELIABILITY.md.

``python -m subeps.tools.reliability`` (about 8 minutes, loopback only):

* runs the tests that prove a row, as the tests declare them (``@pytest.mark.reliability``,
  :mod:`subeps.tools.reliability_rows`): a declaration naming no test is an error, a module that
  fails to import is reported, and each row gets its tests' outcomes and times;
* flies SIL runs with the real processes through :func:`subeps.hil.sil.run_processes` — the one
  process orchestration — with the plant routed through :class:`subeps.hil.sil.NetemRoute`
  (loss, delay, duplication, reordering, blackouts, per direction) and, through its ``watch``
  hook (:class:`Faults`), ``kill -9`` of either process and a firmware restart, measuring from
  the typed logs (``plant_truth.bin``, ``firmware_log.bin``), the firmware's summary and the
  proxy counters what each side did and when;

and writes ``RELIABILITY.md`` (``--out`` for another path, ``--quick`` skips the tests).

The runs use the plant's lockstep reply timeout 0.05 s (the stock 2 s per missing frame makes a
10 %-loss run take minutes); both processes get it, so the firmware's idle timeout agrees.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import random
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from subeps.hil.netem import Impairment
from subeps.hil.records import LOG, TRUTH, read_records

ROOT = Path(__file__).resolve().parents[1]
RATE_HZ = 20.0
FAST_REPLY_TIMEOUT_S = 0.05
RESTART = "restart"        # folder of a restarted firmware's logs, under the run's folder


# ---------------------------------------------------------------- scenario text
def scenario_text(duration_s: float, *, seed: int = 3, lockstep: bool = True,
                  orders: list[dict] | None = None, faults: list[dict] | None = None,
                  depth_m: float = 100.0, speed_kn: float = 10.0, eps: bool = False) -> str:
    """A suboff70 MAVLink scenario file (no orders by default: hold the live state)."""
    lines = ['vehicle = "suboff70"', f"duration_s = {duration_s:.1f}", 'link = "mavlink"',
             f"seed = {seed}", f"lockstep = {'true' if lockstep else 'false'}",
             f"rate_hz = {RATE_HZ}", f"eps = {'true' if eps else 'false'}", "[initial]",
             f"depth_m = {depth_m}", f"speed_kn = {speed_kn}"]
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


def steps_in(t_s: float, duration_s: float, rate_hz: float = RATE_HZ) -> int:
    """Steps of a fault window [t_s, t_s + duration_s): as the plant counts them (an event
    takes effect from the first step at or after its time, hil.plant.TIME_TOL_S)."""
    def first(t: float) -> int:
        return max(0, math.ceil((t - 1e-9) * rate_hz - 1e-9))
    return first(t_s + duration_s) - first(t_s)


# ---------------------------------------------------------------- runs
@dataclass
class Event:
    """At simulated time ``t_s``: ``kill_firmware``, ``restart_firmware`` or ``kill_plant``."""

    t_s: float
    action: str
    done_wall_s: float = math.nan


def rss_mb(pid: int | None) -> float:
    try:
        import psutil

        return psutil.Process(pid).memory_info().rss / 2**20
    except Exception:  # noqa: BLE001 - gone, or psutil missing
        return math.nan


class Faults:
    """A :func:`~subeps.hil.sil.run_processes` ``watch`` hook: fires the process events when
    the run reaches their simulated time and samples both processes' RSS.

    The simulated time is the newest telemetry the GCS heard; with no firmware running there is
    none, and in lockstep the plant then steps once per reply timeout (each step waits that long
    for its missing actuator frame), so the time is carried on at ``dt / reply_timeout`` per
    wall second from the kill.
    """

    def __init__(self, events: list[Event], reply_timeout_s: float,
                 rss_every_s: float = math.inf) -> None:
        self.pending = sorted(events, key=lambda e: e.t_s)
        self.done: list[Event] = []
        self.sim_per_wall = (1.0 / RATE_HZ) / reply_timeout_s
        self.rss_every_s = rss_every_s
        self.rss: list[tuple[float, float, float]] = []    # (t_sim, plant MB, firmware MB)
        self._dead_since: tuple[float, float] | None = None  # (wall, t_sim) of a kill

    def t_sim(self, run) -> float:
        if self._dead_since is None:
            return run.t_sim
        wall0, t0 = self._dead_since
        return max(run.t_sim, t0 + (time.monotonic() - wall0) * self.sim_per_wall)

    def __call__(self, run) -> None:
        t = self.t_sim(run)
        if self.pending and t >= self.pending[0].t_s:
            e = self.pending.pop(0)
            e.done_wall_s = run.wall_s
            if e.action == "kill_firmware":
                run.kill_firmware()
                self._dead_since = (time.monotonic(), t)
            elif e.action == "restart_firmware":
                run.restart_firmware(RESTART)
                run.t_sim = t
                self._dead_since = None
            elif e.action == "kill_plant":
                run.kill_plant()
            else:
                raise ValueError(f"unknown event {e.action!r}")
            self.done.append(e)
        if t - (self.rss[-1][0] if self.rss else -math.inf) >= self.rss_every_s:
            fw = run.firmware
            self.rss.append((t, rss_mb(run.plant.pid if run.plant else None),
                             rss_mb(fw.pid if fw is not None and fw.poll() is None else None)))


@dataclass
class RunResult:
    out: Path
    facts: dict
    events: list[Event]
    rss: list[tuple[float, float, float]] = field(default_factory=list)

    @property
    def plant_rc(self) -> int | None:
        return self.facts["plant_rc"]

    @property
    def firmware_rcs(self) -> list[int | None]:
        return self.facts["firmware_rcs"]

    @property
    def timed_out(self) -> bool:
        return self.facts["timed_out"]

    @property
    def wall_s(self) -> float:
        return self.facts["wall_s"]

    @property
    def netem(self) -> dict:
        return self.facts.get("proxy", {})

    @property
    def firmware_exit_after_plant_kill_s(self) -> float:
        return self.facts["firmware_exit_after_plant_kill_s"]


def run_impaired(text: str, out: Path, up: Impairment | None = None,
                 down: Impairment | None = None, seed: int = 0,
                 events: list[Event] | None = None,
                 reply_timeout_s: float = FAST_REPLY_TIMEOUT_S, timeout_s: float = 120.0,
                 rss_every_s: float = math.inf) -> RunResult:
    """The scenario ``text`` on the real processes (:func:`subeps.hil.sil.run_processes`), the
    plant through a :class:`~subeps.hil.sil.NetemRoute` to the firmware; logs of both in
    ``out`` (a restarted firmware's in ``out/restart``)."""
    from subeps.hil.scenario import load_scenario
    from subeps.hil.sil import NetemRoute, run_processes

    out.mkdir(parents=True, exist_ok=True)
    path = out / "scenario.toml"
    path.write_text(text)
    sc = load_scenario(path)
    hook = Faults(list(events or []), reply_timeout_s, rss_every_s)
    route = NetemRoute(up, down, seed, max_run_s=timeout_s + 30.0)
    facts = run_processes(sc, out, timeout_s, plant_via=route, reply_timeout_s=reply_timeout_s,
                          watch=hook)
    (out / "netem.json").write_text(json.dumps(facts.get("proxy", {}), indent=2, default=str)
                                    + "\n")
    return RunResult(out, facts, hook.done, hook.rss)


# ---------------------------------------------------------------- reading the results
def plant_rows(out: Path) -> np.ndarray:
    """The plant's truth records (every state and applied input by name, ``stale``)."""
    return read_records(out / f"{TRUTH}.bin")


def firmware_rows(folder: Path) -> np.ndarray:
    """The firmware's log records (``mode``, commands, orders, estimates...)."""
    return read_records(folder / f"{LOG}.bin")


def stale_episodes(pl: np.ndarray) -> list[dict]:
    """Runs of stale steps: start time, length, and when the planes went to zero."""
    t, stale = pl["t_s"], pl["stale"] != 0
    stern, sail, rudder = pl["stern_plane_cmd_rad"], pl["sail_plane_cmd_rad"], pl["rudder_cmd_rad"]
    eps, i, n = [], 0, len(t)
    while i < n:
        if stale[i]:
            j = i
            while j < n and stale[j]:
                j += 1
            zero = [k for k in range(i, j) if stern[k] == 0.0 and sail[k] == 0.0
                    and rudder[k] == 0.0]
            held = all(stern[k] == stern[i - 1] for k in range(i, zero[0] if zero else j)) \
                if i > 0 else True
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
    """What is left of each log: records / frames readable, or 'absent'."""
    from pymavlink import mavutil

    from subeps.hil.links.tlog import register_dialect

    res = {}
    names = [f"{TRUTH}.bin", f"{LOG}.bin", "firmware.tlog"]
    if (out / RESTART).exists():
        names += [f"{RESTART}/{LOG}.bin", f"{RESTART}/firmware.tlog"]
    for name in names:
        p = out / name
        if not p.exists():
            res[name] = "absent"
        elif p.suffix == ".bin":
            res[name] = f"{len(read_records(p))} rows"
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


def command_jump_at_resume(pl: np.ndarray, eps: list[dict]) -> dict:
    """Largest per-step command change in the 2 s after the longest stale episode ends, and
    the largest per-step change in normal running before it (from step 10)."""
    res = {"stern_deg": math.nan, "sail_deg": math.nan, "rpm": math.nan,
           "normal_stern_deg": math.nan}
    if not eps:
        return res
    gap = max(eps, key=lambda e: e["steps"])      # the outage (not a startup hiccup)
    end = int(round((gap["t_s"] + gap["steps"] / RATE_HZ) * RATE_HZ))
    first = int(round(gap["t_s"] * RATE_HZ))
    w = slice(max(end - 1, 0), min(end + int(2 * RATE_HZ), len(pl)))
    d = {k: np.abs(np.diff(pl[k][w])) for k in ("stern_plane_cmd_rad", "sail_plane_cmd_rad",
                                                 "rpm_cmd")}
    res["stern_deg"] = float(np.degrees(d["stern_plane_cmd_rad"].max(initial=0)))
    res["sail_deg"] = float(np.degrees(d["sail_plane_cmd_rad"].max(initial=0)))
    res["rpm"] = float(d["rpm_cmd"].max(initial=0))
    if first > 12:
        res["normal_stern_deg"] = float(np.degrees(np.abs(np.diff(
            pl["stern_plane_cmd_rad"][10:first])).max()))
    return res


def final_mode(folder: Path) -> str:
    """The firmware's last log row: mode and plane / rpm commands."""
    from subeps.firmware_py.signals import Mode

    if not (folder / f"{LOG}.bin").exists():
        return "absent"
    fw = firmware_rows(folder)
    if not len(fw):
        return "no rows"
    return (f"{Mode(int(fw['mode'][-1])).name} at t={fw['t_s'][-1]:.2f} s (stern "
            f"{fw['stern_plane_cmd_rad'][-1]:g}, sail {fw['sail_plane_cmd_rad'][-1]:g}, rpm "
            f"{fw['rpm_cmd'][-1]:g})")


# ---------------------------------------------------------------- the tests' rows
class RowsError(RuntimeError):
    """The tests' reliability declarations are wrong (a name matching no test...)."""


def run_tests(tmp: Path, collect_only: bool = False) -> dict:
    """Run (or only collect) the tests that declare rows; their rows and outcomes."""
    path = tmp / "rows.json"
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
           f"--reliability-json={path}", f"--basetemp={tmp / 'pytest'}",
           "--continue-on-collection-errors", "tests"]
    if collect_only:
        cmd.append("--collect-only")
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1800)
    if r.returncode in (3, 4) or not path.exists():
        raise RowsError(f"pytest rc={r.returncode}: {(r.stderr or r.stdout)[-3000:]}")
    return json.loads(path.read_text())


OUTCOME = {"passed": "pass", "failed": "FAIL", "skipped": "skip", "xfail": "xfail",
           "xpass": "XPASS (strict: FAIL)", "error": "ERROR", None: "not run"}


def outcome_text(tests: list[dict]) -> str:
    """'pass', 'pass (4)', 'xfail: <reason>' or a mix like 'pass (1), FAIL (1)'."""
    counts: dict[str, int] = {}
    for t in tests:
        counts[OUTCOME[t["outcome"]]] = counts.get(OUTCOME[t["outcome"]], 0) + 1
    text = ", ".join(f"{k} ({n})" if len(tests) > 1 else k for k, n in counts.items())
    reasons = sorted({t["reason"] for t in tests if t["outcome"] in ("xfail", "skipped", "error")
                      and t["reason"]})
    return text + (": " + "; ".join(reasons) if reasons else "")


def test_ids(tests: list[dict]) -> str:
    """The tests of a row: one id, or the module with how many of its tests."""
    ids = [t["nodeid"] for t in tests]
    if len(ids) == 1:
        return f"`{ids[0]}`"
    base = {i.split("[")[0] for i in ids}
    if len(base) == 1:
        return f"`{base.pop()}` ({len(ids)} cases)"
    mods = {i.split("::")[0] for i in ids}
    if len(mods) == 1:
        return f"`{mods.pop()}` ({len(ids)} tests)"
    return ", ".join(f"`{i}`" for i in ids)


# ---------------------------------------------------------------- the measured matrix
def _fmt(x: float | None, unit: str = "s") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.2f} {unit}"


def link_cases() -> list[tuple[str, str, dict]]:
    """(name, expected, run kwargs) for the impaired-link runs."""
    cases = []
    for p in (0.01, 0.10, 0.50):
        for d in ("up", "down"):
            cases.append((f"lockstep, {p:.0%} loss {d}",
                          "each lost frame = one stale plant step (hold last command); "
                          "no firmware failsafe", {"duration": 20.0, d: Impairment(loss=p)}))
    cases.append(("lockstep, 20 ms ± 10 ms delay both ways",
                  "no stale steps (delay < reply timeout 50 ms)",
                  {"duration": 20.0, "up": Impairment(delay_s=0.01, jitter_s=0.01),
                   "down": Impairment(delay_s=0.01, jitter_s=0.01)}))
    cases.append(("lockstep, 120 ms delay down (> 50 ms reply timeout)",
                  "every reply late: all steps stale, planes zero after 0.5 s",
                  {"duration": 5.0, "down": Impairment(delay_s=0.12)}))
    cases.append(("lockstep, 20 % duplication both ways",
                  "duplicates skipped and counted (plant: not the awaited seq; firmware: seq "
                  "≤ the last): no stale steps, no extra ticks, same trajectory",
                  {"duration": 20.0, "up": Impairment(duplicate=0.2),
                   "down": Impairment(duplicate=0.2)}))
    for label, rt in (("lockstep", True), ("real time", False)):
        cases.append((f"{label}, 20 % reordering both ways",
                      "late frames discarded (plant: wrong seq; firmware: older seq); in "
                      "lockstep one frame is in flight, so a reorder is a ≤ 10 ms hold",
                      {"duration": 20.0 if rt else 10.0, "lockstep": rt,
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
                  "its commands arrive again", {"duration": 20.0,
                                                "down": Impairment(blackouts=((60, 160),))}))
    cases.append(("lockstep with the stock 2 s reply timeout, 3 sensor frames lost in a row "
                  "(t=5 s)", "3 stale steps, then the run goes on",
                  {"duration": 6.0, "reply_timeout_s": 2.0,
                   "up": Impairment(blackouts=((100, 3),))}))
    return cases


ORDERS = [{"t_s": 1.0, "depth_m": 110.0}]      # a 10 m depth change, so commands matter
_REFERENCE: dict[tuple[float, bool], np.ndarray] = {}


def reference(duration: float, lockstep: bool, tmp: Path) -> np.ndarray:
    """The truth of the unimpaired run of the same scenario (lockstep runs are deterministic)."""
    key = (duration, lockstep)
    if key not in _REFERENCE:
        out = tmp / f"ref_{duration:g}_{int(lockstep)}"
        run_impaired(scenario_text(duration, lockstep=lockstep, orders=ORDERS), out,
                     timeout_s=90.0)
        _REFERENCE[key] = plant_rows(out)
    return _REFERENCE[key]


def run_link_case(kw: dict, tmp: Path, i: int) -> dict:
    kw = dict(kw)
    duration, lockstep = kw.pop("duration"), kw.pop("lockstep", True)
    text = scenario_text(duration, lockstep=lockstep, orders=ORDERS)
    r = run_impaired(text, tmp / f"link{i}", seed=i, timeout_s=90.0, **kw)
    pl = plant_rows(r.out)
    ref = reference(duration, lockstep, tmp)
    n = min(len(ref), len(pl))
    ps = json.loads((r.out / "plant_stats.json").read_text())
    fs = fw_summary(r.out)
    eps = stale_episodes(pl)
    zero = [e["planes_zero_after_s"] for e in eps if not math.isnan(e["planes_zero_after_s"])]
    st = r.netem.get("stats", {"up": {}, "down": {}})
    frame = fs.get("counters", {}).get("validator", {}).get("frame", {})
    fs_events = [e for e in fs.get("events", []) if "failsafe" in e]
    return {
        "steps": ps["steps"], "stale_steps": ps["stale_steps"], "episodes": len(eps),
        "longest_stale_s": max((e["steps"] for e in eps), default=0) / RATE_HZ,
        "planes_zero_after_s": min(zero) if zero else math.nan,
        "held_ok": all(e["held_before_zero"] for e in eps),
        "fw_ticks": fs.get("ticks", "absent"), "fw_failsafe_events": len(fs_events),
        "fw_duplicates": fs.get("duplicate_frames", 0), "fw_reordered":
            fs.get("reordered_frames", 0), "fw_time_regressions": frame.get("time_regressions", 0),
        "fw_rc": r.firmware_rcs[0], "plant_rc": r.plant_rc, "plant_error": ps.get("error"),
        "netem_up": st["up"], "netem_down": st["down"], "wall_s": r.wall_s,
        "max_depth_dev_m": float(np.abs(pl["z_m"][:n] - ref["z_m"][:n]).max()),
        "max_pitch_dev_deg": float(np.degrees(np.abs(pl["theta_rad"][:n]
                                                     - ref["theta_rad"][:n]).max())),
        "fw_failsafe_t": [(e["t_s"], ",".join(e["failsafe"]) or "clear") for e in fs_events],
        "fw_modes": [(e["t_s"], e["mode"]) for e in fs.get("events", []) if "mode" in e],
        "final_depth_m": float(pl["z_m"][-1]),
    }


def describe_link(m: dict) -> str:
    bits = [f"{m['steps']} steps, {m['stale_steps']} stale in {m['episodes']} episodes "
            f"(longest {m['longest_stale_s']:.2f} s)"]
    if not math.isnan(m["planes_zero_after_s"]):
        bits.append(f"planes zero {m['planes_zero_after_s']:.2f} s after the first stale step")
    bits.append("held last command before that" if m["held_ok"] else "NOT held")
    bits.append(f"firmware: {m['fw_ticks']} ticks, {m['fw_failsafe_events']} failsafe events, "
                f"{m['fw_duplicates']} duplicate / {m['fw_reordered']} reordered frames "
                f"skipped, {m['fw_time_regressions']} time regressions, rc={m['fw_rc']}")
    net = []
    for d, s in (("up", m["netem_up"]), ("down", m["netem_down"])):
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
    r = run_impaired(scenario_text(20.0), tmp / "killfw", timeout_s=90.0,
                     events=[Event(5.0, "kill_firmware"), Event(8.0, "restart_firmware")])
    pl = plant_rows(r.out)
    eps = stale_episodes(pl)
    jumps = command_jump_at_resume(pl, eps)
    fs2 = fw_summary(r.out / RESTART)
    rows.append(("kill -9 firmware at t≈5 s, restart at t≈8 s (lockstep)",
                 "plant holds 0.5 s then planes zero; restarted firmware resumes from the "
                 "live state without a command jump",
                 f"{len(pl)} steps, firmware rc {r.firmware_rcs}; stale episodes "
                 + ", ".join(f"t={e['t_s']:.2f} s × {e['steps']} steps, planes zero after "
                             f"{_fmt(e['planes_zero_after_s'])}, held before: "
                             f"{e['held_before_zero']}" for e in eps)
                 + f"; restarted firmware ticks {fs2.get('ticks', 'absent')}, first "
                 f"commands after resume: max |Δstern| {jumps['stern_deg']:.2f}°, |Δsail| "
                 f"{jumps['sail_deg']:.2f}°, |Δrpm| {jumps['rpm']:.1f} per step (normal max "
                 f"{jumps['normal_stern_deg']:.2f}°/step); logs: "
                 + ", ".join(f"{k}: {v}" for k, v in readable_logs(r.out).items())))
    r = run_impaired(scenario_text(20.0), tmp / "killplant", timeout_s=60.0,
                     events=[Event(5.0, "kill_plant")])
    fs = fw_summary(r.out)
    rows.append(("kill -9 plant at t≈5 s (lockstep)",
                 "firmware fails safe (planes 0, slow ahead) and exits rc 3 after its idle "
                 "timeout + LOST_RUN_S; logs keep all but ≤ 1 s",
                 f"firmware exits rc={r.firmware_rcs[0]} after "
                 f"{_fmt(r.firmware_exit_after_plant_kill_s)} of silence (idle + LOST_RUN_S) "
                 f"having ticked {fs.get('ticks', '?')} times and raised "
                 f"{len([e for e in fs.get('events', []) if 'failsafe' in e])} failsafe "
                 f"events, {fs.get('lost_ticks', 0)} own-clock ticks with the plant lost, "
                 f"final mode {final_mode(r.out)}; "
                 "logs: " + ", ".join(f"{k}: {v}" for k, v in readable_logs(r.out).items())))
    return rows


# ---------------------------------------------------------------- the report
def _with_minutes(soak: dict) -> dict:
    rss = [x for x in soak["rss"] if x[0] >= 120.0]
    return {**soak, "soak_minutes": max((rss[-1][0] - rss[0][0]) / 60.0, 1e-9) if rss else 1.0}


def soak_section(title: str, soak: dict, test: str) -> list[str]:
    """Markdown lines for one soak run's measured ``soak.json``."""
    soak = {"orders_received": "n/a", "orders_applied": "n/a", **_with_minutes(soak)}
    g = soak["rss_growth_mb"]
    return [f"## {title} (measured by `{test}`)", "",
            f"{soak['expected_steps'] / RATE_HZ / 60:.0f} simulated minutes in "
            f"{soak['wall_s']:.0f} s wall, lockstep: {soak['orders']} random orders "
            f"({soak['orders_received']} received, {soak['orders_applied']} applied, "
            f"{len(soak.get('orders_late', []))} off their tick), {soak['faults']} random "
            f"faults ({len(soak['unaccounted'])} unaccounted), "
            f"{soak['lost_frames']} link-loss frames (expected {soak['expected_lost']}), "
            f"{soak['failsafe_entries']} failsafe entries, modes {soak['modes']}, loop "
            f"errors {soak['loop_errors']}, plant rc {soak['plant_rc']}, firmware rc "
            f"{soak['firmware_rcs']}. RSS growth after {120:.0f} s warm-up: plant "
            f"{g['plant']:.1f} MB, firmware {g['firmware']:.1f} MB (≈ "
            f"{g['plant'] / soak['soak_minutes'] * 60:.1f} / "
            f"{g['firmware'] / soak['soak_minutes'] * 60:.1f} MB per simulated hour; "
            f"target ≤ 1 MB over the run: "
            f"{'met' if max(g.values()) <= 1.0 else 'NOT met'}). The 2 h run is "
            "`python -m pytest -m slow tests/reliability/test_soak.py::test_soak_2h` "
            "(its soak.json goes into this report with `--soak-json`).", ""]


KNOWN_GAPS = [
    "Lockstep: the firmware's clock is the sensor-frame stream; when that stream stops on the "
    "wire (proxy `up` blackout, plant killed) the firmware waits `lockstep_idle_s` = max(2.5 × "
    "the plant's reply timeout, 1 s) (5 s with the stock 2 s; 1 s here), then ticks on its own "
    "clock with stale sensors and commands the safe state 0.5 s later (sent with the last "
    "answered seq, so a live lockstep plant ignores it: the plant's own 0.5 s hold then planes "
    "zero still protects it); after `LOST_RUN_S` = 5 s more of silence it exits (rc 3). "
    "A 3-frame loss with the stock 2 s reply timeout (6 s of silence) therefore takes the "
    "firmware through the safe state and back (measured row above).",
    "Logs are typed records written as the run goes and flushed once per simulated second "
    "(`plant_truth.bin`, `firmware_log.bin`; `firmware_summary.json` rewritten atomically at "
    "the same cadence); `plant.csv` and `firmware.csv` are written from them when a process "
    "ends normally, so a `kill -9` leaves the records (all but at most the last simulated "
    "second) and no CSV. The `.tlog` and CAN `.log` writers flush every frame and lose at "
    "most the torn last record.",
    "EPS override (firmware_py/override.py): only over the signed operator link, arm + confirm "
    "within 1-10 s, 600 s then it expires; while engaged the hard limits (290 m, ±30°, 20 kn) "
    "still hold. In-process runs (no GCS link) treat the scenario's own orders as the local "
    "console, i.e. authenticated.",
    "The firmware answers every order with a COMMAND_ACK naming MAV_CMD_SUBEPS_SET_ORDER, "
    "whatever command it received (a standard GCS sending DO_CHANGE_ALTITUDE cannot match the "
    "acknowledgement to its command; strict xfail in tests/sil/test_ground_station.py).",
    "The HIL MAVLink link is unsigned and its firmware end learns its peer from any valid "
    "frame: a third local process can take over the actuator stream.",
    "The first one or two lockstep replies can take longer than a 20–50 ms reply timeout "
    "(first-tick latency), which shows as 1–2 stale steps at t < 0.2 s in the runs above.",
    "Real time: a frame older than (or equal to) the newest one is counted "
    "(`reordered_frames` / `duplicate_frames` in the firmware summary) and not used; without "
    "frames the firmware keeps ticking in its safe state until it is stopped (the ground "
    "station stops it when the plant reports its last step) or `RT_IDLE_S` = 30 s pass "
    "without any frame (rc 3), and resumes if frames return.",
    "Lockstep: a sensor frame with seq <= the last one (duplicate or late reorder) is skipped "
    "and counted (`duplicate_frames`).",
]


def write_markdown(path: Path, tested: dict, link_rows: list, proc_rows: list, wall_s: float,
                   soak: dict | None = None, soak_2h: dict | None = None) -> None:
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Reliability matrix",
        "",
        f"Regenerated by `python -m subeps.tools.reliability` on {now} ({wall_s:.0f} s wall). "
        "Every fault and bad input tried, what the design says should happen, and what was "
        "measured. Runs are loopback only (127.0.0.1); SIL runs use suboff70 at 10 kn / 100 m, "
        "20 Hz, one 10 m depth order at t = 1 s (stamped by the ground station), the real "
        "processes of `hil.sil.run_processes` with the plant's MAVLink HIL link through "
        "`hil/netem.py`, the plant's lockstep reply timeout "
        f"{FAST_REPLY_TIMEOUT_S * 1000:.0f} ms (`--reply-timeout`, default 2 s; the firmware "
        "gets the same value, its lockstep idle timeout is max(2.5 × that, 1 s)). `up` = plant "
        "→ firmware (sensor frames), `down` = firmware → plant (actuator frames).",
        "",
        "Documented behaviour being checked: the plant holds the last command for "
        "`STALE_HOLD_S` = 0.5 s without a fresh actuator frame, then planes and rudder go to "
        "zero while rpm and valves keep their last value (`hil/plant.py`); the firmware enters "
        "its safe state (planes 0, slow ahead) when no valid sensor value is newer than 0.5 s "
        "(`firmware_py/sensor_limits.toml` `frame.timeout`) and resumes from the live state "
        "(`firmware_py/firmware.py`).",
        "",
    ]
    if tested:
        lines += ["## Proven by tests", "",
                  "Each row is declared on its tests (`@pytest.mark.reliability`, "
                  "`tools/reliability_rows.py`; for tests/firmware in `tests/conftest.py`) and "
                  "run by the tool through pytest.", "",
                  "| area | fault / bad input | expected | test | outcome | time |",
                  "|---|---|---|---|---|---|"]
        for r in tested["rows"]:
            secs = sum(t["duration_s"] for t in r["tests"])
            lines.append(f"| {r['area']} | {r['row']} | {r['expected']} | "
                         f"{test_ids(r['tests'])} | {outcome_text(r['tests'])} | "
                         f"{secs:.1f} s |")
        lines.append("")
        if tested["collection_errors"]:
            lines += ["**Test modules that did not collect** (rows named in tests/conftest.py "
                      "show as ERROR above; rows a module declares itself cannot be read "
                      "until it imports again):", ""]
            lines += [f"- `{m}`: {e}" for m, e in sorted(tested["collection_errors"].items())]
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


def main_matrix(args: argparse.Namespace) -> int:
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="subeps_rel_") as d:
        tmp = Path(d)
        tested = {} if args.quick else run_tests(tmp)
        soak = None
        for f in sorted((tmp / "pytest").glob("**/soak.json")):
            soak = json.loads(f.read_text())
        soak_2h = json.loads(Path(args.soak_json).read_text()) if args.soak_json else None
        link_rows = []
        for i, (name, expected, kw) in enumerate(link_cases()):
            print(f"[{i + 1}] {name}", flush=True)
            try:
                link_rows.append((name, expected, describe_link(run_link_case(kw, tmp, i))))
            except Exception as e:  # noqa: BLE001 - a broken run is a measured outcome too
                link_rows.append((name, expected, f"run failed: {type(e).__name__}: {e}"))
        print("[processes]", flush=True)
        try:
            proc_rows = run_process_cases(tmp)
        except Exception as e:  # noqa: BLE001
            proc_rows = [("process kills", "", f"run failed: {type(e).__name__}: {e}")]
    write_markdown(Path(args.out), tested, link_rows, proc_rows, time.monotonic() - start,
                   soak, soak_2h)
    print(f"wrote {args.out}")
    failed = [r["row"] for r in tested.get("rows", []) for t in r["tests"]
              if t["outcome"] in ("failed", "xpass", "error", None)]
    if failed or tested.get("collection_errors"):
        print(f"rows failing: {failed}; modules not collected: "
              f"{sorted(tested.get('collection_errors', {}))}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="python -m subeps.tools.reliability", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=str(ROOT / "RELIABILITY.md"))
    p.add_argument("--quick", action="store_true", help="skip the tests")
    p.add_argument("--soak-json", help="soak.json of a test_soak_2h run to report as well")
    try:
        return main_matrix(p.parse_args(argv))
    except RowsError as e:
        print(f"reliability: the tests' row declarations are wrong: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
