"""Operator authority over the EPS, as built today.

Signing of the operator link (unsigned / wrong key / replay / forged timestamp rejected and
counted; keys from files) is proven in tests/links/test_icd_mavlink_wire.py and
test_link_mavlink_udp.py::test_signing_required_over_udp. Here: an operator order carrying
``eps_override = RELEASE`` crosses the wire intact but changes nothing in the firmware (the
override is not implemented: limits cannot be switched off by any order), and the EPS keeps
limiting an order beyond the SOE. The day an override procedure exists these tests must be
replaced by ones for it (and for its log entry).
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from firmware_py.firmware import Firmware
from hil.firmware_process import FirmwareNode
from hil.icd.mavlink_codec import MavlinkCodec
from hil.icd.mavlink_wire import MavlinkWire
from hil.icd.messages import EpsOverride, OperatorOrder
from hil.links.inproc import inproc_pair
from hil.plant_process import Plant, wait_for
from hil.scenario import load_scenario
from tools.reliability import scenario_text


def test_override_survives_the_wire() -> None:
    tx, rx = MavlinkWire(255, 190), MavlinkWire(1, 1)
    order = OperatorOrder(400.0, 20.0, float("nan"), float("nan"), int(EpsOverride.RELEASE))
    got = [MavlinkCodec().decode(m) for m in rx.parse(b"".join(tx.pack(
        MavlinkCodec().encode(order))))]
    assert got[0].eps_override == EpsOverride.RELEASE


def fly(tmp_path, override: int) -> tuple[np.ndarray, FirmwareNode]:
    p = tmp_path / f"ovr{override}.toml"
    p.write_text(scenario_text(20.0, seed=2, speed_kn=14.0, depth_m=200.0).replace(
        'link = "mavlink"', 'link = "mavlink"\neps = true'))
    sc = load_scenario(p).with_link("inproc")
    a, b = inproc_pair()
    plant, node = Plant(sc), FirmwareNode(sc, b)
    cmds = []
    for k in range(sc.steps):
        if k == 20:
            node.apply_order(OperatorOrder(400.0, 20.0, float("nan"), float("nan"), override))
        a.send(plant.sensor_frame(k))
        node.on_sensor(b.recv(0.0))
        plant.record(k, plant.command(k, wait_for(a, k, 0.0)))
        plant.step()
        cmds.append(node.fw.cmd.copy())
    return np.array(cmds), node


def test_operator_cannot_release_the_eps_limits(tmp_path) -> None:
    assert "override" not in inspect.signature(Firmware.set_orders).parameters
    plain, n0 = fly(tmp_path, int(EpsOverride.UNCHANGED))
    released, n1 = fly(tmp_path, int(EpsOverride.RELEASE))
    assert np.array_equal(plain, released)            # the override changed nothing
    assert not any("override" in str(e).lower() for e in n1.events)   # and nothing is logged
    if n1.fw.eps is None:                             # EPS data not buildable in this tree
        pytest.skip(f"override ignored; EPS limiting not checked: {n1.eps_note}")
    assert n1.fw.eps.interventions() > 0              # and the EPS limited the 400 m order
    assert n1.fw.eps.interventions() == n0.fw.eps.interventions()


def test_unsigned_hil_udpin_follows_any_sender() -> None:
    """The firmware's HIL end is a ``udpin`` link without signing: it answers whoever last sent
    it a valid frame, so any process on 127.0.0.1 that sends one valid sensor frame takes the
    actuator stream over (documented behaviour of MavlinkUdpLink; measured here as a gap)."""
    from hil.icd.messages import SensorFrame
    from hil.links.mavlink_udp import MavlinkUdpLink

    def frame(k: int) -> SensorFrame:
        nan = float("nan")
        return SensorFrame(k, k * 50_000, *([nan] * 15), valid_flags=0)

    with MavlinkUdpLink(system_id=1) as fw, \
            MavlinkUdpLink(peer=fw.address, system_id=2) as plant, \
            MavlinkUdpLink(peer=fw.address, system_id=77) as intruder:
        plant.send(frame(0))
        assert fw.recv(1.0) is not None and fw.peer == plant.address
        intruder.send(frame(1))
        assert fw.recv(1.0) is not None
        assert fw.peer == intruder.address               # replies now go to the intruder
