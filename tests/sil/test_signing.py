"""MAVLink 2 signing of the GCS command link: with ``gcs_signing_key`` the firmware applies
signed orders and rejects (and counts) unsigned ones; a signed SIL run works end to end."""

from __future__ import annotations

import hashlib
import json
import math
import os

import pytest

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.signals import ORD
from subeps.firmware_py.soe_table import DATA_DIR as SOE_DIR
from subeps.hil.firmware_node import FirmwareNode
from subeps.hil.firmware_process import gcs_signing
from subeps.hil.icd.messages import CommandAck, OperatorOrder
from subeps.hil.links.inproc import inproc_pair
from subeps.hil.links.mavlink_udp import MavlinkUdpLink
from subeps.hil.plant import Plant
from subeps.hil.scenario import load_scenario
from subeps.hil.sil import read_run, run_sil

KEY = 'gcs_signing_key = "gcs.key"\n'


def signed_scenario(short_scenario, tmp_path, **kw):
    (tmp_path / "gcs.key").write_text(os.urandom(32).hex() + "\n")
    p = short_scenario(**kw)
    text = p.read_text()
    p.write_text(KEY + text)
    return load_scenario(p)


@pytest.mark.reliability(area="Security",
                         row="firmware node with gcs_signing_key: unsigned and signed orders",
                         expected="unsigned rejected, counted, never queued; signed acknowledged "
                                  "(signed) and applied")
def test_unsigned_order_rejected_signed_applied(short_scenario, tmp_path) -> None:
    """The firmware node behind a signed GCS link: an unsigned order is rejected and counted
    and never queued; a signed one is acknowledged (signed) and, unstamped, applied at the
    next tick."""
    sc = signed_scenario(short_scenario, tmp_path)
    assert sc.signing_key_path == tmp_path / "gcs.key"
    key = sc.signing_key_path
    fw_gcs = MavlinkUdpLink(system_id=1, component_id=1, target=(255, 190),
                            signing=gcs_signing(key))
    peer = ("127.0.0.1", fw_gcs.address[1])
    signed = MavlinkUdpLink(peer=peer, system_id=255, component_id=190,
                            signing=gcs_signing(key))
    unsigned = MavlinkUdpLink(peer=peer, system_id=255, component_id=191)
    hil, _ = inproc_pair()
    node = FirmwareNode(Firmware(sc.vehicle, sc.rate_hz, eps=sc.eps), hil, fw_gcs,
                        gcs_authenticated=True)
    plant = Plant(sc)
    try:
        unsigned.send(OperatorOrder(depth_m=250.0))
        assert not node.poll_gcs(0.5)
        assert node.orders.received == 0 and len(node.orders) == 0
        assert fw_gcs.stats.rejected["unsigned"] == 1
        assert math.isnan(node.fw.orders[ORD.depth_m])
        signed.send(OperatorOrder(depth_m=120.0))
        assert node.poll_gcs(0.5)
        assert node.orders.received == 1 and math.isnan(node.fw.orders[ORD.depth_m])   # queued
        ack = signed.recv(1.0)                        # the signed GCS accepts the answer
        assert isinstance(ack, CommandAck) and ack.result == 0
        node.on_sensor(plant.sensor_frame(0))
        assert node.fw.orders[ORD.depth_m] == 120.0 and node.orders.applied == 1
        assert node.summary()["gcs_rejected"] == {"unsigned": 1}
        assert node.summary()["gcs_signing"]
        assert unsigned.recv(0.2) is None             # nothing answers the unsigned sender
    finally:
        for link in (fw_gcs, signed, unsigned):
            link.close()


@pytest.mark.reliability(area="Security",
                         row="SIL run with gcs_signing_key",
                         expected="the signed stamped order applies at its tick; nothing rejected")
def test_signed_sil_run(short_scenario, tmp_path) -> None:
    sc = signed_scenario(short_scenario, tmp_path, duration=5.0)
    s = run_sil(sc, tmp_path / "run", make_plot=False, timeout_s=30.0)
    assert s["gcs_signing"] and s["orders_received"] == 1
    assert s["gcs_rejected"] == {} and s["gcs_heartbeats"] >= 4
    _, log = read_run(tmp_path / "run")
    first = log["t_s"][log["order_depth_m"] == 110.0][0]
    assert first == pytest.approx(1.0, abs=1e-9)      # the signed stamped order, at its tick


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


@pytest.mark.reliability(area="Security",
                         row="EPS override over real UDP processes",
                         expected="signed GCS link: armed, then engaged, logged; unsigned: denied "
                                  "twice, logged")
def test_override_over_the_signed_gcs_link_engages_and_is_logged(short_scenario,
                                                                  tmp_path) -> None:
    """Separate processes over UDP: the GCS sends the scenario's arm + confirm, signed; the
    firmware engages the override and the run's summary lists every step."""
    sc = signed_scenario(lambda **kw: _with_eps(short_scenario(**kw)), tmp_path, duration=8.0,
                         extra=OVERRIDE)
    s = run_sil(sc, tmp_path / "run", make_plot=False, timeout_s=60.0)
    assert s["eps"].startswith("EPS on"), s["eps"]      # started with its EPS, or not at all
    # the operator is told which SOE protects the boat: its provenance as a STATUSTEXT
    assert s["eps"] in s["statustexts"] and "sha256" in s["eps"] and "seed" in s["eps"]
    # ... and every EPS status names the same table, by the id of the shipped table's file
    shipped = SOE_DIR / "suboff70.json"
    table_id = hashlib.sha256(shipped.read_bytes()).hexdigest()[:8]
    assert f"table id {table_id}" in s["eps"]
    samples = json.loads(shipped.read_text())["provenance"]["samples"]
    assert s["eps_soe"] == [{"table_id": table_id, "boundary": "robust", "samples": samples}]
    states = [e["eps_override_state"] for e in s["eps_override"] if "eps_override_state" in e]
    assert states == ["armed", "engaged"]
    results = [e["result"] for e in s["eps_override"] if "result" in e]
    assert results == [5, 0] and all(e["authenticated"] for e in s["eps_override"]
                                     if "result" in e)


@pytest.mark.reliability(area="Security",
                         row="EPS override over real UDP processes",
                         expected="signed GCS link: armed, then engaged, logged; unsigned: denied "
                                  "twice, logged")
def test_override_over_an_unsigned_gcs_link_is_denied_and_logged(short_scenario,
                                                                  tmp_path) -> None:
    sc = load_scenario(_with_eps(short_scenario(duration=8.0, extra=OVERRIDE)))
    s = run_sil(sc, tmp_path / "run", make_plot=False, timeout_s=60.0)
    assert s["eps"].startswith("EPS on"), s["eps"]      # started with its EPS, or not at all
    assert [e["result"] for e in s["eps_override"]] == [2, 2]          # DENIED twice
    assert all("signed" in e["eps_override"] for e in s["eps_override"])
