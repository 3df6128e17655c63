"""One vocabulary: every signal of firmware_py/signals.py has the same name, unit and meaning in
the ICD dataclasses, the MAVLink dialect, the CAN DBC, the plant's sensor suite and the logs;
every enum has the same entries and values on the wire."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import xml.etree.ElementTree as ET

import cantools
import numpy as np
import pytest

from subeps.firmware_py import signals as S
from subeps.firmware_py.firmware import LOG, Firmware, log_row
from subeps.firmware_py.soe_table import DATA_DIR as SOE_DIR
from subeps.hil.firmware_node import FirmwareIO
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
    (S.Failsafe, "SUBEPS_FAILSAFE"), (S.EpsOverride, "SUBEPS_EPS_OVERRIDE"),
    (S.SoeBoundary, "SUBEPS_SOE_BOUNDARY")])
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
        assert base in xml, f"{sig.name}: no dialect field {base!r}"
        assert xml[base] == sig.unit, f"{sig.name}: dialect unit {xml[base]!r} ≠ {sig.unit!r}"


HIL_STATE_SENSOR_FIELDS = ("depth_m", "roll_rad", "pitch_rad", "yaw_rad", "p_radps", "q_radps",
                           "r_radps")
"""The sensor fields HIL_STATE_QUATERNION carries (altitude, attitude, body rates)."""
HIL_PLANT_ALIAS = {"u": "speed_mps"}
"""SUBEPS_HIL_PLANT names its surge speed with the body-frame symbol u, beside v and w."""


def test_dialect_hil_plant_fields_are_the_other_sensor_signals():
    """SUBEPS_HIL_PLANT carries every sensor field HIL_STATE_QUATERNION lacks, each once, by
    the schema's name less its unit suffix, in the schema's unit."""
    xml = _xml_fields("SUBEPS_HIL_PLANT")
    framing = {"time_usec", "seq", "valid_flags", "flood_alarm"}
    suffix = {"m/s": "_mps", "rad": "_rad", "bar": "_bar", "1": "_frac", "rpm": ""}
    carried = {}
    for field, unit in xml.items():
        if field in framing:
            continue
        candidates = [sig for sig in S.SENSOR.signals
                      if HIL_PLANT_ALIAS.get(field) == sig.name or sig.name == field
                      or sig.unit in suffix and sig.name == field + suffix[sig.unit]]
        assert len(candidates) == 1, f"SUBEPS_HIL_PLANT.{field}: no single schema signal"
        sig = candidates[0]
        assert unit == UNIT[sig.unit], f"{field}: dialect unit {unit!r} ≠ {sig.unit!r}"
        carried[sig.name] = field
    assert sorted([*carried, *HIL_STATE_SENSOR_FIELDS]) == sorted(S.SENSOR.names)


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
    carried = {s.name: s for f in groups[M.EpsStatus] for s in f.signals}
    for name in S.EPS_STATUS.wire_names:
        sig = S.EPS_STATUS[name]
        assert name in carried, f"{name}: not on the CAN bus"
        assert (carried[name].unit or "") == UNIT[sig.unit], name


def _distinct_frame_values() -> dict[str, float]:
    """Sensor values, each field its own and plausible."""
    vals = {n: 0.01 * (i + 1) for i, n in enumerate(S.SENSOR.names)}
    vals.update(depth_m=123.4567, speed_mps=5.4321, shaft_rpm=61.5, hp_air_bar=210.25,
                mbt_fwd_water_frac=0.75, mbt_aft_water_frac=0.5)
    return vals


def _distinct_frame() -> M.SensorFrame:
    """A sensor frame whose every field has its own, plausible value."""
    return M.SensorFrame(seq=7, time_usec=350_000, **_distinct_frame_values())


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


def _across(codec, msg):
    """``msg`` encoded by one ``codec`` and decoded by another (MAVLink: through the wire)."""
    enc, dec = codec(), codec()
    got = None
    for m in enc.encode(msg):
        if codec is MavlinkCodec:
            m = _reparse(m)
        got = dec.decode(m) or got
    return got


@pytest.mark.parametrize("codec", [MavlinkCodec, CanCodec])
def test_eps_status_bits_cross_the_links_in_the_schema_order(codec):
    """speed 1, depth 2, pitch 4 on both ends, whatever order the firmware keeps its channels in
    (depth, pitch, speed)."""
    st = M.EpsStatus(1, 50_000, active_limits=int(S.EpsLimit.DEPTH_HI | S.EpsLimit.OVERRIDE),
                     converged=int(S.EpsChannel.SPEED | S.EpsChannel.PITCH), iterations=9,
                     **{n: 0.5 for n in S.EPS_STATUS.wire_names
                        if S.EPS_STATUS[n].dtype == "f8"})
    got = _across(codec, st)
    assert got.active_limits == st.active_limits and got.converged == st.converged
    assert got.iterations == 9


SHIPPED_SOE = SOE_DIR / "suboff70.json"
SOE_FIELDS = ("soe_table_id", "soe_boundary", "soe_samples")


def _shipped_table_id() -> int:
    """The ICD's definition, computed here from the file: the first 4 bytes of the sha256 of
    the table file's bytes, read big-endian."""
    return int.from_bytes(hashlib.sha256(SHIPPED_SOE.read_bytes()).digest()[:4], "big")


def _note_table_id(note: str) -> int:
    """The 8-hex-digit table id the firmware's start-up STATUSTEXT names."""
    return int(re.search(r"\btable id ([0-9a-f]{8})\b", note).group(1), 16)


