"""MAVLink 2 signing of the GCS command link: with ``gcs_signing_key`` the firmware applies
signed orders and rejects (and counts) unsigned ones; a signed SIL run works end to end."""

from __future__ import annotations

import math
import os

from hil.firmware_process import FirmwareNode, gcs_signing
from hil.icd.messages import OperatorOrder
from hil.links.inproc import inproc_pair
from hil.links.mavlink_udp import MavlinkUdpLink
from hil.scenario import load_scenario
from hil.sil import run_sil

KEY = 'gcs_signing_key = "gcs.key"\n'


def signed_scenario(short_scenario, tmp_path, **kw):
    (tmp_path / "gcs.key").write_text(os.urandom(32).hex() + "\n")
    p = short_scenario(**kw)
    text = p.read_text()
    p.write_text(KEY + text)
    return load_scenario(p)


def test_unsigned_order_rejected_signed_applied(short_scenario, tmp_path) -> None:
    sc = signed_scenario(short_scenario, tmp_path)
    assert sc.signing_key_path == tmp_path / "gcs.key"
    fw_gcs = MavlinkUdpLink(system_id=1, component_id=1, target=(255, 190),
                            signing=gcs_signing(sc))
    peer = ("127.0.0.1", fw_gcs.address[1])
    signed = MavlinkUdpLink(peer=peer, system_id=255, component_id=190,
                            signing=gcs_signing(sc))
    unsigned = MavlinkUdpLink(peer=peer, system_id=255, component_id=191)
    hil, _ = inproc_pair()
    node = FirmwareNode(sc, hil, fw_gcs)
    try:
        unsigned.send(OperatorOrder(depth_m=250.0))
        assert not node.poll_gcs(0.5)
        assert node.orders_received == 0 and fw_gcs.stats.rejected["unsigned"] == 1
        assert math.isnan(node.fw.orders[0])
        signed.send(OperatorOrder(depth_m=120.0))
        assert node.poll_gcs(0.5)
        assert node.orders_received == 1 and node.fw.orders[0] == 120.0
        assert node.summary()["gcs_rejected"] == {"unsigned": 1}
        assert node.summary()["gcs_signing"]
    finally:
        for link in (fw_gcs, signed, unsigned):
            link.close()


def test_signed_sil_run(short_scenario, tmp_path) -> None:
    sc = signed_scenario(short_scenario, tmp_path, duration=5.0)
    s = run_sil(sc, tmp_path / "run", make_plot=False, timeout_s=30.0)
    assert s["gcs_signing"] and s["orders_received"] == 1 and s["order_timeouts"] == 0
    assert s["gcs_rejected"] == {} and s["gcs_heartbeats"] >= 4
