"""One vocabulary: every signal of firmware_py/signals.py has the same name, unit and meaning in
the ICD dataclasses, the MAVLink dialect, the CAN DBC, the plant's sensor suite and the logs;
every enum has the same entries and values on the wire."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import cantools
import pytest

from subeps.firmware_py import signals as S
from subeps.firmware_py.firmware import LOG
from subeps.hil.icd import messages as M
from subeps.hil.icd.can_codec import CAN_GROUPS, DBC_PATH, WRAPPED_ANGLES, CanCodec
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.links.codec_loop import codec_pair
from subeps.sim import sensors

XML = ET.parse(str(DBC_PATH.with_name("subeps.xml"))).getroot()
DBC = cantools.database.load_file(str(DBC_PATH))
UNIT = {"m": "m", "rad": "rad", "rad/s": "rad/s", "m/s": "m/s", "rpm": "rpm", "bar": "bar",
        "1": "", "": ""}


def _names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def test_icd_dataclasses_carry_the_signal_groups_in_order():
    assert _names(M.SensorFrame) == ("seq", "time_usec", *S.SENSOR.wire_names, "flood_alarm",
                                     "valid_flags")
    assert _names(M.ActuatorFrame) == ("seq", "time_usec", *S.COMMAND.wire_names,
                                       "control_mode", "failsafe_flags", "lockstep")
    assert _names(M.EpsStatus) == ("seq", "time_usec", *S.EPS_STATUS.wire_names)
    covered = [n for names in M.SENSOR_GROUPS.values() for n in names]
    assert sorted(covered) == sorted(S.SENSOR.names)      # every field has its validity bit


def test_the_sensor_suite_measures_the_sensor_vector():
    assert sensors.CHANNELS == S.SENSOR.names


@pytest.mark.parametrize("enum,xml", [
    (S.SensorValid, "SUBEPS_SENSOR_VALID"), (S.EpsLimit, "SUBEPS_EPS_LIMIT"),
    (S.EpsChannel, "SUBEPS_EPS_CHANNEL"), (S.ControlMode, "SUBEPS_CONTROL_MODE"),
    (S.Failsafe, "SUBEPS_FAILSAFE"), (S.EpsOverride, "SUBEPS_EPS_OVERRIDE")])
def test_dialect_enums_are_the_signal_enums(enum, xml):
    entries = {e.get("name")[len(xml) + 1:]: int(e.get("value"))
               for e in XML.iter("enum") if e.get("name") == xml for e in e.iter("entry")}
    members = {m.name: int(m.value) for m in enum.__members__.values()
               if m.name != "ALL" or xml == "SUBEPS_SENSOR_VALID" and "ALL" in entries}
    assert entries == members


def _xml_fields(message: str) -> dict[str, str]:
    msg = next(m for m in XML.iter("message") if m.get("name") == message)
    return {f.get("name"): f.get("units", "") for f in msg.iter("field")}


def test_dialect_eps_status_fields_are_the_status_signals():
    """Each wire field of EPS_STATUS is a dialect field of the same meaning: the schema name is
    the dialect name with its unit suffix, and the units agree."""
    xml = _xml_fields("SUBEPS_EPS_STATUS")
    suffix = {"m/s": "_mps", "m": "_m", "rad": "_rad", "": ""}
    for sig in S.EPS_STATUS.signals:
        if not sig.wire:
            continue
        base = sig.name[: len(sig.name) - len(suffix[sig.unit])] if suffix[sig.unit] else sig.name
        if base.startswith("trim_"):
            base = base                      # trim_speed, trim_depth, trim_pitch
        assert base in xml, f"{sig.name}: no dialect field {base!r}"
        assert xml[base] == sig.unit, f"{sig.name}: dialect unit {xml[base]!r} ≠ {sig.unit!r}"


def test_dbc_signals_are_the_schema_fields_with_their_units_and_ranges():
    import tomllib

    from subeps.firmware_py.validate import SENSOR_LIMITS_PATH

    limits = tomllib.loads(SENSOR_LIMITS_PATH.read_text())["fields"]
    groups = {cls: [DBC.get_message_by_name(n) for n in names] for cls, names in
              CAN_GROUPS.items()}
    carried = {s.name: s for f in groups[M.SensorFrame] for s in f.signals}
    for sig in S.SENSOR.signals:
        dbc = carried[sig.name]
        assert (dbc.unit or "") == UNIT[sig.unit], sig.name
        lo, hi = limits[sig.name]["min"], limits[sig.name]["max"]
        if sig.name in WRAPPED_ANGLES:          # the codec wraps these to [−π, π) first
            lo, hi = max(lo, -math.pi), min(hi, math.pi)
        assert dbc.minimum <= lo and hi <= dbc.maximum, f"{sig.name}: DBC range too narrow"
    carried = {s.name: s for f in groups[M.ActuatorFrame] for s in f.signals}
    for sig in S.COMMAND.signals:
        assert (carried[sig.name].unit or "") == UNIT[sig.unit], sig.name
    carried = {s.name for f in groups[M.EpsStatus] for s in f.signals}
    assert set(S.EPS_STATUS.wire_names) <= carried


def _distinct_frame() -> M.SensorFrame:
    """A sensor frame whose every field has its own, plausible value."""
    vals = {n: 0.01 * (i + 1) for i, n in enumerate(S.SENSOR.names)}
    vals.update(depth_m=123.4567, speed_mps=5.4321, shaft_rpm=61.5, hp_air_bar=210.25,
                mbt_fwd_water_frac=0.75, mbt_aft_water_frac=0.5)
    return M.SensorFrame(seq=7, time_usec=350_000, **vals)


@pytest.mark.parametrize("wire", ["mavlink", "can"])
def test_every_sensor_and_command_field_crosses_each_link_by_name(wire):
    """Each field arrives as itself, within the link's resolution (float32 and the depth's
    millimetres on MAVLink, the DBC's scale on CAN)."""
    to_fw, to_plant = codec_pair(wire)
    scale = {s.name: s.scale for m in DBC.messages for s in m.signals}
    tol = (lambda n: 1e-3) if wire == "mavlink" else (lambda n: scale[n])
    f = _distinct_frame()
    g = to_fw(f)
    for n in S.SENSOR.names:
        assert math.isclose(getattr(g, n), getattr(f, n), rel_tol=1e-6, abs_tol=tol(n)), n
    a = M.ActuatorFrame(7, 350_000, *[0.1 * (i + 1) for i in range(len(S.COMMAND.signals))])
    b = to_plant(a)
    for n in S.COMMAND.names:
        assert math.isclose(getattr(b, n), getattr(a, n), rel_tol=1e-6, abs_tol=tol(n)), n


