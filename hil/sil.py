"""Software in the loop: plant and firmware as separate OS processes, this process the GCS.

``run_sil(scenario, out)`` starts ``python -m subeps.hil.firmware_process`` and ``python -m
hil.plant_process`` (for CAN it also runs the 127.0.0.1 :class:`LoopbackHub`), then acts as the
ground station on the firmware's MAVLink GCS port: it sends every scenario order stamped with
the simulated time it applies from (:func:`stamped_orders`; the firmware queues it and applies
it at that tick), waits for the acknowledgements, starts the plant and reads the telemetry,
whose time is the plant's simulated time. Link ``inproc`` flies :func:`subeps.hil.loop.run`
in this process. Afterwards it writes
``summary.json`` and ``sil.png`` into the out folder next to the processes' logs
(``plant.csv``, ``firmware.csv``, ``firmware.tlog``, ``firmware_can.log``, ``gcs.tlog``).
With ``gcs_signing_key`` in the scenario the GCS signs its orders (MAVLink 2 signing).

``run_processes(..., plant_via=hook)`` routes the plant through a proxy: ``hook(hil_port)``
gets the firmware's HIL port and returns the port the plant should send to (e.g.
:class:`NetemRoute`, a :class:`hil.netem.NetemProxy` in front of the firmware); if the hook has
``report()`` its counters go into the facts / ``summary.json`` as ``proxy``, and its ``stop()``
is called when the run ends. ``run_processes(..., watch=hook)`` lets a test act on the live
run (:class:`SilRun`: kill -9 of either process, a firmware restart, RSS samples).
"""

from __future__ import annotations

import json
import math
import os
import select
import selectors
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from subeps.firmware_py.signals import KNOT_MPS, SoeBoundary
from subeps.hil.scenario import EPS_OVERRIDE_REQUESTS, Scenario

START_TIMEOUT_S = 60.0
ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- processes
def read_line(proc: subprocess.Popen, prefixes: str | tuple[str, ...] = ("READY", "DONE"),
              timeout_s: float = 60.0) -> str:
    """The child's first stdout line starting with one of ``prefixes`` (its READY/DONE
    handshake); RuntimeError if it exits or ``timeout_s`` passes first."""
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stdout, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if sel.select(max(deadline - time.monotonic(), 0.0)):
                line = proc.stdout.readline()
                if not line:
                    break
                if line.startswith(prefixes):
                    return line.strip()
            if proc.poll() is not None:
                break
    raise RuntimeError(f"{proc.args[1:3]}: no {prefixes} line (rc={proc.poll()})")


def _spawn(module: str, args: list[str], log: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", module, *args], stdout=subprocess.PIPE,
                            stderr=open(log, "w"), text=True, env=env, cwd=str(ROOT))  # noqa: SIM115


def _stop(proc: subprocess.Popen | None, timeout_s: float = 5.0) -> None:
    if proc is None:
        return
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5.0)
    for stream in (proc.stdout, proc.stderr):
        if stream:
            stream.close()


class NetemRoute:
    """A ``plant_via`` hook: a NetemProxy (``hil/netem.py``) between the plant and firmware."""

    def __init__(self, up=None, down=None, seed: int = 0, max_run_s: float = 600.0) -> None:
        self.up, self.down, self.seed, self.max_run_s = up, down, seed, max_run_s
        self.proxy = None

    def __call__(self, hil_port: int) -> int:
        from subeps.hil.netem import NetemProxy

        self.proxy = NetemProxy(("127.0.0.1", hil_port), self.up, self.down, self.seed,
                                idle_stop_s=self.max_run_s, max_run_s=self.max_run_s).start()
        return int(self.proxy.listen[1])

    def stop(self) -> None:
        if self.proxy is not None:
            self.proxy.stop()

    def report(self) -> dict:
        return self.proxy.report() if self.proxy is not None else {}


