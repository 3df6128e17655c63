"""The plant process: the 6-DOF boat, its sensors and the scenario's faults, on a link.

Each step k the plant measures (seeded :class:`~sim.sensors.SensorModel`), sends
``SensorFrame(seq=k, time_usec=k·dt)``, and in **lockstep** waits for ``ActuatorFrame`` k
(older frames are discarded) before integrating one RK4 step of dt = 1/rate_hz. In **real time**
it paces steps with ``time.monotonic()`` and uses the newest actuator frame that has arrived.

Stale commands (no actuator frame for step k within the wait, or during a link loss): the last
command is held for up to :data:`STALE_HOLD_S`; after that the planes and rudder go to zero
while shaft rpm and valve commands keep their last value (a blow in progress goes on).

Link loss: for its duration no sensor content reaches the firmware and no command reaches the
plant. In lockstep the firmware's clock is the frame stream, so the plant keeps stamping frames
but sends them with every validity bit cleared (content lost, values NaN) and discards the
replies; the firmware sees stale sensors, the plant stale commands. In real time nothing is sent
during a link loss (the firmware ticks on its own clock and sees its frames go stale).

Ballast: each frame carries the MBT water fraction per group (water volume / tank volume from
:func:`sim.models.submarine.tank_status`) and the HP air pressure (the lower of the two banks, in
bar) with the MBT and HP_AIR validity bits set.

Logs: with a log open (``open_log``, as ``run_plant`` and ``run_inproc`` do) each step's row goes
straight to ``plant.csv`` and the file is flushed once per simulated second
(:data:`FLUSH_EVERY_S`), so a ``kill -9`` loses at most the last second of rows and memory does not
grow with the run; without one (unit tests) the rows stay in ``Plant.rows``.

Timing (``plant_stats.json``): in lockstep ``rtt_us`` is the round trip measured here, from
sending SensorFrame k until ActuatorFrame k arrives (p50 / p99 / max over the run).

Run: ``python -m subeps.hil.plant_process --scenario FILE --link mavlink --port P`` (the
firmware's HIL
port) or ``--link can --channel 127.0.0.1:PORT`` (a :class:`LoopbackHub`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from subeps.hil.icd.messages import ActuatorFrame, SensorFrame, SensorValid
from subeps.hil.links.base import Link
from subeps.hil.scenario import Scenario, load_scenario

STALE_HOLD_S = 0.5
REPLY_TIMEOUT_S = 2.0      # lockstep: wait per actuator frame (the firmware's idle timeout agrees)
FLUSH_EVERY_S = 1.0        # simulated seconds between log flushes

_CHANNEL_GROUP = {"depth_m": SensorValid.DEPTH, "roll_rad": SensorValid.ATTITUDE,
                  "pitch_rad": SensorValid.ATTITUDE, "yaw_rad": SensorValid.ATTITUDE,
                  "p_radps": SensorValid.RATES, "q_radps": SensorValid.RATES,
                  "r_radps": SensorValid.RATES, "speed_mps": SensorValid.SPEED,
                  "stern_plane_rad": SensorValid.STERN_PLANE,
                  "sail_plane_rad": SensorValid.SAIL_PLANE, "rudder_rad": SensorValid.RUDDER,
                  "shaft_rpm": SensorValid.SHAFT}
CMD_NAMES = ("stern_plane_cmd_rad", "sail_plane_cmd_rad", "rudder_cmd_rad", "rpm_cmd",
             "blow_fwd", "blow_aft", "vent_fwd", "vent_aft")
RECORD_FIELDS = ("t_s", "depth_m", "pitch_rad", "roll_rad", "heading_rad", "speed_mps",
                 "stern_plane_rad", "sail_plane_rad", "rudder_rad", "shaft_rpm", *CMD_NAMES,
                 "control_mode", "failsafe_flags", "stale", "mbt_fwd_water_frac",
                 "mbt_aft_water_frac", "hp_air_bar")
PA_PER_BAR = 1e5


class Plant:
    """Boat + sensors + faults for one scenario; no I/O (the loop below owns the link)."""

    def __init__(self, sc: Scenario) -> None:
        from subeps.sim.sensors import SensorFault, SensorModel
        from subeps.sim.trim import trim_level
        from subeps.sim.vehicle import load_vehicle

        self.sc = sc
        self.v = load_vehicle(sc.vehicle)
        trim = trim_level(self.v, sc.speed_kn, sc.depth_m)
        self.x = trim.x.copy()
        self.u = trim.u.copy()
        si, self.ii = self.v.state_index, self.v.input_index
        self.x[si["psi_rad"]] = math.radians(sc.heading_deg)
        self.si = si
        from subeps.hil.scenario import SENSOR_FAULTS

        sensor_faults = [SensorFault(f.channel, SENSOR_FAULTS[f.kind], f.t_s, f.duration_s,
                                     0.0 if math.isnan(f.value) else f.value)
                         for f in sc.faults if f.kind in SENSOR_FAULTS]
        self.sensors = SensorModel(self.v, seed=sc.seed, faults=sensor_faults)
        self.dt = sc.dt
        self.last_cmd = np.array([self.u[self.ii[n]] for n in CMD_NAMES])
        self.last_cmd_t = 0.0
        self.last_mode = 2
        self.last_fs = 0
        self.rows: list[tuple] = []         # only without an open log (unit tests)
        self.n_rows = 0
        self._log = None
        self._csv = None
        self._flush_every = max(1, int(round(FLUSH_EVERY_S * sc.rate_hz)))
        self.stale_steps = 0
        self.lost_frames = 0
        self._applied: set[int] = set()
        self.ballast = (math.nan, math.nan, math.nan)   # fwd / aft water fraction, HP air bar
        first = si["bank_air_kg_fwd"]                       # bank, tank air kg per MBT group
        self._air_slice = slice(first, si["tank_air_kg_aft"] + 1)
        self._ballast_key: tuple | None = None
        self.v.step(self.x.copy(), self.u.copy(), self.dt, 1)   # JIT warm-up before step 0

    def time_usec(self, k: int) -> int:
        return int(round(k * 1e6 / self.sc.rate_hz))

    def link_lost(self, t: float) -> bool:
        return any(f.kind == "link_loss" and f.active(t) for f in self.sc.faults)

    def apply_faults(self, t: float) -> None:
        """Jams and flooding start at their time and persist."""
        for i, f in enumerate(self.sc.faults):
            if i in self._applied or t + 1e-9 < f.t_s:
                continue
            self._applied.add(i)
            if f.kind.endswith("_jam"):
                surface = f.kind[: -len("_jam")]
                self.u[self.ii[f"{surface}_jammed"]] = 1.0
                self.u[self.ii[f"{surface}_jam_rad"]] = math.radians(f.angle_deg)
            elif f.kind == "flooding":
                self.u[self.ii[f"hole_area_m2_{f.compartment}"]] = f.hole_area_m2

    def ballast_state(self) -> tuple[float, float, float]:
        """(fwd MBT water fraction, aft MBT water fraction, HP air bar) of the true state.

        Cached while the bank and tank air masses stay as they were and the tanks hold no air
        (then the tanks are full whatever the depth): the common case costs no model call.
        """
        air = self.x[self._air_slice]
        key = tuple(air.tolist())
        if key == self._ballast_key and not air[1::2].any():
            return self.ballast
        self._ballast_key = key
        from subeps.sim.models.submarine import T_V, tank_status

        tanks = tank_status(self.v.params, self.x, self.u)
        vol = self.v.params[1][:, T_V]
        frac = [float(min(max(st["water_volume_m3"] / vol[i], 0.0), 1.0))
                for i, st in enumerate(tanks)]
        hp = min(st["bank_pressure_pa"] for st in tanks) / PA_PER_BAR
        self.ballast = (frac[0], frac[-1], float(hp))
        return self.ballast

    def sensor_frame(self, k: int) -> SensorFrame:
        t = k * self.dt
        r = self.sensors.measure(t, self.x)
        vals = r.as_dict()
        valid = int(SensorValid.ALL)
        mbt_fwd, mbt_aft, hp_air = self.ballast_state()
        for ch, ok in zip(list(vals), r.valid.tolist(), strict=True):
            if not ok:
                valid &= ~int(_CHANNEL_GROUP[ch])
        x, si = self.x, self.si
        frame = SensorFrame(
            seq=k, time_usec=self.time_usec(k), depth_m=vals["depth_m"],
            roll_rad=vals["roll_rad"], pitch_rad=vals["pitch_rad"],
            yaw_rad=(vals["yaw_rad"] + math.pi) % (2 * math.pi) - math.pi,
            p_radps=vals["p_radps"], q_radps=vals["q_radps"], r_radps=vals["r_radps"],
            speed_mps=vals["speed_mps"], stern_plane_rad=vals["stern_plane_rad"],
            sail_plane_rad=vals["sail_plane_rad"], rudder_rad=vals["rudder_rad"],
            shaft_rpm=vals["shaft_rpm"], mbt_fwd_water_frac=mbt_fwd,
            mbt_aft_water_frac=mbt_aft, hp_air_bar=hp_air, valid_flags=valid,
            v_mps=float(x[si["v_mps"]]), w_mps=float(x[si["w_mps"]]))
        if self.link_lost(t):
            self.lost_frames += 1
            frame = SensorFrame(seq=k, time_usec=frame.time_usec, **{
                n: math.nan for n in ("depth_m", "roll_rad", "pitch_rad", "yaw_rad", "p_radps",
                                      "q_radps", "r_radps", "speed_mps", "stern_plane_rad",
                                      "sail_plane_rad", "rudder_rad", "shaft_rpm",
                                      "mbt_fwd_water_frac", "mbt_aft_water_frac",
                                      "hp_air_bar")}, valid_flags=0)
        return frame

    def command(self, k: int, act: ActuatorFrame | None) -> bool:
        """Apply the actuator frame for step k (None: stale). Returns True when stale."""
        t = k * self.dt
        if act is not None and not self.link_lost(t):
            self.last_cmd[:] = [getattr(act, n) for n in CMD_NAMES]
            self.last_cmd_t = t
            self.last_mode, self.last_fs = act.control_mode, act.failsafe_flags
            stale = False
        else:
            stale = True
            self.stale_steps += 1
            if t - self.last_cmd_t > STALE_HOLD_S:
                self.last_cmd[0:3] = 0.0
        for i, n in enumerate(CMD_NAMES):
            self.u[self.ii[n]] = self.last_cmd[i]
        return stale

    def open_log(self, path: Path) -> None:
        """Write rows to ``path`` as the run goes (header now, flushed each simulated second)."""
        self._log = open(path, "w", newline="")  # noqa: SIM115 - closed by close_log
        self._csv = csv.writer(self._log)
        self._csv.writerow(RECORD_FIELDS)
        self._log.flush()

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = self._csv = None

    def record(self, k: int, stale: bool) -> None:
        x, si = self.x, self.si
        row = (k * self.dt, x[si["z_m"]], x[si["theta_rad"]], x[si["phi_rad"]],
               x[si["psi_rad"]], x[si["u_mps"]], x[si["stern_plane_rad"]],
               x[si["sail_plane_rad"]], x[si["rudder_rad"]], x[si["shaft_rpm"]],
               *self.last_cmd.tolist(), self.last_mode, self.last_fs, int(stale),
               *self.ballast)
        self.n_rows += 1
        if self._csv is None:
            self.rows.append(row)
            return
        self._csv.writerow(_fmt_row(row))
        if self.n_rows % self._flush_every == 0:
            self._log.flush()

    def step(self) -> None:
        self.v.step_inplace(self.x, self.u, self.dt, 1)
        if not np.all(np.isfinite(self.x)):
            raise FloatingPointError("plant state is not finite")

    def write_csv(self, path: Path) -> None:
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(RECORD_FIELDS)
            for row in self.rows:
                w.writerow(_fmt_row(row))


def _fmt_row(row) -> list:
    return [f"{v:.6g}" if isinstance(v, float) else v for v in row]


def wait_for(link: Link, k: int, timeout_s: float) -> ActuatorFrame | None:
    """The actuator frame with seq k, discarding older ones; None after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        msg = link.recv(max(deadline - time.monotonic(), 0.0))
        if msg is None:
            return None
        if isinstance(msg, ActuatorFrame) and msg.seq == k:
            return msg


