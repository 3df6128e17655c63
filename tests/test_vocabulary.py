"""One copy of each shared definition: units and helpers are declared once and imported.

A second copy of a constant or helper drifts (a knot of 0.514444 m/s beside one of 1852/3600
puts the plant and the firmware 0.9 ppm apart); these tests find literal copies in the source.
"""

from __future__ import annotations

import ast
import math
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


def _nested_min_max(path: Path) -> list[int]:
    """Lines of min(max(…)) / max(min(…)) and np.minimum(np.maximum(…)) clips."""
    pairs = {("min", "max"), ("max", "min"), ("minimum", "maximum"), ("maximum", "minimum")}

    def name(n: ast.AST) -> str:
        f = n.func if isinstance(n, ast.Call) else None
        return f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""

    return [n.lineno for n in ast.walk(ast.parse(path.read_text(), str(path)))
            if isinstance(n, ast.Call) and any((name(n), name(a)) in pairs for a in n.args)]


def test_kernels_clip_with_the_one_helper() -> None:
    """The firmware clips with ``arith.clip``, the plant with ``sim.physics.saturation.clip``
    (or ``np.clip`` on arrays); no hand-written min/max clip beside them."""
    files = [*(ROOT / "firmware_py").glob("*.py"), *(ROOT / "sim" / "models").glob("*.py"),
             *(ROOT / "sim" / "physics").glob("*.py"), ROOT / "sim" / "sensors.py",
             ROOT / "sim" / "casualty.py"]
    found = [f"{p.relative_to(ROOT)}:{line}" for p in sorted(files) for line in _nested_min_max(p)]
    assert not found, found


def test_the_two_clips_agree() -> None:
    """Both packages' clips: NaN stays NaN, a signed zero inside the range is kept, the lower
    bound wins a crossed range, a NaN bound does not bind (what ``min(max(x, lo), hi)`` gives
    for lo ≤ hi, which the kernels they replace relied on)."""
    from subeps.firmware_py.arith import clip as fw_clip
    from subeps.sim.physics.saturation import clip as plant_clip

    nan = float("nan")
    for clip in (fw_clip, plant_clip):
        assert math.isnan(clip(nan, -1.0, 1.0))
        assert math.copysign(1.0, clip(-0.0, -1.0, 1.0)) == -1.0
        assert clip(-0.0, 0.0, 1.0) == 0.0
        assert clip(3.0, -1.0, 1.0) == 1.0 and clip(-3.0, -1.0, 1.0) == -1.0
        assert clip(0.5, 1.0, -1.0) == 1.0
        assert clip(0.5, nan, 0.25) == 0.25 and clip(0.5, -1.0, nan) == 0.5
        for x in (-2.0, -0.5, 0.0, 0.7, 5.0, math.inf, -math.inf):
            for lo, hi in ((-1.0, 1.0), (0.0, 1.0), (-math.inf, 0.3), (0.0, 0.0)):
                assert clip(x, lo, hi) == min(max(x, lo), hi)
