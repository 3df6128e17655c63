"""Real-time SIL: the firmware ticks on its own clock, so a link loss makes its sensor frames stale
(frame time stops while its clock runs) and it enters and leaves the failsafe; tick jitter and
the ballast status are reported."""

from __future__ import annotations

import pytest

from subeps.firmware_py.timing import STAGES
from subeps.hil.scenario import load_scenario
from subeps.hil.sil import run_sil

LOSS = """\
lockstep = false
[[faults]]
t_s = 2.0
kind = "link_loss"
duration_s = 2.0
"""


@pytest.mark.reliability(area="Links",
                         row="real time, 2 s link loss (MAVLink and CAN)",
                         expected="the firmware on its own clock enters the failsafe 0.5 s "
                                  "after the last frame and leaves it when frames return")
@pytest.mark.parametrize("link", ["mavlink", "can"])
def test_realtime_link_loss_enters_and_leaves_failsafe(short_scenario, tmp_path, link) -> None:
    text = short_scenario(link, duration=6.0).read_text()
    head, _, rest = text.partition("[initial]")
    p = tmp_path / "rt_loss.toml"
    p.write_text(head + LOSS.split("[[faults]]")[0] + "[initial]" + rest
                 + "[[faults]]" + LOSS.split("[[faults]]")[1])
    s = run_sil(load_scenario(p), tmp_path / "run", make_plot=False, timeout_s=30.0)
    assert not s["lockstep"] and s["steps"] == 120 and not s["plant_error"]
    assert s["lost_frames"] == 40                        # 2 s at 20 Hz, nothing sent
    fs = [e for e in s["modes"] if e["mode"] == "FAILSAFE"]
    back = [e for e in s["modes"] if e["mode"] == "NORMAL"]
    assert len(fs) == 1 and 2.4 < fs[0]["t_s"] < 2.8, s["modes"]    # 0.5 s stale timeout
    assert len(back) == 1 and 4.0 <= back[0]["t_s"] < 4.4, s["modes"]
    assert any(t.startswith("MODE FAILSAFE") for t in s["statustexts"])
    assert any("sensor_stale" in e["failsafe"] for e in s["failsafes"])
    assert s["ticks"] >= 115 and s["firmware_loop_errors"] == 0   # ticked through the loss
    jit = s["tick_jitter_us"]
    assert jit["n"] == s["ticks"] and 0 <= jit["p50"] <= jit["p99"] <= jit["max"] < 50_000
    assert s["ballast_status_msgs"] >= 4 and s["min_hp_air_bar"] > 100.0
    assert s["min_mbt_water_frac"] > 0.9                 # no blow: tanks full
    # real time: every tick counted against the vehicle's timing budget (counts, not times)
    assert set(s["timing_overruns"]) == {*STAGES, "tick"}
    assert all(isinstance(n, int) and 0 <= n <= s["ticks"] for n in s["timing_overruns"].values())
