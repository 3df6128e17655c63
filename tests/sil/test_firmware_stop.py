"""Stopping the firmware process: SIGTERM is a clean stop (rc 0, summary written) however many
times it is sent, as a supervisor that repeats its stop request does (``hil.sil`` once did, and
a repeat that landed while Python was shutting down killed the process with rc -15)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from subeps.hil.sil import read_line

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = """\
vehicle = "suboff70"
duration_s = 5.0
link = "mavlink"
seed = 3
[initial]
depth_m = 100.0
speed_kn = 10.0
"""


@pytest.mark.reliability(area="Processes", row="SIGTERM repeated every 5 ms until the "
                         "firmware process exits", expected="rc 0, firmware_summary.json written")
def test_repeated_sigterm_is_one_clean_stop(tmp_path) -> None:
    from subeps.hil.scenario import load_scenario
    from subeps.hil.sil import firmware_args

    p = tmp_path / "sc.toml"
    p.write_text(SCENARIO)
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    fw = subprocess.Popen([sys.executable, "-m", "subeps.hil.firmware_process",
                           *firmware_args(load_scenario(p)), "--out", str(out)], cwd=ROOT,
                          env=env, stdout=subprocess.PIPE,
                          stderr=open(tmp_path / "fw.err", "w"), text=True)  # noqa: SIM115
    try:
        read_line(fw, "READY", 60.0)
        deadline = time.monotonic() + 30.0
        while fw.poll() is None and time.monotonic() < deadline:
            fw.send_signal(signal.SIGTERM)
            time.sleep(0.005)
        assert fw.wait(timeout=5.0) == 0, (tmp_path / "fw.err").read_text()[-2000:]
    finally:
        if fw.poll() is None:
            fw.kill()
            fw.wait(timeout=5.0)
    summary = json.loads((out / "firmware_summary.json").read_text())
    assert summary["ticks"] == 0
