"""ICD messages over CAN: any python-can bus + the cantools codec built from ``subeps.dbc``.

Buses: ``virtual`` (python-can, one process), ``socketcan`` on ``vcan0`` where the kernel has
it, and ``subeps_loopback`` (:mod:`hil.links.can_loopback`, several processes over TCP on
127.0.0.1). Bus errors never escape ``send``/``recv``: they are counted as ``tx_error`` /
``rx_error`` so the firmware loop can fail safe on counts.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can

from hil.icd.can_codec import CanCodec
from hil.icd.messages import IcdMessage
from hil.links.base import Link
from hil.links.can_log import CanLogWriter
from hil.links.can_loopback import LoopbackBus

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

    def send(self, msg: IcdMessage) -> None:
        for frame in self.codec.encode(msg):
            try:
                self.bus.send(frame)
            except can.CanError:
                self.stats.rejected["tx_error"] += 1
                return
            self.stats.tx_frames += 1
            if self.log is not None:
                frame.is_rx = False
                self.log.write(frame)
        self.stats.tx += 1

    def _poll(self, timeout_s: float) -> bool:
        try:
            frame = self.bus.recv(timeout_s)
        except can.CanError:
            self.stats.rejected["rx_error"] += 1
            return False
        if frame is None:
            return False
        self.stats.rx_frames += 1
        if self.log is not None:
            self.log.write(frame)
        decoded = self.codec.decode(frame)
        if decoded is not None:
            self._pending.append(decoded)
        return True

    def close(self) -> None:
        if not self._closed:
            self.bus.shutdown()
            if self.log is not None and self._owns_log:
                self.log.close()
        super().close()
