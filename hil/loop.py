"""The closed loop in one process: the plant and the firmware in lockstep, tick by tick.

``run(scenario)`` flies a :class:`~subeps.hil.scenario.Scenario` with the plant of
:mod:`subeps.hil.plant` (boat, sensor suite, the scenario's faults) and the firmware of
:mod:`subeps.firmware_py.firmware`, and returns a :class:`RunRecord`: the plant's truth and the
firmware's own log, one row per tick, as typed (structured) arrays with named fields. The
processes over MAVLink or CAN are the reference path; this is the loop the campaign,
``subeps sil --link inproc``, the firmware tests and the reliability runs fly.

Step k (time ``time_usec(k)``): the plant measures, the firmware ticks on the frame (the whole
frame invalid during a link loss, a measurement group NaN where a channel dropped out, as the
ICD's validity rule has it), the plant takes the commands (or holds the last ones while the
link is lost) and integrates one RK4 step. Between the scenario's events (orders, fault
starts and ends) the steps run in one compiled call: a tick of plant + sensors + firmware +
logging costs tens of µs.

``wire="mavlink"`` or ``"can"`` instead passes every frame through that link's real codec in
Python (encode → bytes → decode), as the processes do: slow, and the trajectories are then
the processes' in lockstep, bit for bit.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numba as nb
import numpy as np

from subeps.hil.scenario import EPS_OVERRIDE_REQUESTS, Scenario

WIRES = ("none", "mavlink", "can")


@dataclass
class RunRecord:
    """One closed-loop run: the plant's truth and the firmware's log, row k = tick k.

    ``truth`` has ``t_s``, every plant state (``vehicle.state_names``: ``u_mps`` … ``z_m`` …
    ``theta_rad`` …), every plant input as applied (``stern_plane_cmd_rad`` …, faults
    included) and ``stale`` (1 where no actuator command reached the plant). ``log`` is the
    firmware's own row of each tick (:data:`subeps.firmware_py.firmware.LOG`). ``events`` are
    the firmware's transitions (mode, casualty, failsafe, override) and the orders it took;
    ``counters`` its counters at the end.
    """

    scenario: Scenario
    truth: np.ndarray
    log: np.ndarray
    events: list[dict] = field(default_factory=list)
    counters: dict = field(default_factory=dict)
    plant_stats: dict = field(default_factory=dict)
    eps_note: str = ""
    wall_s: float = 0.0

    @property
    def t_s(self) -> np.ndarray:
        return self.truth["t_s"]

    @property
    def dt(self) -> float:
        return self.scenario.dt


_ADVANCE: dict[int, object] = {}


def _advance_for(steps):
    """The compiled chunk loop around a vehicle's compiled RK4 stepper (one per model)."""
    key = id(steps)
    if key in _ADVANCE:
        return _ADVANCE[key]
    from subeps.firmware_py.firmware import log_row, tick
    from subeps.sim.sensors import measure

    @nb.njit(nogil=True, error_model="numpy")
    def advance(k0, k1, rate_hz, dt, x, u, pp, work, seed, src, sigma, bias, extra, stuck,
                dropout, last, tanks, air0, env, out, valid, gauges, group_bit, all_bits, lost,
                cmd_index, last_cmd, last_cmd_t, hold_s, n_surfaces, S, P, frame, truth, log):
        ns = x.shape[0]
        ni = u.shape[0]
        for k in range(k0, k1):
            t = round(k * 1e6 / rate_hz) * 1e-6
            measure(x, k, seed, src, sigma, bias, extra, stuck, dropout, last, tanks, air0,
                    env, out, valid, gauges)
            if lost:
                for c in range(frame.shape[0]):
                    frame[c] = math.nan
            else:
                bits = all_bits
                for c in range(frame.shape[0]):
                    if valid[c] == 0 or not abs(out[c]) < math.inf:
                        bits &= ~group_bit[c]
                for c in range(frame.shape[0]):
                    frame[c] = out[c] if bits & group_bit[c] else math.nan
            tick(S, P, frame, t, t)
            cmd = S[0].cmd
            if lost:
                if t - last_cmd_t[0] > hold_s:
                    for i in range(n_surfaces):
                        last_cmd[i] = 0.0
            else:
                for i in range(last_cmd.shape[0]):
                    last_cmd[i] = cmd[i]
                last_cmd_t[0] = t
            for i in range(last_cmd.shape[0]):
                u[cmd_index[i]] = last_cmd[i]
            row = truth[k]
            row[0] = t
            for i in range(ns):
                row[1 + i] = x[i]
            for i in range(ni):
                row[1 + ns + i] = u[i]
            ng = gauges.shape[0]
            for i in range(ng):
                row[1 + ns + ni + i] = gauges[i]
            row[1 + ns + ni + ng] = 1.0 if lost else 0.0
            log_row(S, log[k], t)
            steps(x, u, pp, dt, 1, work)

    _ADVANCE[key] = advance
    return advance