def firmware_args(sc: Scenario) -> list[str]:
    """The firmware process's configuration for a scenario: vehicle, rate, EPS, link, signing
    (the firmware itself knows no scenario)."""
    args = ["--vehicle", sc.vehicle, "--rate", repr(sc.rate_hz), "--eps",
            "on" if sc.eps else "off", "--link", sc.link]
    if sc.signing_key_path is not None:
        args += ["--gcs-signing-key", str(sc.signing_key_path)]
    if not sc.lockstep:
        args.append("--realtime")
    return args


def stamped_orders(sc: Scenario) -> list:
    """The scenario's orders as the ground station sends them: each stamped with the simulated
    time it applies from, so the firmware applies it at exactly that tick."""
    from subeps.hil.icd.messages import OperatorOrder

    return [OperatorOrder(o.depth_m, o.speed_kn, o.heading_deg, o.pitch_deg,
                          EPS_OVERRIDE_REQUESTS[o.eps_override], o.t_s,
                          bool(getattr(o, "acknowledge", False))) for o in sc.orders]


class SilRun:
    """A SIL run in flight: its processes, the ground station's link and the newest simulated
    time it has heard. A ``watch`` hook of :func:`run_processes` gets it after every poll of
    the GCS link (≤ 50 ms of wall time apart) to inject process faults — ``kill -9`` of either
    process, a firmware restart on the same HIL port — or to sample the processes.
    """

    def __init__(self, out: Path, fw_args: list[str], orders: list, signing) -> None:
        self.out = out
        self.fw_args = fw_args
        self.orders = orders
        self.signing = signing
        self.start = time.monotonic()
        self.t_sim = -math.inf            # newest VehicleTelemetry time heard [s]
        self.firmwares: list[subprocess.Popen] = []
        self.plant: subprocess.Popen | None = None
        self.gcs = None
        self.hil_port = 0
        self.plant_ended = False          # the plant said END: its last step is done
        self.plant_killed_at = math.nan   # monotonic time of kill_plant()
        self.firmware_lost_at = math.nan  # ... and when the firmware exited after it

    @property
    def firmware(self) -> subprocess.Popen | None:
        return self.firmwares[-1] if self.firmwares else None

    @property
    def wall_s(self) -> float:
        return time.monotonic() - self.start

    def start_firmware(self, folder: Path, port: int = 0) -> None:
        """Start a firmware process logging to ``folder`` (HIL ``port``; 0: any) and point
        the GCS link at it; the orders not yet due are sent to it, stamped."""
        from subeps.hil.icd.messages import Heartbeat
        from subeps.hil.links.mavlink_udp import MavlinkUdpLink

        folder.mkdir(parents=True, exist_ok=True)
        name = "firmware" if folder == self.out else folder.name
        args = [*self.fw_args, "--out", str(folder)]
        if port:
            args += ["--port", str(port)]
        err = self.out / f"{name}.err"
        fw = _spawn("subeps.hil.firmware_process", args, err)
        self.firmwares.append(fw)
        try:
            line = read_line(fw, timeout_s=START_TIMEOUT_S)
        except RuntimeError as e:
            fw.wait(timeout=5.0)
            raise RuntimeError(f"the firmware did not start (rc={fw.returncode}): "
                               f"{err.read_text()[-2000:].strip()}") from e
        ready = dict(kv.split("=", 1) for kv in line.split()[1:3])
        self.hil_port = int(ready["hil"])
        if self.gcs is not None:
            self.gcs.close()
        self.gcs = MavlinkUdpLink(peer=("127.0.0.1", int(ready["gcs"])), system_id=255,
                                  component_id=190, target=(1, 1), signing=self.signing,
                                  tlog=folder / "gcs.tlog")
        self.gcs.send(Heartbeat(mav_type=6))
        for o in self.orders:
            if not o.apply_at_s <= self.t_sim:
                self.gcs.send(o)

    def kill_firmware(self) -> None:
        """SIGKILL the running firmware (the plant holds, then zeroes, the planes)."""
        _kill(self.firmware)

    def restart_firmware(self, folder: str = "restart") -> None:
        """A new firmware process on the same HIL port, logging to ``out/folder``."""
        self.start_firmware(self.out / folder, self.hil_port)

    def kill_plant(self) -> None:
        """SIGKILL the plant; the firmware is then left to fail safe and exit by itself."""
        _kill(self.plant)
        self.plant_killed_at = time.monotonic()


