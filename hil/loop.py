"""The closed loop in one process: the plant and the firmware in lockstep, tick by tick.

``run(scenario)`` flies a :class:`~subeps.hil.scenario.Scenario` with the plant of
:mod:`subeps.hil.plant_process` (boat, sensors, the scenario's faults) and the firmware of
:mod:`subeps.hil.firmware_process` in this process, and returns a :class:`RunRecord`: the plant's
truth and the firmware's own log, one row per tick, as typed (structured) arrays with named
fields. The processes over MAVLink or CAN are the reference path; this is the loop the campaign,
``subeps sil --link inproc``, the firmware tests and the reliability runs fly.

Step k: the plant applies the faults due, measures and sends sensor frame k; the firmware takes
the orders due and ticks on it; the plant applies actuator frame k and integrates one step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from subeps.hil.scenario import Scenario


@dataclass
class RunRecord:
    """One closed-loop run: the plant's truth and the firmware's log, row k = tick k.

    ``truth`` has ``t_s``, every plant state (``vehicle.state_names``: ``u_mps`` … ``z_m`` …
    ``theta_rad`` …), every plant input as applied (``stern_plane_cmd_rad`` …, faults
    included) and ``stale`` (1 where no actuator frame arrived for the step). ``log`` has the
    firmware's row of the tick: ``t_s``, ``mode``, ``failsafe``, its orders, its commands and
    the EPS status fields (``eps_*``; NaN with the EPS off). ``events`` are the firmware's
    events (mode and failsafe changes, override), ``counters`` its counters at the end.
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


def truth_dtype(vehicle) -> np.dtype:
    """Row layout of :attr:`RunRecord.truth` for ``vehicle``."""
    return np.dtype([("t_s", "f8"), *[(n, "f8") for n in vehicle.state_names],
                     *[(n, "f8") for n in vehicle.input_names], ("stale", "i1")])


def run(sc: Scenario, out: Path | None = None) -> RunRecord:
    """Fly ``sc`` in this process; with ``out``, also write the processes' logs there
    (``plant.csv``, ``plant_stats.json``, ``firmware.csv``, ``firmware_summary.json``)."""
    from subeps.hil.firmware_process import FirmwareNode
    from subeps.hil.links.inproc import inproc_pair
    from subeps.hil.plant_process import Plant, wait_for

    a, b = inproc_pair()
    plant = Plant(sc)
    node = FirmwareNode(sc, b)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        plant.open_log(out / "plant.csv")
        node.open_logs(out)
    n = sc.steps
    truth = np.zeros(n, dtype=truth_dtype(plant.v))
    ns, ni = plant.v.n_state, plant.v.n_input
    rows = np.zeros((n, 1 + ns + ni))
    stale = np.zeros(n, dtype=np.int8)
    log_rows: list[tuple] = []
    start = time.monotonic()
    error = ""
    k = 0
    try:
        for k in range(n):
            plant.apply_faults(k * plant.dt)
            a.send(plant.sensor_frame(k))
            msg = b.recv(0.0)
            if msg is not None:
                node.on_sensor(msg)
            act = wait_for(a, k, 0.0)
            st = plant.command(k, act)
            plant.record(k, st)
            rows[k, 0] = k * plant.dt
            rows[k, 1:1 + ns] = plant.x
            rows[k, 1 + ns:] = plant.u
            stale[k] = st
            if node.last_row is not None:
                log_rows.append(node.last_row)
                node.last_row = None
            plant.step()
    except Exception as e:  # noqa: BLE001 - reported in plant_stats, the record is kept
        error = f"{type(e).__name__}: {e}"
        n = k + 1
    finally:
        plant.close_log()
    wall = time.monotonic() - start
    for i, name in enumerate(truth.dtype.names[:-1]):
        truth[name] = rows[:, i]
    truth["stale"] = stale
    truth = truth[:n]
    head = node.csv_head()
    log = np.zeros(len(log_rows), dtype=[(h, "f8") for h in head])
    for j, h in enumerate(head):
        log[h] = [r[j] for r in log_rows]
    stats = {"steps": plant.n_rows, "stale_steps": plant.stale_steps,
             "lost_frames": plant.lost_frames, "wall_s": wall,
             "realtime_factor": plant.n_rows * plant.dt / wall if wall > 0 else math.inf,
             "error": error, "rejected": {}}
    if out is not None:
        import json

        (out / "plant_stats.json").write_text(json.dumps(stats, indent=2) + "\n")
        node.write(out)
    return RunRecord(sc, truth, log, list(node.events), node.fw.counters(), stats,
                     node.eps_note, wall)


# plant.csv column -> truth field (plant.csv has no other states: they read NaN)
_PLANT_CSV_TRUTH = {"depth_m": "z_m", "pitch_rad": "theta_rad", "roll_rad": "phi_rad",
                    "heading_rad": "psi_rad", "speed_mps": "u_mps"}


def record_from_logs(out_dir: Path, sc: Scenario) -> RunRecord:
    """A :class:`RunRecord` from the logs a SIL run wrote into ``out_dir`` (``plant.csv``,
    ``firmware.csv``, ``firmware_summary.json``, ``plant_stats.json``), so a run over MAVLink
    or CAN is judged like one in process. Truth fields that ``plant.csv`` lacks are NaN; its
    columns carry 6 significant digits."""
    import csv
    import json

    from subeps.sim.vehicle import load_vehicle

    def table(path: Path) -> tuple[list[str], np.ndarray]:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        head, body = rows[0], rows[1:]
        data = np.array([[float(v) if v not in ("", "nan") else math.nan for v in r]
                         for r in body if len(r) == len(head)], dtype=float)
        return head, data.reshape(-1, len(head))

    out_dir = Path(out_dir)
    head, data = table(out_dir / "plant.csv")
    truth = np.zeros(len(data), dtype=truth_dtype(load_vehicle(sc.vehicle)))
    for name in truth.dtype.names:
        if name != "stale":
            truth[name] = math.nan
    for j, h in enumerate(head):
        name = _PLANT_CSV_TRUTH.get(h, h)
        if name in truth.dtype.names:
            truth[name] = data[:, j]
    fhead, fdata = table(out_dir / "firmware.csv")
    log = np.zeros(len(fdata), dtype=[(h, "f8") for h in fhead])
    for j, h in enumerate(fhead):
        log[h] = fdata[:, j]
    fpath = out_dir / "firmware_summary.json"
    fsum = json.loads(fpath.read_text()) if fpath.exists() else {}
    spath = out_dir / "plant_stats.json"
    stats = json.loads(spath.read_text()) if spath.exists() else {}
    counters = dict(fsum.get("counters", {}))
    counters["loop_errors"] = fsum.get("loop_errors", 0)
    return RunRecord(sc, truth, log, list(fsum.get("events", [])), counters, stats,
                     fsum.get("eps", ""), float(stats.get("wall_s", 0.0)))
