"""Software in the loop: plant and firmware as separate OS processes, this process the GCS.

``run_sil(scenario, out)`` starts ``python -m subeps.hil.firmware_process`` and ``python -m
hil.plant_process`` (for CAN it also runs the 127.0.0.1 :class:`LoopbackHub`), then acts as the
ground station on the firmware's MAVLink GCS port: it reads the telemetry, whose time is the
plant's simulated time, and sends each scenario order once that time reaches the order's
``t_s`` (the firmware holds the lockstep at that tick until the order is in). Link ``inproc``
runs plant and firmware in this process over queues (fast tests). Afterwards it writes
``summary.json`` and ``sil.png`` into the out folder next to the processes' logs
(``plant.csv``, ``firmware.csv``, ``firmware.tlog``, ``firmware_can.log``, ``gcs.tlog``).
With ``gcs_signing_key`` in the scenario the GCS signs its orders (MAVLink 2 signing).

``run_processes(..., plant_via=hook)`` routes the plant through a proxy: ``hook(hil_port)``
gets the firmware's HIL port and returns the port the plant should send to (e.g.
:class:`NetemRoute`, a :class:`hil.netem.NetemProxy` in front of the firmware); if the hook has
``report()`` its counters go into the facts / ``summary.json`` as ``proxy``, and its ``stop()``
is called when the run ends.
"""

from __future__ import annotations

import json
import math
import os
import selectors
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from subeps.hil.scenario import EPS_OVERRIDE_REQUESTS, Scenario

KNOT = 0.514444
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


def run_processes(sc: Scenario, out: Path, timeout_s: float = 300.0,
                  plant_via: Callable[[int], int] | None = None,
                  reply_timeout_s: float | None = None) -> dict:
    """Fly ``sc`` over MAVLink or CAN with real processes; returns GCS-side facts.

    The ground station (this process) sends every order stamped with its time and waits for
    the firmware's acknowledgements before the plant starts, so a lockstep run is
    deterministic; when the plant is done the firmware is stopped (SIGTERM).
    ``plant_via``: see the module docstring (MAVLink only). ``reply_timeout_s``: the plant's
    lockstep reply timeout, given to both processes (default: the plant's 2 s).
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
    from subeps.hil.links.mavlink_udp import MavlinkUdpLink

    hub = None
    fw = plant = None
    gcs = None
    texts: list[str] = []
    eps_msgs = 0
    heartbeats = 0
    ballast_msgs = 0
    acks = 0
    min_hp_gcs = math.inf
    start = time.monotonic()
    timed_out = False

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
        elif isinstance(msg, CommandAck):
            acks += 1
        elif isinstance(msg, VehicleTelemetry):
            pass

    try:
        common = ["--scenario", sc.path, "--link", sc.link]
        fw_args = firmware_args(sc)
        if reply_timeout_s is not None:
            common += ["--reply-timeout", str(reply_timeout_s)]
            fw_args += ["--reply-timeout", str(reply_timeout_s)]
        if sc.link == "can":
            from subeps.hil.links.can_loopback import LoopbackHub

            hub = LoopbackHub().start()
            common += ["--channel", hub.channel]
            fw_args += ["--channel", hub.channel]
        fw = _spawn("subeps.hil.firmware_process", [*fw_args, "--out", str(out)],
                    out / "firmware.err")
        line = read_line(fw, timeout_s=START_TIMEOUT_S)
        ready = dict(kv.split("=", 1) for kv in line.split()[1:3])
        gcs = MavlinkUdpLink(peer=("127.0.0.1", int(ready["gcs"])), system_id=255,
                             component_id=190, target=(1, 1),
                             signing=gcs_signing(sc.signing_key_path), tlog=out / "gcs.tlog")
        gcs.send(Heartbeat(mav_type=6))
        orders = stamped_orders(sc)
        for o in orders:
            gcs.send(o)
        deadline = time.monotonic() + START_TIMEOUT_S
        while acks < len(orders) and time.monotonic() < deadline:
            msg = gcs.recv(0.05)
            if msg is not None:
                take(msg)
        if acks < len(orders):
            raise RuntimeError(f"the firmware acknowledged {acks} of {len(orders)} orders")
        port = int(ready["hil"])
        if plant_via is not None:
            port = plant_via(port)
        plant = _spawn("subeps.hil.plant_process",
                       [*common, "--port", str(port), "--out", str(out)],
                       out / "plant.err")
        deadline = start + timeout_s
        while plant.poll() is None and time.monotonic() < deadline:
            msg = gcs.recv(0.05)
            while msg is not None:
                take(msg)
                msg = gcs.recv(0.0)
        timed_out = plant.poll() is None
        if timed_out:
            plant.kill()
        _stop(plant)
        if fw.poll() is None:
            fw.terminate()
        _stop(fw, 15.0)
    finally:
        for p in (plant, fw):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=5.0)
        if gcs is not None:
            while True:
                msg = gcs.recv(0.0)
                if msg is None:
                    break
                take(msg)
            gcs.close()
        if hub is not None:
            hub.stop()
        if plant_via is not None and hasattr(plant_via, "stop"):
            plant_via.stop()
    facts = {"statustexts": texts, "heartbeats": heartbeats, "timed_out": timed_out,
             "wall_s": time.monotonic() - start, "firmware_rc": fw.returncode,
             "plant_rc": plant.returncode if plant is not None else None,
             "eps_status_msgs": eps_msgs, "ballast_status_msgs": ballast_msgs,
             "order_acks": acks,
             "gcs_min_hp_air_bar": min_hp_gcs if math.isfinite(min_hp_gcs) else None}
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


def summarise(sc: Scenario, out: Path, facts: dict) -> dict:
    """summary.json from the plant's truth, the firmware's log and report, the GCS facts."""
    from subeps.sim.vehicle import load_vehicle

    truth, log = read_run(out)
    pstats = json.loads((out / "plant_stats.json").read_text())
    fpath = out / "firmware_summary.json"
    fsum = json.loads(fpath.read_text()) if fpath.exists() else {}
    t, z = truth["t_s"], truth["z_m"]
    u_kn = truth["u_mps"] / KNOT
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
                                                  / KNOT),
                      "max_speed_after_eps_kn": float(np.nanmax(log["eps_speed_limited_mps"])
                                                      / KNOT)}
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
        "eps_interventions": fsum.get("eps_interventions", 0),
        "eps_orders": eps_orders,
        "eps_override": [e for e in events if "eps_override" in e or "eps_override_state" in e],
        "failsafes": [e for e in events if "failsafe" in e],
        "modes": modes, "casualties": casualties,
        "jam_recovery": any("JAM" in e["casualty"] for e in casualties),
        "flood_recovery": any(e["casualty"] == "FLOODING" for e in casualties),
        "min_hp_air_bar": float(np.nanmin(truth["hp_air_bar"])),
        "min_mbt_water_frac": float(np.nanmin(water)),
        "ballast_status_msgs": facts.get("ballast_status_msgs", 0),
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
    u_kn = truth["u_mps"] / KNOT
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
        ax[2].plot(fwd["t_s"], fwd["order_speed_mps"] / KNOT, "k:", label="speed order")
        if sc.eps:
            ax[2].plot(fwd["t_s"], fwd["eps_speed_limited_mps"] / KNOT, "g-.",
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