def _kill(proc: subprocess.Popen | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5.0)


def _plant_said_end(proc: subprocess.Popen) -> bool:
    """Whether the plant has printed ``END`` (its last step is done); never blocks."""
    if proc.stdout is None or proc.stdout.closed:
        return False
    while select.select([proc.stdout], [], [], 0.0)[0]:
        line = proc.stdout.readline()
        if not line:
            return False
        if line.startswith("END"):
            return True
    return False


def run_processes(sc: Scenario, out: Path, timeout_s: float = 300.0,
                  plant_via: Callable[[int], int] | None = None,
                  reply_timeout_s: float | None = None,
                  watch: Callable[[SilRun], None] | None = None) -> dict:
    """Fly ``sc`` over MAVLink or CAN with real processes; returns GCS-side facts.

    The ground station (this process) sends every order stamped with its time and waits for
    the firmware's acknowledgements before the plant starts, so a lockstep run is
    deterministic; when the plant has done its last step (it prints ``END``) the firmware is
    stopped (SIGTERM). ``plant_via``: see the module docstring (MAVLink only).
    ``reply_timeout_s``: the plant's lockstep reply timeout, given to both processes (default:
    the plant's 2 s). ``watch(run)``: called after every poll of the GCS link with the
    :class:`SilRun`; after its ``kill_plant()`` the firmware is not stopped but left to exit
    by itself (within the timeout), and ``firmware_exit_after_plant_kill_s`` is measured.
    """
    from subeps.hil.firmware_process import gcs_signing
    from subeps.hil.icd.messages import (
        BallastStatus,
        CommandAck,
        EpsStatus,
        Heartbeat,
        StatusText,
        VehicleTelemetry,
    )

    hub = None
    texts: list[str] = []
    eps_msgs = 0
    eps_soe: set[tuple[int, int, int]] = set()   # (table id, boundary, samples) of the statuses
    heartbeats = 0
    ballast_msgs = 0
    acks = 0
    min_hp_gcs = math.inf
    timed_out = False
    orders = stamped_orders(sc)
    run = SilRun(out, firmware_args(sc), orders, gcs_signing(sc.signing_key_path))

    def take(msg) -> None:
        nonlocal heartbeats, ballast_msgs, eps_msgs, min_hp_gcs, acks
        if isinstance(msg, StatusText):
            texts.append(msg.text)
        elif isinstance(msg, Heartbeat):
            heartbeats += 1
        elif isinstance(msg, BallastStatus):
            ballast_msgs += 1
            min_hp_gcs = min(min_hp_gcs, msg.hp_air_bar)
        elif isinstance(msg, EpsStatus):
            eps_msgs += 1
            eps_soe.add((msg.soe_table_id, msg.soe_boundary, msg.soe_samples))
        elif isinstance(msg, CommandAck):
            acks += 1
        elif isinstance(msg, VehicleTelemetry):
            run.t_sim = max(run.t_sim, msg.time_usec * 1e-6)

    def poll(timeout: float) -> None:
        msg = run.gcs.recv(timeout)
        while msg is not None:
            take(msg)
            msg = run.gcs.recv(0.0)

    try:
        common = ["--scenario", sc.path, "--link", sc.link]
        if reply_timeout_s is not None:
            common += ["--reply-timeout", str(reply_timeout_s)]
            run.fw_args += ["--reply-timeout", str(reply_timeout_s)]
        if sc.link == "can":
            from subeps.hil.links.can_loopback import LoopbackHub

            hub = LoopbackHub().start()
            common += ["--channel", hub.channel]
            run.fw_args += ["--channel", hub.channel]
        run.start_firmware(out)
        deadline = time.monotonic() + START_TIMEOUT_S
        while acks < len(orders) and time.monotonic() < deadline:
            poll(0.05)
        if acks < len(orders):
            raise RuntimeError(f"the firmware acknowledged {acks} of {len(orders)} orders")
        port = run.hil_port
        if plant_via is not None:
            port = plant_via(port)
        run.plant = plant = _spawn("subeps.hil.plant_process",
                                   [*common, "--port", str(port), "--out", str(out)],
                                   out / "plant.err")
        deadline = run.start + timeout_s
        while plant.poll() is None and time.monotonic() < deadline:
            poll(0.05)
            if not run.plant_ended and _plant_said_end(plant):
                run.plant_ended = True
                if run.firmware.poll() is None:
                    run.firmware.terminate()
            if watch is not None:
                watch(run)
        timed_out = plant.poll() is None
        if timed_out:
            plant.kill()
        _stop(plant)
        fw = run.firmware
        if math.isnan(run.plant_killed_at):
            if fw.poll() is None and not run.plant_ended:
                fw.terminate()
            _stop(fw, 15.0 + sc.duration_s / 120.0)   # it writes firmware.csv (~1 s per 12k rows)
        else:                                 # the firmware is to notice by itself
            while fw.poll() is None and time.monotonic() < deadline:
                poll(0.05)
            if fw.poll() is not None:
                run.firmware_lost_at = time.monotonic()
            else:
                timed_out = True
            _stop(fw, 1.0)
    finally:
        for p in (run.plant, *run.firmwares):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=5.0)
        if run.gcs is not None:
            poll(0.0)
            run.gcs.close()
        if hub is not None:
            hub.stop()
        if plant_via is not None and hasattr(plant_via, "stop"):
            plant_via.stop()
    facts = {"statustexts": texts, "heartbeats": heartbeats, "timed_out": timed_out,
             "wall_s": run.wall_s, "firmware_rc": run.firmwares[0].returncode,
             "firmware_rcs": [p.returncode for p in run.firmwares],
             "plant_rc": run.plant.returncode if run.plant is not None else None,
             "eps_status_msgs": eps_msgs, "ballast_status_msgs": ballast_msgs,
             "eps_soe": [{"table_id": f"{i:08x}", "boundary": _boundary_name(b), "samples": n}
                         for i, b, n in sorted(eps_soe)],
             "order_acks": acks,
             "gcs_min_hp_air_bar": min_hp_gcs if math.isfinite(min_hp_gcs) else None,
             "firmware_exit_after_plant_kill_s": run.firmware_lost_at - run.plant_killed_at}
    if plant_via is not None and hasattr(plant_via, "report"):
        facts["proxy"] = plant_via.report()
    return facts