def newest(link: Link) -> ActuatorFrame | None:
    got = None
    for msg in link.drain():
        if isinstance(msg, ActuatorFrame):
            got = msg
    return got


def percentiles_us(seconds: np.ndarray) -> dict:
    """p50 / p99 / max in µs of the finite entries (NaN for none) and their count."""
    v = seconds[np.isfinite(seconds)] * 1e6
    if v.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan, "n": 0}
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max()), "n": int(v.size)}


def run_plant(sc: Scenario, link: Link, out: Path | None = None,
              reply_timeout_s: float = REPLY_TIMEOUT_S) -> dict:
    """Fly the scenario against a firmware on ``link``; returns the plant's counters."""
    plant = Plant(sc)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        plant.open_log(out / "plant.csv")
    rtt = np.full(sc.steps, np.nan)
    perf = time.perf_counter
    start = time.monotonic()
    error = ""
    k = 0
    try:
        for k in range(sc.steps):
            t = k * plant.dt
            plant.apply_faults(t)
            frame = plant.sensor_frame(k)
            if sc.lockstep:
                t0 = perf()
                link.send(frame)
                act = wait_for(link, k, reply_timeout_s)
                if act is not None:
                    rtt[k] = perf() - t0
            else:
                if not plant.link_lost(t):          # a real link loss: nothing goes out
                    link.send(frame)
                time.sleep(max(start + (k + 1) * plant.dt - time.monotonic(), 0.0))
                act = newest(link)
            stale = plant.command(k, act)
            plant.record(k, stale)
            plant.step()
    except Exception as e:  # noqa: BLE001 - report, do not die silently
        error = f"{type(e).__name__}: {e}"
    finally:
        plant.close_log()
    wall = time.monotonic() - start
    stats = {"steps": plant.n_rows, "stale_steps": plant.stale_steps,
             "lost_frames": plant.lost_frames, "wall_s": wall,
             "realtime_factor": (plant.n_rows * plant.dt / wall) if wall > 0 else math.inf,
             "rtt_us": percentiles_us(rtt),
             "tx": link.stats.tx, "rx": link.stats.rx,
             "rejected": dict(link.stats.rejected), "error": error}
    if out is not None:
        (out / "plant_stats.json").write_text(json.dumps(stats, indent=2) + "\n")
    return stats


