"""MAVLink 2 signing of the GCS command link: with ``gcs_signing_key`` the firmware applies
signed orders and rejects (and counts) unsigned ones; a signed SIL run works end to end."""

from __future__ import annotations

import math
import os

import pytest

from subeps.hil.firmware_process import FirmwareNode, gcs_signing
from subeps.hil.icd.messages import OperatorOrder
from subeps.hil.links.inproc import inproc_pair
from subeps.hil.links.mavlink_udp import MavlinkUdpLink
from subeps.hil.scenario import load_scenario
from subeps.hil.sil import run_sil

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


OVERRIDE = """
[[orders]]
t_s = 2.0
eps_override = "engage"
[[orders]]
t_s = 4.0
eps_override = "engage"
"""


def _with_eps(p):
    p.write_text("eps = true\n" + p.read_text())
    return p


def test_override_over_the_signed_gcs_link_engages_and_is_logged(short_scenario,
                                                                  tmp_path) -> None:
    """Separate processes over UDP: the GCS sends the scenario's arm + confirm, signed; the
    firmware engages the override and the run's summary lists every step."""
    sc = signed_scenario(lambda **kw: _with_eps(short_scenario(**kw)), tmp_path, duration=8.0,
                         extra=OVERRIDE)
    s = run_sil(sc, tmp_path / "run", make_plot=False, timeout_s=60.0)
    if not s["eps"].startswith("EPS on"):
        pytest.skip(s["eps"])
    states = [e["eps_override_state"] for e in s["eps_override"] if "eps_override_state" in e]
    assert states == ["armed", "engaged"]
    results = [e["result"] for e in s["eps_override"] if "result" in e]
    assert results == [5, 0] and all(e["authenticated"] for e in s["eps_override"]
                                     if "result" in e)


def test_override_over_an_unsigned_gcs_link_is_denied_and_logged(short_scenario,
                                                                  tmp_path) -> None:
    sc = load_scenario(_with_eps(short_scenario(duration=8.0, extra=OVERRIDE)))
    s = run_sil(sc, tmp_path / "run", make_plot=False, timeout_s=60.0)
    if not s["eps"].startswith("EPS on"):
        pytest.skip(s["eps"])
    assert [e["result"] for e in s["eps_override"]] == [2, 2]          # DENIED twice
    assert all("signed" in e["eps_override"] for e in s["eps_override"])
