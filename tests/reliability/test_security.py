"""Operator authority over the EPS: the override procedure (firmware_py/override.py).

Signing of the operator link (unsigned / wrong key / replay / forged timestamp rejected and
counted; keys from files) is proven in tests/links/test_icd_mavlink_wire.py and
test_link_mavlink_udp.py::test_signing_required_over_udp; over real UDP with the override in
tests/sil/test_signing.py. Here, through the firmware process's order path against the plant:
an override not from the signed link is denied and logged and changes nothing; from it, one
ENGAGE only arms, the confirm engages (soft limits released, hard limits kept), RELEASE
restores, and each step is in the log.
"""

from __future__ import annotations

import numpy as np
import pytest

from subeps.hil.firmware_process import FirmwareNode
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.icd.mavlink_wire import MavlinkWire
from subeps.hil.icd.messages import EpsOverride, OperatorOrder
from subeps.hil.links.inproc import inproc_pair
from subeps.hil.plant_process import Plant, wait_for
from subeps.hil.scenario import load_scenario
from subeps.tools.reliability import scenario_text


def test_override_survives_the_wire() -> None:
    tx, rx = MavlinkWire(255, 190), MavlinkWire(1, 1)
    order = OperatorOrder(400.0, 20.0, float("nan"), float("nan"), int(EpsOverride.RELEASE))
    got = [MavlinkCodec().decode(m) for m in rx.parse(b"".join(tx.pack(
        MavlinkCodec().encode(order))))]
    assert got[0].eps_override == EpsOverride.RELEASE


def fly(tmp_path, requests, authenticated: bool, steps: int | None = None):
    """14 kn at 200 m with the EPS, ordered to 400 m at step 20; ``requests`` maps step →
    SUBEPS_EPS_OVERRIDE value sent with a (repeated) order at that step."""
    p = tmp_path / f"ovr{len(requests)}{authenticated}.toml"
    p.write_text(scenario_text(40.0, seed=2, speed_kn=14.0, depth_m=200.0).replace(
        'link = "mavlink"', 'link = "mavlink"\neps = true'))
    sc = load_scenario(p).with_link("inproc")
    a, b = inproc_pair()
    plant, node = Plant(sc), FirmwareNode(sc, b)
    cmds, results = [], []
    for k in range(steps or sc.steps):
        node._now = k * sc.dt
        if k == 20:
            node.apply_order(OperatorOrder(400.0, 20.0, float("nan"), float("nan")))
        if k in requests:
            results.append(node.apply_order(OperatorOrder(400.0, 20.0, float("nan"),
                                                          float("nan"), requests[k]),
                                            authenticated=authenticated))
        a.send(plant.sensor_frame(k))
        node.on_sensor(b.recv(0.0))
        plant.record(k, plant.command(k, wait_for(a, k, 0.0)))
        plant.step()
        cmds.append(node.fw.cmd.copy())
    return np.array(cmds), node, results


ENGAGE, RELEASE = int(EpsOverride.ENGAGE), int(EpsOverride.RELEASE)


def test_override_without_authentication_changes_nothing_and_is_logged(tmp_path) -> None:
    """ENGAGE twice (arm + confirm) but not from the signed link: denied, the commands are the
    same as with no request at all, and both denials are in the log."""
    plain, n0, _ = fly(tmp_path, {}, False)
    tried, n1, results = fly(tmp_path, {40: ENGAGE, 80: ENGAGE}, False)
    if n1.fw.eps is None:
        pytest.skip(f"EPS data not buildable in this tree: {n1.eps_note}")
    assert results == [2, 2]                                  # MAV_RESULT_DENIED
    assert np.array_equal(plain, tried)
    denied = [e for e in n1.events if "eps_override" in e]
    assert len(denied) == 2 and all("denied" in e["eps_override"] for e in denied)
    assert n1.fw.counters()["eps_override"]["denied"] == 2
    assert n1.fw.eps.interventions() > 0 and not n1.fw.eps.override.engaged


def test_signed_arm_and_confirm_engages_and_every_step_is_logged(tmp_path) -> None:
    """Authenticated: the first ENGAGE arms (IN_PROGRESS, limits unchanged), the confirm 2 s
    later engages (ACCEPTED; the depth order passes the soft limit, up to the 290 m hard
    limit), RELEASE restores the limits; the log has each request and state change."""
    plain, _, _ = fly(tmp_path, {}, True)
    cmds, node, results = fly(tmp_path, {40: ENGAGE, 80: ENGAGE, 700: RELEASE}, True)
    if node.fw.eps is None:
        pytest.skip(f"EPS data not buildable in this tree: {node.eps_note}")
    assert results == [5, 0, 0]                     # IN_PROGRESS, ACCEPTED, ACCEPTED
    assert np.array_equal(plain[:80], cmds[:80])    # arming alone changes nothing
    assert not np.array_equal(plain[80:700], cmds[80:700])
    texts = [e.get("eps_override") or e.get("eps_override_state") for e in node.events
             if "eps_override" in e or "eps_override_state" in e]
    assert texts[0].startswith("EPS override armed") and "ENGAGED" in texts[2]
    assert [t for t in texts if t in ("off", "armed", "engaged")] == ["armed", "engaged", "off"]
    assert any("released" in t for t in texts)
    rows = node.rows
    from subeps.hil.firmware_process import _eps_fields

    i_cmd = 3 + 4 + 8 + _eps_fields().index("depth_cmd_m")
    i_hi = 3 + 4 + 8 + _eps_fields().index("depth_hi_m")
    engaged = [r for r in rows if 4.5 < r[0] < 34.9]
    assert max(r[i_cmd] for r in engaged) > max(r[i_hi] for r in engaged) + 5.0
    assert max(r[i_cmd] for r in rows) <= 290.0


def test_unsigned_hil_udpin_follows_any_sender() -> None:
    """The firmware's HIL end is a ``udpin`` link without signing: it answers whoever last sent
    it a valid frame, so any process on 127.0.0.1 that sends one valid sensor frame takes the
    actuator stream over (documented behaviour of MavlinkUdpLink; measured here as a gap)."""
    from subeps.hil.icd.messages import SensorFrame
    from subeps.hil.links.mavlink_udp import MavlinkUdpLink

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
