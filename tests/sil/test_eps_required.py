"""A firmware asked to protect the boat either has its EPS or does not start: ``--eps on`` with
an EPS that cannot be built exits rc 2 with the reason on stderr before it binds a link, and
:func:`subeps.hil.loop.run` cannot be given such a firmware; with the EPS off the EPS data are
not read. A firmware without its own data files (``--vehicle npsauv2``: a plant, no firmware)
refuses the same way, and ``run_sil`` reports why."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from subeps.firmware_py.firmware import Firmware
from subeps.firmware_py.record import ParameterError
from subeps.hil.loop import run
from subeps.hil.scenario import load_scenario
from subeps.hil.sil import run_sil

ROOT = Path(__file__).resolve().parents[2]


def firmware(tmp_path, *args: str) -> subprocess.CompletedProcess:
    """The firmware process with ``args``; ``--steps 0``: it stops right after READY."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "subeps.hil.firmware_process", *args,
                           "--steps", "0", "--out", str(tmp_path / "fw")], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


def bad_soe(tmp_path) -> Path:
    p = tmp_path / "soe" / "suboff70.json"
    p.parent.mkdir()
    p.write_text('{"speed_kn": [2.0, 4.0], "z_max_m": [')       # torn file
    return p


@pytest.mark.reliability(area="Start-up",
                         row="--eps on with an unreadable SOE table",
                         expected="the firmware exits rc 2 before READY, naming the file; "
                                  "hil.loop.run raises before a step")
def test_eps_on_with_an_unreadable_soe_refuses_to_start(tmp_path) -> None:
    soe = bad_soe(tmp_path)
    r = firmware(tmp_path, "--eps", "on", "--soe", str(soe))
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "READY" not in r.stdout
    assert r.stderr.startswith("firmware: cannot start") and str(soe) in r.stderr, r.stderr


@pytest.mark.reliability(area="Start-up",
                         row="--eps off with an unreadable SOE table",
                         expected="starts (the EPS data are not read)")
def test_eps_off_does_not_read_the_soe(tmp_path) -> None:
    r = firmware(tmp_path, "--eps", "off", "--soe", str(bad_soe(tmp_path)))
    assert r.returncode == 0, r.stderr
    assert "READY" in r.stdout and "EPS off" in r.stdout


@pytest.mark.reliability(area="Start-up",
                         row="--eps on with an unreadable SOE table",
                         expected="the firmware exits rc 2 before READY, naming the file; "
                                  "hil.loop.run raises before a step")
def test_in_process_run_with_an_unbuildable_eps_raises(tmp_path) -> None:
    sc = replace(load_scenario("depth_change_eps"), duration_s=1.0)
    assert sc.eps
    soe = bad_soe(tmp_path)
    with pytest.raises(ParameterError, match=re.escape(str(soe))):
        run(sc, tmp_path / "run", firmware=Firmware(sc.vehicle, sc.rate_hz, eps=sc.eps,
                                                    soe_path=soe))
    assert not (tmp_path / "run").exists()                 # nothing flown, nothing written


@pytest.mark.reliability(area="Start-up",
                         row="--eps off with an unreadable SOE table",
                         expected="starts (the EPS data are not read)")
def test_in_process_run_with_the_eps_off_ignores_the_soe(tmp_path) -> None:
    sc = replace(load_scenario("depth_change_no_eps"), duration_s=1.0)
    assert not sc.eps
    rec = run(sc, firmware=Firmware(sc.vehicle, sc.rate_hz, eps=sc.eps,
                                    soe_path=bad_soe(tmp_path)))
    assert len(rec.truth) == 20 and rec.eps_note == "EPS off"


@pytest.mark.reliability(area="Start-up",
                         row="a firmware without its data files (npsauv2)",
                         expected="exits rc 2 naming the file; run_sil reports why and starts no "
                                  "plant")
@pytest.mark.parametrize("eps", ["on", "off"])
def test_firmware_without_its_data_refuses_to_start(tmp_path, eps) -> None:
    r = firmware(tmp_path, "--vehicle", "npsauv2", "--eps", eps)
    assert r.returncode == 2 and "READY" not in r.stdout
    assert r.stderr.startswith("firmware: cannot start") and "nav_npsauv2.toml" in r.stderr


@pytest.mark.reliability(area="Start-up",
                         row="a firmware without its data files (npsauv2)",
                         expected="exits rc 2 naming the file; run_sil reports why and starts no "
                                  "plant")
def test_run_sil_says_why_the_firmware_did_not_start(tmp_path) -> None:
    p = tmp_path / "nps.toml"
    p.write_text('vehicle = "npsauv2"\nduration_s = 2.0\n[initial]\ndepth_m = 20.0\n'
                 'speed_kn = 3.0\n')
    with pytest.raises(RuntimeError, match=r"did not start \(rc=2\).*nav_npsauv2\.toml"):
        run_sil(load_scenario(p), tmp_path / "run", make_plot=False, timeout_s=60.0)
    assert not (tmp_path / "run" / "plant_truth.bin").exists()   # no plant was started
