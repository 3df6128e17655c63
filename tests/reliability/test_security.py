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

from subeps.firmware_py.firmware import LOG, Firmware, log_row
from subeps.firmware_py.signals import SENSOR, OverrideState
from subeps.hil.firmware_node import FirmwareNode
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.icd.mavlink_wire import MavlinkWire
from subeps.hil.icd.messages import EpsOverride, OperatorOrder
from subeps.hil.links.inproc import inproc_pair
from subeps.hil.plant import Plant
from subeps.hil.plant_process import wait_for
from subeps.hil.scenario import load_scenario
from subeps.tools.reliability import scenario_text

NAN = float("nan")


@pytest.mark.reliability(area="Security", row="EPS override request on the MAVLink wire",
                         expected="crosses intact (RELEASE decodes as RELEASE)")
def test_override_survives_the_wire() -> None:
    tx, rx = MavlinkWire(255, 190), MavlinkWire(1, 1)
    order = OperatorOrder(400.0, 20.0, NAN, NAN, int(EpsOverride.RELEASE))
    got = [MavlinkCodec().decode(m) for m in rx.parse(b"".join(tx.pack(
        MavlinkCodec().encode(order))))]
    assert got[0].eps_override == EpsOverride.RELEASE


# 10 kn at 150 m, inside the SOE (deep boundary ≈ 198 m at 10 kn, ≈ 210 m at 12 kn, the
# speeds' cliff at 15 kn), ordered to 400 m at 12 kn: the EPS holds the depth at its soft limit
START_KN, START_M, ORDER_KN = 10.0, 150.0, 12.0


def fly(tmp_path, requests, authenticated: bool, steps: int | None = None):
    """10 kn at 150 m with the EPS, ordered to 400 m at step 20; ``requests`` maps step →
    SUBEPS_EPS_OVERRIDE value sent with a (repeated) order at that step. The orders go into the
    firmware node's queue stamped with their step's time, as the ground station sends them;
    the node's GCS link is signed (``authenticated``) or not. Returns the commands and log
    rows of every tick, the node and the override results in request order."""
    p = tmp_path / f"ovr{len(requests)}{authenticated}.toml"
    p.write_text(scenario_text(40.0, seed=2, speed_kn=START_KN, depth_m=START_M, eps=True))
    sc = load_scenario(p).with_link("inproc")
    plant_end, fw_end = inproc_pair()
    node = FirmwareNode(Firmware(sc.vehicle, sc.rate_hz, eps=sc.eps), fw_end,
                        gcs_authenticated=authenticated, eps_note="EPS on")
    plant = Plant(sc)
    node.orders.put(OperatorOrder(400.0, ORDER_KN, NAN, NAN, apply_at_s=plant.time_s(20)))
    for k, kind in sorted(requests.items()):
        node.orders.put(OperatorOrder(400.0, ORDER_KN, NAN, NAN, kind,
                                      apply_at_s=plant.time_s(k)))
    n = steps or sc.steps
    cmds, rows = np.zeros((n, len(node.fw.cmd))), np.zeros(n, dtype=LOG.dtype)
    for k in range(n):
        t = plant.time_s(k)
        plant.apply_faults(t)
        node.on_sensor(plant.sensor_frame(k))
        plant.command(k, wait_for(plant_end, k, 0.0))
        plant.step()
        cmds[k] = node.fw.cmd
        log_row(node.fw.state, rows[k], t)
    assert node.errors == 0 and node.orders.applied == 1 + len(requests)
    results = [e["result"] for e in node.events.events if "result" in e]
    return cmds, rows, node, results


ENGAGE, RELEASE = int(EpsOverride.ENGAGE), int(EpsOverride.RELEASE)


@pytest.mark.reliability(area="Security", row="EPS override not from the signed link (arm + "
                         "confirm sent)", expected="DENIED twice; commands identical to no "
                         "request; both denials logged and counted")