@pytest.fixture(scope="module")
def firmwares():
    """The firmware on the shipped table's robust boundary, on its nominal one, and EPS off."""
    return {"robust": Firmware(), "nominal": Firmware(soe_boundary="nominal"),
            "off": Firmware(eps=False)}


def _provenance(msg) -> tuple[int, int, int]:
    return tuple(getattr(msg, n) for n in SOE_FIELDS)


@pytest.mark.parametrize("codec", [MavlinkCodec, CanCodec])
def test_the_status_names_its_soe_table_across_each_link(firmwares, codec):
    """Firmware → ICD → link: each EPS status names the shipped table by the id computed from
    its file, the id the STATUSTEXT note names; robust with the table's samples, nominal with
    0 samples; before the first tick and after it, and the same after the link."""
    table_id = _shipped_table_id()
    samples = json.loads(SHIPPED_SOE.read_text())["provenance"]["samples"]
    assert samples > 0
    want = {"robust": (table_id, S.SoeBoundary.ROBUST, samples),
            "nominal": (table_id, S.SoeBoundary.NOMINAL, 0)}
    for name, (tid, boundary, n) in want.items():
        fw = firmwares[name]
        assert _note_table_id(fw.eps_note) == tid == fw.soe_table_id, name
        io = FirmwareIO(fw)
        before = io.eps_status(0, 0)
        io.tick(M.SensorFrame(1, 50_000, **_distinct_frame_values()), 0.05)
        after = io.eps_status(1, 50_000)
        for st in (before, after):
            assert _provenance(st) == (tid, boundary, n), name
            assert _provenance(_across(codec, st)) == (tid, boundary, n), name


def test_with_the_eps_off_no_table_is_named(firmwares):
    """No EPS: no EPS status is sent, the status record names no table, the log says 0, and a
    status that names none (the ICD's defaults) arrives as none on both links."""
    fw = firmwares["off"]
    io = FirmwareIO(fw)
    io.tick(M.SensorFrame(1, 50_000, **_distinct_frame_values()), 0.05)
    assert io.eps_status(1, 50_000) is None and fw.soe_table_id == 0
    assert [int(fw.s["eps"]["status"][n]) for n in SOE_FIELDS] == [0, 0, 0]
    row = LOG.new()
    log_row(fw.state, row[0], 0.05)
    assert [int(row[0][f"eps_{n}"]) for n in SOE_FIELDS] == [0, 0, 0]
    none = M.EpsStatus(1, 50_000)
    assert _provenance(none) == (0, S.SoeBoundary.NONE, 0)
    for codec in (MavlinkCodec, CanCodec):
        assert _provenance(_across(codec, none)) == (0, 0, 0), codec


def _reparse(m):
    from subeps.hil.icd.mavlink_wire import MavlinkWire

    tx, rx = MavlinkWire(1, 1), MavlinkWire(255, 190)
    return rx.parse(tx.pack([m])[0])[0]


def test_mav_results_are_the_common_dialects():
    from subeps.hil.icd.generated import subeps_dialect as mav

    for r in S.MavResult:
        assert getattr(mav, f"MAV_RESULT_{r.name}") == r.value, r


def test_the_log_header_is_the_schema():
    names = LOG.names
    assert all(f"order_{n}" in names for n in S.ORDER.names)
    assert all(n in names for n in S.COMMAND.names)
    assert all(f"eps_{n}" in names for n in S.EPS_STATUS.names)


def _leaves(dtype: np.dtype, path: tuple = ()):
    """(path, dtype, shape) of every scalar or sub-array field of a nested record type."""
    for name in dtype.names:
        sub = dtype.fields[name][0]
        if sub.names:
            yield from _leaves(sub, (*path, name))
        else:
            yield (*path, name), sub


def test_log_row_fills_every_log_field_from_its_own_source():
    """Give every numeric leaf of the firmware state its own value; then each LOG field of a
    row holds a state value (none left at its initial value), no two fields hold the same one,
    and the schema's groups land by name: order_X = orders[ORD.X], X = cmd[CMD.X], eps_X =
    eps.status.X."""
    from subeps.firmware_py.firmware import STATE, log_row

    state = STATE.new()
    k = 0
    for path, dt in _leaves(state.dtype):
        view = state
        for name in path:
            view = view[name]
        base = dt.subdtype[0] if dt.subdtype else dt
        if base.kind not in "fi" or base.itemsize < 8:
            continue
        n = int(np.prod(dt.shape)) if dt.shape else 1
        vals = np.arange(k + 1, k + 1 + n, dtype=float) + (0.5 if base.kind == "f" else 0.0)
        view[...] = vals.reshape(view.shape)
        k += n
    row = LOG.new()
    log_row(state, row[0], -7.25)
    got = {n: float(row[0][n]) for n in LOG.names}
    assert got.pop("t_s") == -7.25
    assert all(v != 0.0 for v in got.values()), [n for n, v in got.items() if v == 0.0]
    assert len(set(got.values())) == len(got), "two log fields copy the same state field"
    st = state[0]
    for i, n in enumerate(S.ORDER.names):
        assert got[f"order_{n}"] == st["orders"][i], n
    for i, n in enumerate(S.COMMAND.names):
        assert got[n] == st["cmd"][i], n
    for n in S.EPS_STATUS.names:
        assert got[f"eps_{n}"] == st["eps"]["status"][n], n