def _apply_order(fw, o, t: float, events: list[dict]) -> None:
    fw.set_orders(o.depth_m, o.speed_kn, o.heading_deg, o.pitch_deg)
    events.append({"t_s": t, "order": {k: v for k, v in (
        ("depth_m", o.depth_m), ("speed_kn", o.speed_kn), ("heading_deg", o.heading_deg),
        ("pitch_deg", o.pitch_deg)) if math.isfinite(v)}})
    kind = EPS_OVERRIDE_REQUESTS.get(o.eps_override, 0)
    if kind:
        result, text = fw.request_override(kind, t, True)     # the local console
        events.append({"t_s": t, "eps_override": text, "result": result,
                       "authenticated": True})
    if getattr(o, "acknowledge", False):
        ok, text = fw.acknowledge(t)
        events.append({"t_s": t, "acknowledge": text, "accepted": ok})


def transitions(log: np.ndarray) -> list[dict]:
    """The firmware's mode, casualty and failsafe changes in a log (the events a run emits)."""
    from subeps.firmware_py.signals import Casualty, Mode, failsafe_names

    out: list[dict] = []
    if len(log) == 0:
        return out
    for name, enum in (("mode", Mode), ("casualty", Casualty), ("failsafe", None)):
        col = log[name]
        idx = np.flatnonzero(np.diff(col) != 0) + 1
        for i in idx:
            v = int(col[i])
            out.append({"t_s": float(log["t_s"][i]),
                        name: enum(v).name if enum is not None else failsafe_names(v)})
    out.sort(key=lambda e: e["t_s"])
    return out


def run(sc: Scenario, out: Path | None = None, wire: str = "none", firmware=None) -> RunRecord:
    """Fly ``sc`` in this process; with ``out``, also write the logs the processes write.
    ``firmware``: a :class:`~subeps.firmware_py.firmware.Firmware` to fly instead of the
    scenario's (an identification flight with some detector switched off, say)."""
    from subeps.firmware_py.firmware import LOG, Firmware
    from subeps.hil.plant import N_SURFACES, STALE_HOLD_S, Plant, truth_dtype
    from subeps.hil.records import write_run

    if wire not in WIRES:
        raise ValueError(f"wire {wire!r}: expected one of {', '.join(WIRES)}")
    start = time.monotonic()
    plant = Plant(sc)
    fw = Firmware(sc.vehicle, sc.rate_hz, eps=sc.eps) if firmware is None else firmware
    n = sc.steps
    truth = np.zeros(n, dtype=truth_dtype(plant.v))
    t2 = truth.view(np.float64).reshape(n, -1)
    log = np.zeros(n, dtype=LOG.dtype)
    events: list[dict] = []
    order_steps: dict[int, list] = {}
    for o in sc.orders:
        order_steps.setdefault(plant.first_step_at(o.t_s), []).append(o)
    bounds = sorted({0, n, *[k for k in plant.event_steps() if k < n],
                     *[k for k in order_steps if k < n]})
    error = ""
    k_done = 0
    try:
        if wire == "none":
            k_done = _run_compiled(plant, fw, order_steps, bounds, t2, log, events,
                                   STALE_HOLD_S, N_SURFACES)
        else:
            k_done = _run_wire(plant, fw, wire, order_steps, t2, log, events)
    except Exception as e:  # noqa: BLE001 - reported in plant_stats, the record is kept
        error = f"{type(e).__name__}: {e}"
    truth, log = truth[:k_done], log[:k_done]
    events = sorted(events + transitions(log), key=lambda e: e["t_s"])
    wall = time.monotonic() - start
    stats = {"steps": int(k_done), "stale_steps": int(truth["stale"].sum()),
             "lost_frames": int(truth["stale"].sum()) if wire == "none" else plant.lost_frames,
             "wall_s": wall, "error": error,
             "realtime_factor": k_done * sc.dt / wall if wall > 0 else math.inf}
    rec = RunRecord(sc, truth, log, events, fw.counters(), stats,
                    fw.eps_note, wall)
    if out is not None:
        write_run(rec, Path(out))
    return rec


