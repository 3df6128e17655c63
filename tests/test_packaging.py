"""The distribution installs under one ``subeps`` name: no top-level ``sim``, ``hil`` or ``tools``.

The design card's folders stay at the top of the repository; pyproject.toml maps each to a
subpackage of ``subeps``. A generic ``tools`` or ``sim`` module in a user's site-packages would
collide with other projects, so these tests check the mapping, the imports and a built wheel.
"""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("firmware_py", "hil", "sim", "tools")


def _tracked_python_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.split()
    return [ROOT / f for f in out if "generated" not in f]


def test_every_package_folder_is_listed_under_subeps() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    found = {"subeps." + str(p.parent.relative_to(ROOT)).replace("/", ".")
             for top in FOLDERS for p in (ROOT / top).rglob("__init__.py")}
    assert listed == found
    assert cfg["package-dir"] == {f"subeps.{f}": f for f in FOLDERS}


def test_no_module_imports_a_top_level_folder_name() -> None:
    bad = []
    for path in _tracked_python_files():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom)
                     and node.level == 0 else [])
            bad += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in names
                    if n.split(".")[0] in FOLDERS]
    assert not bad, "import these as subeps.<folder>: " + ", ".join(bad)


def test_the_wheel_holds_only_the_subeps_package(tmp_path) -> None:
    src = tmp_path / "src"           # a copy of the tracked files: no stale build/ goes in
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    for f in files:
        if (ROOT / f).is_file():
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(tmp_path), str(src)], check=True, capture_output=True)
    wheel = next(tmp_path.glob("subeps-*.whl"))
    tops = {n.split("/")[0] for n in zipfile.ZipFile(wheel).namelist()}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"subeps"}
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "subeps/sim/vehicles/suboff70.toml" in names
    assert "subeps/firmware_py/data/soe/suboff70.json" in names
    assert "subeps/hil/scenarios/depth_change_eps.toml" in names