def run_inproc(sc: Scenario, out: Path) -> dict:
    """Plant and firmware in this process (:func:`subeps.hil.loop.run`), logs written to
    ``out`` as the processes write them (orders straight from the file)."""
    from subeps.hil.loop import run

    rec = run(sc, out)
    return {"statustexts": [], "heartbeats": 0, "timed_out": False, "wall_s": rec.wall_s,
            "firmware_rc": 0, "plant_rc": 1 if rec.plant_stats["error"] else 0}


# ---------------------------------------------------------------- summary
def soe_boundary(vehicle: str):
    """(speed_kn, z_max, z_min, note) from the firmware's SOE table (its default, robust
    boundary; no safe depth: z_max −1, z_min 0), else the limit depth."""
    from subeps.firmware_py.soe_table import DATA_DIR as SOE_DIR
    from subeps.firmware_py.soe_table import load_soe_table

    p = SOE_DIR / f"{vehicle}.json"
    if p.exists():
        t = load_soe_table(vehicle, p)
        zmax = [z if ok else -1.0 for z, ok in zip(t.z_max_m, t.safe, strict=True)]
        zmin = [z if ok else 0.0 for z, ok in zip(t.z_min_m, t.safe, strict=True)]
        return (np.array(t.speed_kn, float), np.array(zmax), np.array(zmin),
                f"SOE {p.name} ({t.boundary}; {t.provenance.summary()})")
    from subeps.sim.vehicle import load_vehicle

    lim = load_vehicle(vehicle).values["limits"]["test_depth_m"]
    return (np.array([0.0, 100.0]), np.array([lim, lim]), np.array([-math.inf, -math.inf]),
            f"no SOE table ({p.relative_to(ROOT)} absent): limit depth {lim:g} m only")


