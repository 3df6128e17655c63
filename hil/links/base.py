"""Link front end: the one interface the firmware loop and the plant use for any transport.

Like ArduPilot's GCS_MAVLINK / AP_HAL front ends, a :class:`Link` hides its back end behind
``send`` / ``recv`` / ``close`` and a :class:`LinkStats` of counters. ``recv`` never raises on
bad input: broken frames are dropped and counted by reason, so a failsafe can act on counts.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections import Counter, deque
from dataclasses import dataclass, field
from types import TracebackType

from subeps.hil.icd.messages import IcdMessage


class Closing:
    """``with`` support for anything with ``close()``: links and log writers."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()  # type: ignore[attr-defined]


@dataclass
class LinkStats:
    """Counters of one link end. ``tx``/``rx`` count ICD messages, ``*_frames`` wire frames;
    ``rejected`` holds dropped input by reason, ``ignored`` valid frames mapping to nothing."""

    tx: int = 0
    rx: int = 0
    tx_frames: int = 0
    rx_frames: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    ignored: Counter[str] = field(default_factory=Counter)

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class Link(Closing, ABC):
    """Send and receive ICD messages over one transport.

    Back ends implement :meth:`send` and :meth:`_poll`, which waits up to ``timeout_s`` for one
    transport unit (datagram, CAN frame, queue item), decodes it and appends complete ICD
    messages to ``self._pending``; it returns False when nothing arrived in time.
    """

    def __init__(self) -> None:
        self.stats = LinkStats()
        self._pending: deque[IcdMessage] = deque()
        self._closed = False

    @abstractmethod
    def send(self, msg: IcdMessage) -> None:
        """Encode and transmit one ICD message."""

    @abstractmethod
    def _poll(self, timeout_s: float) -> bool:
        """Read at most one transport unit within ``timeout_s``; True if one was read."""

    def recv(self, timeout_s: float = 0.0) -> IcdMessage | None:
        """Next complete ICD message, waiting up to ``timeout_s`` seconds; None on timeout."""
        deadline = time.monotonic() + timeout_s
        while not self._pending:
            remaining = deadline - time.monotonic()
            if not self._poll(max(remaining, 0.0)) or remaining <= 0.0:
                break
        if not self._pending:
            return None
        self.stats.rx += 1
        return self._pending.popleft()

    def drain(self, max_units: int = 100_000) -> list[IcdMessage]:
        """Every complete ICD message available now, without waiting.

        Reads transport units until one read brings nothing (a CAN message spans several
        frames, so an empty ``recv(0.0)`` alone does not mean the link is drained); at most
        ``max_units`` reads, so a transport that keeps erroring cannot hold the caller.
        """
        for _ in range(max_units):
            if not self._poll(0.0):
                break
        msgs = list(self._pending)
        self._pending.clear()
        self.stats.rx += len(msgs)
        return msgs

    def close(self) -> None:
        """Release the transport; idempotent."""
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed

