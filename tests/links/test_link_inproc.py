"""In-process queue link: same front end, no encoding."""

from __future__ import annotations

import threading
import time

import pytest
from icd_samples import EXAMPLES, actuator, sensor

from subeps.hil.links.inproc import inproc_pair


def test_messages_pass_unchanged_both_ways() -> None:
    plant, firmware = inproc_pair()
    for msg in EXAMPLES:
        plant.send(msg)
        assert firmware.recv(0.1) is msg
    firmware.send(actuator(1))
    assert plant.recv(0.1) == actuator(1)
    assert plant.stats.tx == len(EXAMPLES) and firmware.stats.rx == len(EXAMPLES)


def test_recv_waits_for_a_late_message() -> None:
    plant, firmware = inproc_pair()
    timer = threading.Timer(0.05, plant.send, args=(sensor(3),))
    timer.start()
    t0 = time.monotonic()
    assert firmware.recv(2.0) == sensor(3)
    assert time.monotonic() - t0 < 1.0
    timer.join()
    assert firmware.recv(0.0) is None


def test_closed_link_refuses_to_send() -> None:
    plant, _ = inproc_pair()
    with plant:
        pass
    assert plant.closed
    with pytest.raises(RuntimeError):
        plant.send(sensor(0))
