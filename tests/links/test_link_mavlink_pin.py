"""A pinned MAVLink UDP link (the HIL link) ignores every sender but its peer, and counts it."""

from __future__ import annotations

import time

from subeps.hil.icd.messages import ActuatorFrame
from subeps.hil.links.mavlink_udp import MavlinkUdpLink


def _frame(seq: int, t_us: int) -> ActuatorFrame:
    return ActuatorFrame(seq=seq, time_usec=t_us, stern_plane_cmd_rad=0.1, sail_plane_cmd_rad=0.0,
                         rudder_cmd_rad=0.0, rpm_cmd=60.0)


def _recv(link, timeout_s=1.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = link.recv(0.05)
        if m is not None:
            return m
    return None


def test_pinned_link_rejects_a_foreign_sender():
    fw = MavlinkUdpLink(system_id=1, pin_peer=True)
    plant = MavlinkUdpLink(peer=fw.address, system_id=2)
    intruder = MavlinkUdpLink(peer=fw.address, system_id=3)
    try:
        plant.send(_frame(1, 1000))
        first = _recv(fw)
        assert first is not None and first.seq == 1
        assert fw.peer == plant.address
        intruder.send(_frame(99, 2000))
        plant.send(_frame(2, 3000))
        got = _recv(fw)
        assert got is not None and got.seq == 2          # the intruder's frame never surfaced
        assert _recv(fw, 0.3) is None
        assert fw.stats.rejected["foreign_sender"] == 1
        assert fw.peer == plant.address                    # still answering the plant
    finally:
        for link in (fw, plant, intruder):
            link.close()


def test_unpinned_link_follows_the_last_sender():
    gcs_side = MavlinkUdpLink(system_id=1)
    a = MavlinkUdpLink(peer=gcs_side.address, system_id=2)
    b = MavlinkUdpLink(peer=gcs_side.address, system_id=3)
    try:
        a.send(_frame(1, 1))
        assert _recv(gcs_side) is not None and gcs_side.peer == a.address
        b.send(_frame(2, 2))
        assert _recv(gcs_side) is not None and gcs_side.peer == b.address
    finally:
        for link in (gcs_side, a, b):
            link.close()