def _run_compiled(plant, fw, order_steps, bounds, t2, log, events, hold_s, n_surfaces) -> int:
    from subeps.firmware_py.signals import N_SENSOR, SensorValid

    v, sn = plant.v, plant.sensors
    advance = _advance_for(v.integrator.steps)
    work = np.empty_like(v._work)
    frame = np.full(N_SENSOR, math.nan)
    k = 0
    for k0, k1 in zip(bounds, bounds[1:], strict=False):
        t0 = plant.time_s(k0)
        for o in order_steps.get(k0, ()):
            _apply_order(fw, o, t0, events)
        plant.apply_faults(t0)
        advance(k0, k1, float(plant.sc.rate_hz), plant.dt, plant.x, plant.u, v.params, work,
                np.uint64(sn.seed), sn.src, sn.sigma, sn.bias, sn.extra, sn.stuck, sn.dropout,
                sn.last, sn.tanks, sn.air0, sn.env, sn.out, sn.valid, sn.gauges, plant.group_bit,
                int(SensorValid.ALL), plant.link_lost(t0), plant.cmd_index, plant.last_cmd,
                plant.last_cmd_t, hold_s, n_surfaces, fw.state, fw.params, frame, t2, log)
        if not np.all(np.isfinite(plant.x)):
            raise FloatingPointError(f"plant state is not finite by t = {plant.time_s(k1):g} s")
        k = k1
    return k


def _run_wire(plant, fw, wire, order_steps, t2, log, events) -> int:
    """Per-step Python loop through the link's codec (the processes' numerics)."""
    from subeps.firmware_py.firmware import log_row
    from subeps.hil.firmware_node import FirmwareIO
    from subeps.hil.links.codec_loop import codec_pair

    to_firmware, to_plant = codec_pair(wire)
    io = FirmwareIO(fw)
    k = 0
    for k in range(plant.sc.steps):
        t = plant.time_s(k)
        for o in order_steps.get(k, ()):
            _apply_order(fw, o, t, events)
        plant.apply_faults(t)
        frame = to_firmware(plant.sensor_frame(k))
        act = io.tick(frame, t, plant.sc.lockstep)
        stale = plant.command(k, to_plant(act))
        t2[k] = plant.truth_row(k, stale).view(np.float64)
        log_row(fw.state, log[k], t)
        plant.step()
    return k + 1


def record_to_json(rec: RunRecord) -> str:
    """The run's counters and events as JSON (the summary's firmware part)."""
    return json.dumps({"counters": rec.counters, "events": rec.events,
                       "plant": rec.plant_stats}, indent=2, default=float)


def record_from_logs(out_dir: Path, sc: Scenario) -> RunRecord:
    """A :class:`RunRecord` from the typed logs a SIL run wrote into ``out_dir``
    (``plant_truth.bin``, ``firmware_log.bin``, ``firmware_summary.json``, ``plant_stats.json``),
    so a run over MAVLink or CAN is judged like one in process, from the same records."""
    from subeps.hil.sil import read_run

    out_dir = Path(out_dir)
    truth, log = read_run(out_dir)
    fpath, spath = out_dir / "firmware_summary.json", out_dir / "plant_stats.json"
    fsum = json.loads(fpath.read_text()) if fpath.exists() else {}
    stats = json.loads(spath.read_text()) if spath.exists() else {}
    counters = dict(fsum.get("counters", {}))
    counters["loop_errors"] = fsum.get("loop_errors", 0)
    return RunRecord(sc, truth, log, list(fsum.get("events", [])), counters, stats,
                     fsum.get("eps", ""), float(stats.get("wall_s", 0.0)))
