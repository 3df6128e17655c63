"""CAN log writer over python-can's formats, called by links outside any control tick.

The format follows the suffix (``can.Logger``): ``.log`` candump -L (CanutilsLogWriter, which
``python -m cantools decode`` reads), ``.asc``, ``.blf`` (BLFWriter), ``.csv``, ``.trc``.
Text formats are flushed to the OS every ``flush_every`` frames so a killed process leaves a
readable log; BLF compresses whole containers and is complete only after :meth:`close`.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

from subeps.hil.links.base import Closing


class CanLogWriter(Closing):
    """Record CAN frames (both directions) to a python-can log file."""

    def __init__(self, path: str | Path, flush_every: int = 1, channel: str = "can0") -> None:
        if flush_every < 1:
            raise ValueError("flush_every must be >= 1")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"channel": channel} if self.path.suffix.lower() == ".log" else {}
        self._writer = can.Logger(self.path, **kwargs)
        self._file = getattr(self._writer, "file", None)
        self._flushable = self.path.suffix.lower() != ".blf" and self._file is not None
        self._flush_every = flush_every
        self._unflushed = 0
        self.frames = 0

    def write(self, frame: can.Message) -> None:
        """Record one frame; a frame without a timestamp is stamped with wall-clock now."""
        if not frame.timestamp:
            frame.timestamp = time.time()
        self._writer.on_message_received(frame)
        self.frames += 1
        self._unflushed += 1
        if self._flushable and self._unflushed >= self._flush_every:
            self._file.flush()  # type: ignore[union-attr]
            self._unflushed = 0

    def close(self) -> None:
        self._writer.stop()