@pytest.mark.parametrize("codec", [MavlinkCodec, CanCodec])
def test_eps_status_bits_cross_the_links_in_the_schema_order(codec):
    """speed 1, depth 2, pitch 4 on both ends (a mapping table once sent them in the firmware's
    depth-pitch-speed order)."""
    st = M.EpsStatus(1, 50_000, active_limits=int(S.EpsLimit.DEPTH_HI | S.EpsLimit.OVERRIDE),
                     converged=int(S.EpsChannel.SPEED | S.EpsChannel.PITCH), iterations=9,
                     **{n: 0.5 for n in S.EPS_STATUS.wire_names
                        if n not in ("active_limits", "converged", "iterations")})
    enc, dec = codec(), codec()
    got = None
    for m in enc.encode(st):
        if codec is MavlinkCodec:
            m = _reparse(m)
        got = dec.decode(m) or got
    assert got.active_limits == st.active_limits and got.converged == st.converged
    assert got.iterations == 9


def _reparse(m):
    from subeps.hil.icd.mavlink_wire import MavlinkWire

    tx, rx = MavlinkWire(1, 1), MavlinkWire(255, 190)
    return rx.parse(tx.pack([m])[0])[0]


def test_the_log_header_is_the_schema():
    names = LOG.names
    assert all(f"order_{n}" in names for n in S.ORDER.names)
    assert all(n in names for n in S.COMMAND.names)
    assert all(f"eps_{n}" in names for n in S.EPS_STATUS.names)
