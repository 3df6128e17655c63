"""Links between firmware, plant and GCS: one front end (:class:`Link`) over swappable back ends.

Back ends: :mod:`hil.links.mavlink_udp` (MAVLink 2 over UDP), :mod:`hil.links.can_bus`
(CAN through any python-can bus, incl. :mod:`hil.links.can_loopback` across processes) and
:mod:`hil.links.inproc` (queues, one process). Log writers: :mod:`hil.links.tlog`,
:mod:`hil.links.can_log`.
"""

from subeps.hil.links.base import Link, LinkStats

__all__ = ["Link", "LinkStats"]
