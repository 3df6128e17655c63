"""Typed run logs: the plant's truth and the firmware's log as record files, written as it goes.

A record file ``NAME.bin`` holds the raw rows of a numpy structured type, appended as the run
goes; ``NAME.dtype.json`` beside it names the fields and their types. A ``kill -9`` loses at
most the rows not yet flushed, and :func:`read_records` drops a torn last row, so no log is
left unreadable. Summaries and plots read these typed rows, never a formatted table; the CSV
files written next to them (:func:`write_csv`, lossless ``repr`` of every value, header = the
field names) are for people and other tools.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

TRUTH = "plant_truth"
LOG = "firmware_log"


def _descr_path(path: Path) -> Path:
    return path.with_name(path.stem + ".dtype.json")


class RecordWriter:
    """Append rows of ``dtype`` to ``path`` (``.bin``); :meth:`flush` makes them durable."""

    def __init__(self, path: Path, dtype: np.dtype) -> None:
        self.path = Path(path)
        self.dtype = np.dtype(dtype)
        _descr_path(self.path).write_text(json.dumps(
            {"fields": [[n, self.dtype.fields[n][0].str] for n in self.dtype.names],
             "itemsize": self.dtype.itemsize,
             "offsets": [self.dtype.fields[n][1] for n in self.dtype.names]}) + "\n")
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self.rows = 0

    def append(self, rows: np.ndarray) -> None:
        rows = np.ascontiguousarray(rows, dtype=self.dtype)
        self._f.write(rows.tobytes())
        self.rows += rows.size

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def record_dtype(path: Path) -> np.dtype:
    d = json.loads(_descr_path(Path(path)).read_text())
    names = [f[0] for f in d["fields"]]
    return np.dtype({"names": names, "formats": [f[1] for f in d["fields"]],
                     "offsets": d["offsets"], "itemsize": d["itemsize"]})


def read_records(path: Path) -> np.ndarray:
    """The rows of a record file (a torn last row, from a killed writer, is dropped)."""
    path = Path(path)
    dt = record_dtype(path)
    raw = path.read_bytes()
    n = len(raw) // dt.itemsize
    return np.frombuffer(raw[:n * dt.itemsize], dtype=dt).copy()


def write_records(path: Path, rows: np.ndarray) -> None:
    with RecordWriter(path, rows.dtype) as w:
        w.append(rows)


def cell(v) -> str:
    if isinstance(v, float | np.floating):
        return "nan" if math.isnan(v) else repr(float(v))
    return str(v.item() if hasattr(v, "item") else v)


def write_csv(path: Path, rows: np.ndarray) -> None:
    """A CSV of the rows: the field names as header, every value lossless."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(rows.dtype.names)
        for r in rows.tolist():
            w.writerow([cell(v) for v in r])


def write_run(rec, out: Path) -> None:
    """Write a :class:`~subeps.hil.loop.RunRecord` as the processes write their logs."""
    out.mkdir(parents=True, exist_ok=True)
    write_records(out / f"{TRUTH}.bin", rec.truth)
    write_records(out / f"{LOG}.bin", rec.log)
    write_csv(out / "plant.csv", rec.truth)
    write_csv(out / "firmware.csv", rec.log)
    (out / "plant_stats.json").write_text(json.dumps(rec.plant_stats, indent=2) + "\n")
    summary = {"eps": rec.eps_note, "ticks": rec.counters.get("ticks", 0),
               "counters": jsonable(rec.counters), "events": jsonable(rec.events),
               "loop_errors": 0}
    (out / "firmware_summary.json").write_text(json.dumps(summary, indent=2) + "\n")


def jsonable(d):
    if isinstance(d, dict):
        return {k: jsonable(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [jsonable(v) for v in d]
    if isinstance(d, float) and not math.isfinite(d):
        return None
    if isinstance(d, np.generic):
        return jsonable(d.item())
    return d
