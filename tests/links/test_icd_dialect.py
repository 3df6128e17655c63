"""The committed MAVLink module is what subeps.xml generates, and agrees with messages.py."""

from __future__ import annotations

import importlib.metadata
import re
import struct
from pathlib import Path

import pytest

from subeps.hil.icd import build_dialect
from subeps.hil.icd.generated import subeps_dialect as mav
from subeps.hil.icd.mavlink_codec import MavlinkCodec
from subeps.hil.icd.messages import (
    ControlMode,
    EpsChannel,
    EpsLimit,
    EpsOverride,
    Failsafe,
    SensorValid,
    SoeBoundary,
)


def test_generated_module_matches_dialect_xml() -> None:
    header = build_dialect.read_header()
    assert header["subeps_xml_sha256"] == build_dialect.dialect_digest(), (
        "subeps.xml changed: run `python -m subeps.hil.icd.build_dialect` and commit the module"
    )


def test_regeneration_is_byte_identical(tmp_path: Path) -> None:
    header = build_dialect.read_header()
    installed = importlib.metadata.version("pymavlink")
    if header["pymavlink"] != installed:
        pytest.skip(f"module generated with pymavlink {header['pymavlink']}, have {installed}")
    out = build_dialect.build(tmp_path / "subeps_dialect.py")
    assert out.read_bytes() == build_dialect.GENERATED.read_bytes()


def test_dialect_ids_are_outside_every_shipped_dialect() -> None:
    ours = [53000, 53001, 53002]
    assert [
        mav.MAVLINK_MSG_ID_SUBEPS_HIL_PLANT,
        mav.MAVLINK_MSG_ID_SUBEPS_EPS_STATUS,
        mav.MAVLINK_MSG_ID_SUBEPS_BALLAST_STATUS,
    ] == ours
    taken: set[int] = set()
    for xml in build_dialect.pymavlink_definitions().glob("*.xml"):
        taken |= {int(i) for i in re.findall(r'<message id="(\d+)"', xml.read_text())}
    assert not taken & set(ours)


@pytest.mark.parametrize(
    ("enum", "prefix"),
    [
        (SensorValid, "SUBEPS_SENSOR_VALID_"),
        (EpsLimit, "SUBEPS_EPS_LIMIT_"),
        (EpsChannel, "SUBEPS_EPS_CHANNEL_"),
        (ControlMode, "SUBEPS_CONTROL_MODE_"),
        (Failsafe, "SUBEPS_FAILSAFE_"),
        (EpsOverride, "SUBEPS_EPS_OVERRIDE_"),
        (SoeBoundary, "SUBEPS_SOE_BOUNDARY_"),
    ],
)
def test_python_enums_match_dialect(enum, prefix: str) -> None:
    for member in enum:
        if member.name == "ALL":
            continue
        assert getattr(mav, prefix + member.name) == member.value, member
    names = [n for n in dir(mav) if n.startswith(prefix) and n != prefix + "ENUM_END"]
    in_xml = {n.removeprefix(prefix) for n in names}
    assert in_xml <= {m.name for m in enum}


EPS_STATUS_EXTENSIONS = ["soe_table_id", "soe_samples", "soe_boundary"]
EPS_STATUS_CORE_FORMAT = "<QIffffffffffffBBB"
"""SUBEPS_EPS_STATUS's payload as a decoder built before its extension fields packs it."""


def test_the_soe_fields_are_extensions_that_old_decoders_pass_over() -> None:
    """The SOE table's fields come after ``<extensions/>``: appended in the XML's order after the
    size-sorted core fields (not sorted among them), and outside the CRC_EXTRA, which stays the
    one of the message without them (205), so a decoder built before them still accepts the
    frames and reads the core fields where they were."""
    m = mav.MAVLink_subeps_eps_status_message
    assert m.ordered_fieldnames[-3:] == EPS_STATUS_EXTENSIONS
    assert m.crc_extra == 205
    core = struct.Struct(EPS_STATUS_CORE_FORMAT)
    assert m.unpacker.format.startswith(core.format)
    assert m.unpacker.size == core.size + 4 + 2 + 1


def test_a_status_without_the_extension_fields_names_no_table() -> None:
    """A frame from a sender built before the extensions (its payload ends after the core
    fields) decodes, with the SOE fields 0: no table."""
    full = mav.MAVLink_subeps_eps_status_message(
        7, 9, 1, 7, 12, *[0.5] * 12, soe_table_id=0xFFA444DC, soe_samples=200,
        soe_boundary=int(SoeBoundary.ROBUST))
    payload = struct.pack(EPS_STATUS_CORE_FORMAT,
                          *(getattr(full, n) for n in full.ordered_fieldnames[:-3]))
    frame = full._pack(mav.MAVLink(None, srcSystem=1, srcComponent=1), full.crc_extra, payload)
    got = MavlinkCodec().decode(mav.MAVLink(None).decode(bytearray(frame)))
    assert (got.seq, got.iterations, got.converged) == (9, 12, 7)
    assert (got.soe_table_id, got.soe_boundary, got.soe_samples) == (0, 0, 0)