def read_run(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """(plant truth, firmware log) records of a run folder (processes or in-process)."""
    from subeps.hil.records import LOG, TRUTH, read_records

    truth = read_records(out / f"{TRUTH}.bin")
    fpath = out / f"{LOG}.bin"
    log = read_records(fpath) if fpath.exists() else np.zeros(0, dtype=[("t_s", "f8")])
    return truth, log


def _boundary_name(b: int) -> str:
    """The SoeBoundary name of an EPS status's ``soe_boundary`` (its number if unknown)."""
    return SoeBoundary(b).name.lower() if b in iter(SoeBoundary) else str(b)


def summarise(sc: Scenario, out: Path, facts: dict) -> dict:
    """summary.json from the plant's truth, the firmware's log and report, the GCS facts."""
    from subeps.sim.vehicle import load_vehicle

    truth, log = read_run(out)
    pstats = json.loads((out / "plant_stats.json").read_text())
    fpath = out / "firmware_summary.json"
    fsum = json.loads(fpath.read_text()) if fpath.exists() else {}
    t, z = truth["t_s"], truth["z_m"]
    u_kn = truth["u_mps"] / KNOT_MPS
    spd, zmax_tab, zmin_tab, soe_note = soe_boundary(sc.vehicle)
    zmax = np.interp(u_kn, spd, zmax_tab)
    zmin = (np.interp(u_kn, spd, zmin_tab) if np.all(np.isfinite(zmin_tab))
            else np.full_like(z, -np.inf))
    margin = np.minimum(zmax - z, z - zmin)
    outside = margin < 0
    exits = [float(t[i]) for i in range(len(t)) if outside[i] and (i == 0 or not outside[i - 1])]
    events = fsum.get("events", [])
    modes = [e for e in events if "mode" in e]
    casualties = [e for e in events if "casualty" in e]
    water = np.minimum(truth["mbt_fwd_water_frac"], truth["mbt_aft_water_frac"])
    eps_orders = {}
    if len(log) and "eps_depth_limited_m" in log.dtype.names and sc.eps:
        eps_orders = {"max_depth_order_m": float(np.nanmax(log["eps_depth_requested_m"])),
                      "max_depth_after_eps_m": float(np.nanmax(log["eps_depth_limited_m"])),
                      "max_speed_order_kn": float(np.nanmax(log["eps_speed_requested_mps"])
                                                  / KNOT_MPS),
                      "max_speed_after_eps_kn": float(np.nanmax(log["eps_speed_limited_mps"])
                                                      / KNOT_MPS)}
    summary = {
        "scenario": sc.name, "vehicle": sc.vehicle, "link": sc.link, "lockstep": sc.lockstep,
        "eps": fsum.get("eps", "EPS off" if not sc.eps else "unknown"), "seed": sc.seed,
        "duration_s": float(t[-1] + sc.dt) if len(t) else 0.0,
        "max_depth_m": float(z.max()), "min_depth_m": float(z.min()),
        "final_depth_m": float(z[-1]),
        "max_abs_pitch_deg": float(np.degrees(np.abs(truth["theta_rad"]).max())),
        "max_speed_kn": float(u_kn.max()), "min_speed_kn": float(u_kn.min()),
        "limit_depth_m": float(load_vehicle(sc.vehicle).values["limits"]["test_depth_m"]),
        "soe": soe_note, "soe_exits": exits,
        "soe_excursion_s": float(outside.sum() * sc.dt),
        "min_soe_margin_m": float(margin.min()),
        "eps_interventions": (int(log["eps_interventions"][-1])       # the firmware's count
                              if len(log) and "eps_interventions" in log.dtype.names
                              else fsum.get("eps_interventions", 0)),
        "eps_orders": eps_orders,
        "eps_override": [e for e in events if "eps_override" in e or "eps_override_state" in e],
        "failsafes": [e for e in events if "failsafe" in e],
        "modes": modes, "casualties": casualties,
        "jam_recovery": any("JAM" in e["casualty"] for e in casualties),
        "flood_recovery": any(e["casualty"] == "FLOODING" for e in casualties),
        "min_hp_air_bar": float(np.nanmin(truth["hp_air_bar"])),
        "min_mbt_water_frac": float(np.nanmin(water)),
        "ballast_status_msgs": facts.get("ballast_status_msgs", 0),
        "eps_soe": facts.get("eps_soe", []),
        "ticks": fsum.get("ticks", 0), "steps": pstats["steps"],
        "dropped_frames": pstats["stale_steps"], "lost_frames": pstats["lost_frames"],
        "rejected_frames": sum(pstats.get("rejected", {}).values())
        + sum(fsum.get("hil_rejected", {}).values()),
        "orders_received": fsum.get("orders_received", len(sc.orders)),
        "gcs_signing": fsum.get("gcs_signing", False),
        "gcs_rejected": fsum.get("gcs_rejected", {}),
        "firmware_loop_errors": fsum.get("loop_errors", 0),
        "statustexts": facts.get("statustexts", []),
        "gcs_heartbeats": facts.get("heartbeats", 0),
        "plant_error": pstats.get("error", ""),
        "wall_s": facts["wall_s"], "loop_wall_s": pstats["wall_s"],
        "realtime_factor": pstats["realtime_factor"],
        "rtt_us": pstats.get("rtt_us", {}),
        "tick_jitter_us": fsum.get("tick_jitter_us", {}),
        "tick_overruns": fsum.get("tick_overruns", 0),
        "timing_overruns": fsum.get("counters", {}).get("timing_overruns", {}),
        "timed_out": facts.get("timed_out", False),
        "firmware_rc": facts.get("firmware_rc"), "plant_rc": facts.get("plant_rc"),
    }
    if "proxy" in facts:
        summary["proxy"] = facts["proxy"]
    return summary


DETERMINISTIC_KEYS = ("max_depth_m", "min_depth_m", "final_depth_m", "max_abs_pitch_deg",
                      "max_speed_kn", "min_speed_kn", "soe_exits", "soe_excursion_s",
                      "min_soe_margin_m", "eps_interventions", "failsafes", "modes", "ticks",
                      "steps", "dropped_frames", "lost_frames")


def format_table(summary: dict) -> str:
    width = max(len(k) for k in summary)
    lines = []
    for k, v in summary.items():
        if isinstance(v, float):
            v = f"{v:.3f}" if math.isfinite(v) else str(v)
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            v = "; ".join(", ".join(f"{a}={b}" for a, b in e.items()) for e in v)
        lines.append(f"  {k:<{width}}  {v}")
    return "\n".join(lines)


def plot(sc: Scenario, out: Path, path: Path) -> None:
    """Depth (with the SOE boundary at the current speed), pitch, speed and commands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth, fwd = read_run(out)
    has_log = len(fwd) > 0 and "order_depth_m" in fwd.dtype.names
    t = truth["t_s"]
    u_kn = truth["u_mps"] / KNOT_MPS
    spd, zmax_tab, _, note = soe_boundary(sc.vehicle)
    fig, ax = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    ax[0].plot(t, truth["z_m"], label="depth")
    ax[0].plot(t, np.interp(u_kn, spd, zmax_tab), "r--", label=f"deep boundary ({note[:30]})")
    if has_log:
        ax[0].plot(fwd["t_s"], fwd["order_depth_m"], "k:", label="depth order (requested)")
        if sc.eps:
            ax[0].plot(fwd["t_s"], fwd["eps_depth_hi_m"], "g-.", label="EPS depth limit")
            ax[0].plot(fwd["t_s"], fwd["eps_depth_limited_m"], "m-", lw=0.8,
                       label="depth order after EPS")
    ax[0].invert_yaxis()
    ax[0].set_ylabel("depth [m]")
    ax[0].legend(loc="best", fontsize=8)
    ax[1].plot(t, np.degrees(truth["theta_rad"]), label="pitch θ")
    if has_log:
        if np.isfinite(fwd["order_pitch_rad"]).any():
            ax[1].plot(fwd["t_s"], np.degrees(fwd["order_pitch_rad"]), "k:", label="pitch order")
        ax[1].plot(fwd["t_s"], np.degrees(fwd["pitch_cmd_rad"]), "g-.", lw=0.8,
                   label="pitch command flown")
    ax[1].set_ylabel("pitch [deg]")
    ax[1].legend(loc="best", fontsize=8)
    ax[2].plot(t, u_kn, label="speed")
    if has_log:
        ax[2].plot(fwd["t_s"], fwd["order_speed_mps"] / KNOT_MPS, "k:", label="speed order")
        if sc.eps:
            ax[2].plot(fwd["t_s"], fwd["eps_speed_limited_mps"] / KNOT_MPS, "g-.",
                       label="speed order after EPS")
    ax[2].set_ylabel("speed [kn]")
    ax[2].legend(loc="best", fontsize=8)
    ax[3].plot(t, np.degrees(truth["stern_plane_cmd_rad"]), label="stern plane cmd")
    ax[3].plot(t, np.degrees(truth["sail_plane_cmd_rad"]), label="sail plane cmd")
    ax[3].plot(t, np.degrees(truth["stern_plane_rad"]), "--", label="stern plane")
    ax[3].set_ylabel("plane [deg] (+dive)")
    tw = ax[3].twinx()
    tw.plot(t, truth["rpm_cmd"], color="tab:gray", lw=0.8, label="rpm cmd")
    tw.set_ylabel("rpm")
    ax[3].legend(loc="upper left", fontsize=8)
    ax[3].set_xlabel("simulated time [s]")
    fig.suptitle(f"{sc.name}: {sc.link}, {'lockstep' if sc.lockstep else 'real time'}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_sil(sc: Scenario, out: str | Path, timeout_s: float = 300.0,
            make_plot: bool = True, plant_via: Callable[[int], int] | None = None,
            reply_timeout_s: float | None = None) -> dict:
    """Run the scenario, write summary.json (+ sil.png) into ``out`` and return the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("plant.csv", "plant_stats.json", "firmware.csv", "firmware_summary.json",
                  "plant_truth.bin", "firmware_log.bin"):
        (out / stale).unlink(missing_ok=True)
    if sc.link == "inproc":
        facts = run_inproc(sc, out)
    else:
        facts = run_processes(sc, out, timeout_s, plant_via, reply_timeout_s)
    if not (out / "plant_truth.bin").exists():
        err = (out / "plant.err").read_text()[-2000:] if (out / "plant.err").exists() else ""
        raise RuntimeError(f"the plant wrote no trajectory (rc={facts['plant_rc']}): {err}")
    summary = summarise(sc, out, facts)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if make_plot:
        plot(sc, out, out / "sil.png")
    return summary
