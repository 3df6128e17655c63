"""Shared helpers for the SIL tests: short scenario files written into a temp folder."""

from __future__ import annotations

from pathlib import Path

import pytest

SHORT = """\
vehicle = "suboff70"
duration_s = {duration}
link = "{link}"
seed = 7
[initial]
depth_m = 100.0
speed_kn = 12.0
[[orders]]
t_s = 1.0
depth_m = 110.0
"""


@pytest.fixture
def short_scenario(tmp_path: Path):
    """Factory: path of an 80 s (default) depth-change scenario on ``link``."""

    def make(link: str = "mavlink", duration: float = 80.0, extra: str = "") -> Path:
        p = tmp_path / f"short_{link}.toml"
        p.write_text(SHORT.format(link=link, duration=duration) + extra)
        return p

    return make
