"""ICD messages over CAN: any python-can bus + the cantools codec built from ``subeps.dbc``.

Buses: ``virtual`` (python-can, one process), ``socketcan`` on ``vcan0`` where the kernel has
it, and ``subeps_loopback`` (:mod:`hil.links.can_loopback`, several processes over TCP on
127.0.0.1). Bus errors never escape ``send``/``recv``: they are counted as ``tx_error`` /
``rx_error`` so the firmware loop can fail safe on counts.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import can

from subeps.hil.icd.can_codec import CanCodec
from subeps.hil.icd.messages import IcdMessage
from subeps.hil.links.base import Link
from subeps.hil.links.can_log import CanLogWriter
from subeps.hil.links.can_loopback import LoopbackBus

LOOPBACK_INTERFACE = "subeps_loopback"


def vcan_available(channel: str = "vcan0") -> bool:
    """True if a SocketCAN interface ``channel`` exists and python-can can open it."""
    if not Path("/sys/class/net", channel).exists():
        return False
    try:
        can.Bus(interface="socketcan", channel=channel).shutdown()
    except (OSError, can.CanError):
        return False
    return True


def open_bus(interface: str, channel: str, **kwargs: Any) -> can.BusABC:
    """A python-can bus; ``subeps_loopback`` works before its entry point is installed."""
    if interface == LOOPBACK_INTERFACE:
        return LoopbackBus(channel, **kwargs)
    return can.Bus(interface=interface, channel=channel, **kwargs)


class CanLink(Link):
    """Send and receive ICD messages as DBC frames on ``bus`` (owned: shut down on close)."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: CanCodec | None = None,
        log: str | Path | CanLogWriter | None = None,
    ) -> None:
        super().__init__()
        self.bus = bus
        self.codec = codec or CanCodec()
        self.stats.rejected = self.codec.rejected
        self._owns_log = not isinstance(log, CanLogWriter)
        self.log = CanLogWriter(log) if isinstance(log, str | Path) else log
        self._log_queue: list[can.Message] = []

    @classmethod
    def open(
        cls,
        interface: str = "virtual",
        channel: str = "subeps",
        log: str | Path | CanLogWriter | None = None,
        **kwargs: Any,
    ) -> CanLink:
        """Open a bus by python-can interface name and wrap it."""
        return cls(open_bus(interface, channel, **kwargs), log=log)

    # Log frames are queued on the hot path and written once the frames that matter have left
    # or before the link waits (after a send, before a blocking read, every LOG_BATCH frames
    # and on close), so logging costs no latency: it runs while the peer computes.
    LOG_BATCH = 256

    def send(self, msg: IcdMessage) -> None:
        frames = self.codec.encode(msg)
        if self.log is not None:
            stamp = time.time()  # the stamp on the wire record and in the log
            for frame in frames:
                frame.timestamp = stamp
        send_many = getattr(self.bus, "send_many", None)
        if send_many is not None:  # all frames of the message in one write, same frames
            try:
                send_many(frames)
            except can.CanError:
                self.stats.rejected["tx_error"] += 1
                self.flush_log()
                return
            sent = frames
        else:
            sent = []
            for frame in frames:
                try:
                    self.bus.send(frame)
                except can.CanError:
                    self.stats.rejected["tx_error"] += 1
                    break
                sent.append(frame)
        self.stats.tx_frames += len(sent)
        if self.log is not None:
            for frame in sent:
                frame.is_rx = False
            self._log_queue.extend(sent)
            self.flush_log()
        if len(sent) == len(frames):
            self.stats.tx += 1

    def _poll(self, timeout_s: float) -> bool:
        """Read one frame (waiting up to ``timeout_s``) plus every frame the bus holds already."""
        try:
            frame = self.bus.recv(0.0)
            if frame is None and timeout_s > 0:
                self.flush_log()  # nothing to do until input comes: write the log now
                frame = self.bus.recv(timeout_s)
        except can.CanError:
            self.stats.rejected["rx_error"] += 1
            return False
        if frame is None:
            return False
        self._take(frame)
        take_buffered = getattr(self.bus, "take_buffered", None)
        if take_buffered is not None:
            for frame in take_buffered():
                self._take(frame)
        if len(self._log_queue) >= self.LOG_BATCH:
            self.flush_log()
        return True

    def _take(self, frame: can.Message) -> None:
        self.stats.rx_frames += 1
        if self.log is not None:
            self._log_queue.append(frame)
        decoded = self.codec.decode(frame)
        if decoded is not None:
            self._pending.append(decoded)

    def flush_log(self) -> None:
        """Write the queued log frames (in bus order) to the log."""
        if self.log is None or not self._log_queue:
            return
        queue, self._log_queue = self._log_queue, []
        for frame in queue:
            self.log.write(frame)

    def close(self) -> None:
        if not self._closed:
            self.flush_log()
            self.bus.shutdown()
            if self.log is not None and self._owns_log:
                self.log.close()
        super().close()
