"""One copy of each shared definition: units and helpers are declared once and imported.

A second copy of a constant or helper drifts (a knot of 0.514444 m/s beside one of 1852/3600
puts the plant and the firmware 0.9 ppm apart); these tests find literal copies in the source.
"""

from __future__ import annotations

import ast
from pathlib import Path

from subeps.firmware_py.signals import KNOT_MPS

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("firmware_py", "hil", "sim", "tools", "tests")


def _sources() -> list[Path]:
    return [p for top in FOLDERS for p in sorted((ROOT / top).rglob("*.py"))
            if "generated" not in p.parts]


def _number_literals(path: Path) -> list[tuple[int, float]]:
    tree = ast.parse(path.read_text(), str(path))
    return [(n.lineno, float(n.value)) for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and type(n.value) in (int, float)]


def test_the_knot_is_declared_once() -> None:
    """No literal knot (m/s per kn, kn per m/s, or the 1852 m of the nautical mile) outside
    ``signals.KNOT_MPS``."""
    skip = (ROOT / "firmware_py" / "signals.py", Path(__file__))
    copies = [f"{p.relative_to(ROOT)}:{line}: {v}" for p in _sources() if p not in skip
              for line, v in _number_literals(p)
              if v == 1852.0 or abs(v - KNOT_MPS) < 1e-3 or abs(v - 1.0 / KNOT_MPS) < 1e-3]
    assert not copies, copies


def test_the_plant_trims_at_the_firmware_knot() -> None:
    """A scenario's start speed in knots means the same m/s to the plant as to the firmware."""
    from subeps.sim.trim import trim_level
    from subeps.sim.vehicle import load_vehicle

    vehicle = load_vehicle("suboff70")
    t = trim_level(vehicle, 7.0, 100.0)
    assert t.x[vehicle.state_index["u_mps"]] == 7.0 * KNOT_MPS