def test_override_without_authentication_changes_nothing_and_is_logged(tmp_path) -> None:
    """ENGAGE twice (arm + confirm) but not from the signed link: denied, the commands are the
    same as with no request at all, and both denials are in the log."""
    plain, _, _, _ = fly(tmp_path, {}, False)
    tried, _, n1, results = fly(tmp_path, {40: ENGAGE, 80: ENGAGE}, False)
    assert results == [2, 2]                                  # MAV_RESULT_DENIED
    assert np.array_equal(plain, tried)
    denied = [e for e in n1.events.events if "eps_override" in e]
    assert len(denied) == 2 and all("denied" in e["eps_override"] for e in denied)
    assert not any("eps_override_state" in e for e in n1.events.events)
    ovr = n1.fw.s["eps"]["override"]
    assert int(ovr["denied"]) == 2 and int(ovr["state"]) == OverrideState.IDLE
    assert n1.fw.eps_status["interventions"] > 0              # the EPS did limit the order


@pytest.mark.reliability(area="Security", row="EPS override from the signed link",
                         expected="the first ENGAGE only arms (commands unchanged), the "
                         "confirm engages (soft limit passed, 290 m hard limit kept), RELEASE "
                         "restores; every step logged")
def test_signed_arm_and_confirm_engages_and_every_step_is_logged(tmp_path) -> None:
    """Authenticated: the first ENGAGE arms (IN_PROGRESS, limits unchanged), the confirm 2 s
    later engages (ACCEPTED; the depth order passes the soft limit, up to the 290 m hard
    limit), RELEASE restores the limits; the log has each request and state change."""
    plain, plain_rows, _, _ = fly(tmp_path, {}, True)
    cmds, rows, node, results = fly(tmp_path, {40: ENGAGE, 80: ENGAGE, 700: RELEASE}, True)
    assert results == [5, 0, 0]                     # IN_PROGRESS, ACCEPTED, ACCEPTED
    assert np.array_equal(plain[:80], cmds[:80])    # arming alone changes nothing
    assert not np.array_equal(plain[80:700], cmds[80:700])
    events = node.events.events
    texts = [e.get("eps_override") or e.get("eps_override_state") for e in events
             if "eps_override" in e or "eps_override_state" in e]
    assert texts[0].startswith("EPS override armed") and "ENGAGED" in texts[2]
    assert [t for t in texts if t in ("idle", "armed", "engaged")] == ["armed", "engaged",
                                                                       "idle"]
    assert any("released" in t for t in texts)
    # engaged (t = 4 … 35 s): the depth order flown stays beyond the soft limit in force at
    # its tick (eps_depth_hi_m, still computed and reported) by more than 5 m for seconds, up to
    # the 290 m hard limit and never past it; without the override it is beyond it only while
    # the limiter ramps down after the soft limit falls (under a second)
    def ticks_beyond(r) -> int:
        return int(np.sum(r["eps_depth_limited_m"] > r["eps_depth_hi_m"] + 5.0))

    engaged = rows[(rows["t_s"] > 4.5) & (rows["t_s"] < 34.9)]
    assert ticks_beyond(engaged) > 40 and ticks_beyond(plain_rows) < 20
    assert rows["eps_depth_limited_m"].max() == pytest.approx(290.0)


@pytest.mark.reliability(area="Security", row="unsigned HIL udpin end: a local sender of one "
                         "valid frame", expected="takes the actuator stream over (a known "
                         "gap, measured)")
def test_unsigned_hil_udpin_follows_any_sender() -> None:
    """The firmware's HIL end is a ``udpin`` link without signing: it answers whoever last sent
    it a valid frame, so any process on 127.0.0.1 that sends one valid sensor frame takes the
    actuator stream over (documented behaviour of MavlinkUdpLink; measured here as a gap)."""
    from subeps.hil.icd.messages import SensorFrame
    from subeps.hil.links.mavlink_udp import MavlinkUdpLink

    def frame(k: int) -> SensorFrame:
        nan = float("nan")
        return SensorFrame(k, k * 50_000, **dict.fromkeys(SENSOR.names, nan), valid_flags=0)

    with MavlinkUdpLink(system_id=1) as fw, \
            MavlinkUdpLink(peer=fw.address, system_id=2) as plant, \
            MavlinkUdpLink(peer=fw.address, system_id=77) as intruder:
        plant.send(frame(0))
        assert fw.recv(1.0) is not None and fw.peer == plant.address
        intruder.send(frame(1))
        assert fw.recv(1.0) is not None
        assert fw.peer == intruder.address               # replies now go to the intruder
