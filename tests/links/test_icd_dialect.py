"""The committed MAVLink module is what subeps.xml generates, and agrees with messages.py."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import pytest

from subeps.hil.icd import build_dialect
from subeps.hil.icd.generated import subeps_dialect as mav
from subeps.hil.icd.messages import (
    ControlMode,
    EpsChannel,
    EpsLimit,
    EpsOverride,
    Failsafe,
    SensorValid,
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
