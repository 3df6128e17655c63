"""In-process link: a pair of queues carrying ICD messages unencoded (tests, one process).

Messages are frozen dataclasses, so handing the same object to the other end is safe.
"""

from __future__ import annotations

import queue

from subeps.hil.icd.messages import IcdMessage
from subeps.hil.links.base import Link


class InprocLink(Link):
    """One end of an in-process link; build both ends with :func:`inproc_pair`."""

    def __init__(self, rx: queue.SimpleQueue[IcdMessage], tx: queue.SimpleQueue[IcdMessage]):
        super().__init__()
        self._rx = rx
        self._tx = tx

    def send(self, msg: IcdMessage) -> None:
        if self._closed:
            raise RuntimeError("link is closed")
        self._tx.put(msg)
        self.stats.tx += 1
        self.stats.tx_frames += 1

    def _poll(self, timeout_s: float) -> bool:
        try:
            msg = self._rx.get(timeout=timeout_s) if timeout_s > 0 else self._rx.get_nowait()
        except queue.Empty:
            return False
        self.stats.rx_frames += 1
        self._pending.append(msg)
        return True


def inproc_pair() -> tuple[InprocLink, InprocLink]:
    """Two connected link ends: what one sends, the other receives."""
    a_to_b: queue.SimpleQueue[IcdMessage] = queue.SimpleQueue()
    b_to_a: queue.SimpleQueue[IcdMessage] = queue.SimpleQueue()
    return InprocLink(b_to_a, a_to_b), InprocLink(a_to_b, b_to_a)