def open_link(args: argparse.Namespace) -> Link:
    if args.link == "mavlink":
        from subeps.hil.links.mavlink_udp import MavlinkUdpLink

        return MavlinkUdpLink(peer=("127.0.0.1", args.port), system_id=2, component_id=1,
                              pin_peer=True)
    from subeps.hil.links.can_bus import LOOPBACK_INTERFACE, CanLink

    return CanLink.open(args.interface or LOOPBACK_INTERFACE, args.channel)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="scenario TOML (path or bundled name)")
    p.add_argument("--link", choices=("mavlink", "can"), default=None)
    p.add_argument("--port", type=int, default=14560, help="firmware HIL UDP port (mavlink)")
    p.add_argument("--interface", default="", help="python-can interface (can)")
    p.add_argument("--channel", default="", help="CAN channel, e.g. 127.0.0.1:PORT")
    p.add_argument("--out", default=None, help="folder for plant.csv / plant_stats.json")
    p.add_argument("--realtime", action="store_true", help="pace with the wall clock")
    p.add_argument("--reply-timeout", type=float, default=REPLY_TIMEOUT_S,
                   help="lockstep: seconds to wait for each actuator frame (default %(default)s)")


def run_cli(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario).with_link(args.link)
    if args.realtime:
        from dataclasses import replace

        sc = replace(sc, lockstep=False)
    with open_link(args) as link:
        stats = run_plant(sc, link, Path(args.out) if args.out else None, args.reply_timeout)
    print("DONE " + json.dumps(stats), flush=True)
    return 1 if stats["error"] else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m subeps.hil.plant_process", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return run_cli(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
