"""``subeps decode LOG [--out DIR]``: SIL logs to CSV tables and plots.

A MAVLink ``.tlog`` (read with pymavlink's ``mavutil`` and the subeps dialect) becomes one CSV per
message type (``<TYPE>.csv``: ``timestamp_s`` + the message fields) and ``tlog.png``: depth,
pitch and speed against time (depth with the deep SOE boundary at the current speed when the
firmware's table exists, else the limit depth) and the actuator commands of
HIL_ACTUATOR_CONTROLS. A candump ``.log`` (or any python-can log) is decoded with cantools and
``hil/icd/subeps.dbc`` into one CSV per DBC message.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

DBC = Path(__file__).resolve().parents[1] / "hil" / "icd" / "subeps.dbc"


def tlog_tables(path: Path) -> dict[str, list[dict]]:
    """All messages of a .tlog grouped by type, each a dict with ``timestamp_s``."""
    from pymavlink import mavutil

    from subeps.hil.links.tlog import register_dialect

    mavutil.set_dialect(register_dialect())
    conn = mavutil.mavlink_connection(str(path), dialect="subeps_dialect")
    tables: dict[str, list[dict]] = defaultdict(list)
    try:
        while (m := conn.recv_match()) is not None:
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            row = {"timestamp_s": getattr(m, "_timestamp", math.nan),
                   "sysid": m.get_srcSystem(), "compid": m.get_srcComponent()}
            for k, v in m.to_dict().items():
                if k == "mavpackettype":
                    continue
                if isinstance(v, list):
                    for i, x in enumerate(v):
                        row[f"{k}_{i}"] = x
                else:
                    row[k] = v
            tables[kind].append(row)
    finally:
        conn.close()
    return dict(tables)


def can_tables(path: Path) -> dict[str, list[dict]]:
    """Frames of a python-can log decoded with the DBC, grouped by message name."""
    import can
    import cantools

    db = cantools.database.load_file(str(DBC))
    tables: dict[str, list[dict]] = defaultdict(list)
    for frame in can.LogReader(str(path)):
        try:
            msg = db.get_message_by_frame_id(frame.arbitration_id)
            sig = msg.decode(frame.data, decode_choices=False)
        except (KeyError, ValueError, cantools.database.DecodeError):
            tables["UNDECODED"].append({"timestamp_s": frame.timestamp,
                                        "id": frame.arbitration_id, "data": frame.data.hex()})
            continue
        tables[msg.name].append({"timestamp_s": frame.timestamp,
                                 "direction": "rx" if frame.is_rx else "tx", **sig})
    return dict(tables)


def write_tables(tables: dict[str, list[dict]], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, rows in sorted(tables.items()):
        keys: dict[str, None] = {}
        for r in rows:
            keys.update(dict.fromkeys(r))
        p = out / f"{name}.csv"
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(keys))
            w.writeheader()
            w.writerows(rows)
        written.append(p)
    return written


def plot_tlog(tables: dict[str, list[dict]], path: Path, vehicle: str = "suboff70") -> None:
    """Depth/pitch/speed from the firmware's telemetry and sensor frames, plus commands."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from subeps.firmware_py.signals import KNOT_MPS
    from subeps.hil.sil import soe_boundary

    def col(kind: str, key: str) -> tuple[np.ndarray, np.ndarray]:
        rows = tables.get(kind, [])
        return (np.array([r["timestamp_s"] for r in rows]), np.array([r[key] for r in rows]))

    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    t, alt = col("VFR_HUD", "alt")
    t_s, spd = col("VFR_HUD", "airspeed")
    if len(t):
        t0 = t.min()
        sp, zmax, _, note = soe_boundary(vehicle)
        ax[0].plot(t - t0, -alt, label="depth")
        ax[0].plot(t - t0, np.interp(spd / KNOT_MPS, sp, zmax), "r--",
                   label=f"deep boundary ({note[:30]})")
        ax[2].plot(t_s - t0, spd / KNOT_MPS, label="speed")
    else:
        t0 = 0.0
    ta, pitch = col("ATTITUDE", "pitch")
    if len(ta):
        ax[1].plot(ta - t0, np.degrees(pitch), label="pitch")
    tc, stern = col("HIL_ACTUATOR_CONTROLS", "controls_0")
    if len(tc):
        _, sail = col("HIL_ACTUATOR_CONTROLS", "controls_1")
        ax[3].plot(tc - t0, np.degrees(stern), label="stern plane cmd")
        ax[3].plot(tc - t0, np.degrees(sail), label="sail plane cmd")
    ax[0].invert_yaxis()
    for a, lab in zip(ax, ("depth [m]", "pitch [deg]", "speed [kn]", "command [deg]"),
                      strict=True):
        a.set_ylabel(lab)
        if a.lines:
            a.legend(loc="best", fontsize=8)
    ax[3].set_xlabel("log time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def decode(log: str | Path, out: str | Path | None = None, make_plot: bool = True) -> list[Path]:
    """Decode one log into ``out`` (default: ``<log>_decoded``); returns the files written."""
    log = Path(log)
    out = Path(out) if out else log.with_name(log.stem + "_decoded")
    if log.suffix.lower() == ".tlog":
        tables = tlog_tables(log)
        written = write_tables(tables, out)
        if make_plot:
            plot_tlog(tables, out / "tlog.png")
            written.append(out / "tlog.png")
        return written
    return write_tables(can_tables(log), out)


def run(args: argparse.Namespace) -> int:
    try:
        written = decode(args.log, args.out, not args.no_plot)
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for p in written:
        print(f"  wrote {p}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("decode", help="decode a .tlog or CAN .log into CSV and plots",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help=".tlog or candump .log (.asc/.blf also read)")
    p.add_argument("--out", default=None, help="output folder (default <log>_decoded)")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=run)
