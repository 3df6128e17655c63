"""MAVLink ``.tlog`` writer, called by links outside any control tick.

The layout is the one QGroundControl, MAVProxy and ``mavlogdump.py`` read: for every frame an
8-byte big-endian UNIX timestamp in microseconds followed by the raw MAVLink frame bytes.
pymavlink's ``setup_logfile`` writes nothing on UDP connections, hence this writer. Frames are
flushed to the OS every ``flush_every`` writes so a killed process leaves a readable log (a
torn last record is skipped by readers).
"""

from __future__ import annotations

import os
import struct
import sys
import time
from pathlib import Path

from subeps.hil.links.base import Closing

_STAMP = struct.Struct(">Q")
DIALECT_NAME = "subeps_dialect"


def register_dialect() -> str:
    """Make the subeps dialect known to pymavlink as ``pymavlink.dialects.v20.subeps_dialect``.

    After this, ``mavutil.set_dialect("subeps_dialect")`` and ``mavlogdump.py --dialect
    subeps_dialect`` (run in this process, e.g. via runpy) decode the SUBEPS_* messages too;
    without it they read standard messages and show ours as ``UNKNOWN_<id>``.
    """
    import pymavlink.dialects.v20 as v20

    from subeps.hil.icd.generated import subeps_dialect

    os.environ.setdefault("MAVLINK20", "1")
    sys.modules[f"{v20.__name__}.{DIALECT_NAME}"] = subeps_dialect
    setattr(v20, DIALECT_NAME, subeps_dialect)
    return DIALECT_NAME


class TlogWriter(Closing):
    """Append timestamped MAVLink frames to a ``.tlog`` file."""

    def __init__(self, path: str | Path, flush_every: int = 1, append: bool = False) -> None:
        if flush_every < 1:
            raise ValueError("flush_every must be >= 1")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "ab" if append else "wb")  # noqa: SIM115 - held open
        self._flush_every = flush_every
        self._unflushed = 0
        self.frames = 0

    def write(self, frame: bytes, time_usec: int | None = None) -> None:
        """Record one frame, stamped with ``time_usec`` (default: wall clock now)."""
        stamp = time.time_ns() // 1000 if time_usec is None else time_usec
        self._file.write(_STAMP.pack(stamp) + frame)
        self.frames += 1
        self._unflushed += 1
        if self._unflushed >= self._flush_every:
            self._file.flush()
            self._unflushed = 0

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            self._file.close()

