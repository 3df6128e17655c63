"""Regenerate ``hil/icd/generated/subeps_dialect.py`` from ``subeps.xml`` with pymavlink's mavgen.

mavgen resolves ``<include>common.xml</include>`` relative to the dialect file, so the dialect
is staged in a temporary folder next to the ``common.xml`` / ``standard.xml`` / ``minimal.xml``
that the installed pymavlink ships (``pymavlink/dialects/v20``). The output is deterministic for
a given pymavlink version; a header records that version and the sources' SHA-256 so a test can
tell a stale module from a changed generator.

Usage: ``python -m subeps.hil.icd.build_dialect [--output PATH]``
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import importlib.metadata
import io
import shutil
import tempfile
from pathlib import Path

ICD_DIR = Path(__file__).resolve().parent
DIALECT_XML = ICD_DIR / "subeps.xml"
GENERATED = ICD_DIR / "generated" / "subeps_dialect.py"
INCLUDES = ("common.xml", "standard.xml", "minimal.xml")
HEADER_PREFIX = "# subeps-dialect-build:"


def pymavlink_definitions() -> Path:
    """Folder of the MAVLink 2 XML definitions installed with pymavlink."""
    import pymavlink

    return Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"


def source_digest() -> str:
    """SHA-256 over the dialect XML and the included definitions, in include order."""
    h = hashlib.sha256()
    for path in (DIALECT_XML, *(pymavlink_definitions() / n for n in INCLUDES)):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def dialect_digest() -> str:
    """SHA-256 of ``subeps.xml`` alone (what a developer edits)."""
    return hashlib.sha256(DIALECT_XML.read_bytes()).hexdigest()


def header() -> str:
    """First line of the generated module: generator version and source digests."""
    version = importlib.metadata.version("pymavlink")
    return (
        f"{HEADER_PREFIX} pymavlink={version} subeps_xml_sha256={dialect_digest()} "
        f"sources_sha256={source_digest()}\n"
    )


def read_header(path: Path = GENERATED) -> dict[str, str]:
    """Parse the build header of a generated module into ``{key: value}``."""
    first = path.read_text(encoding="utf-8").splitlines()[0]
    if not first.startswith(HEADER_PREFIX):
        raise ValueError(f"{path} has no build header")
    return dict(item.split("=", 1) for item in first[len(HEADER_PREFIX) :].split())


def build(output: Path = GENERATED) -> Path:
    """Generate the Python 3 MAVLink 2 module for the dialect and write it to ``output``."""
    from pymavlink.generator import mavgen, mavparse

    with tempfile.TemporaryDirectory(prefix="subeps-mavgen-") as tmp:
        stage = Path(tmp)
        shutil.copy2(DIALECT_XML, stage / DIALECT_XML.name)
        for name in INCLUDES:
            shutil.copy2(pymavlink_definitions() / name, stage / name)
        # The module's DIALECT constant comes from the output file name: keep it fixed.
        staged_out = stage / GENERATED.name
        opts = mavgen.Opts(str(staged_out), wire_protocol=mavparse.PROTOCOL_2_0, language="Python3")
        log = io.StringIO()
        with contextlib.redirect_stdout(log):
            ok = mavgen.mavgen(opts, [str(stage / DIALECT_XML.name)])
        if not ok or not staged_out.exists():
            raise RuntimeError(f"mavgen failed:\n{log.getvalue()}")
        text = staged_out.read_text(encoding="utf-8")
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(header() + text, encoding="utf-8")
    return output


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=GENERATED)
    args = parser.parse_args(argv)
    print(build(args.output))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
