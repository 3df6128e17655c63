"""Bad sensor values end to end: the plant's frames are corrupted in flight (in process, plant +
the firmware node as the firmware process runs it) and the boat must not notice.

tests/firmware/test_failsafe.py proves the tick's view (NaN / jump / pitch 90° counted, stale →
safe state → resume); this adds the closed loop: one corrupt frame per kind (NaN, ±inf, a
50 m depth jump, pitch 90° (a jump) and 91° (out of range), depth −100 m, speed 1e9, heading
99 rad) is rejected and counted and changes nothing the plant can see, and a 2 s NaN depth
enters the stale failsafe
0.5 s after the last good value and leaves it when good values return.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from subeps.firmware_py.firmware import Firmware
from subeps.hil.firmware_node import FirmwareNode
from subeps.hil.links.inproc import inproc_pair
from subeps.hil.plant import Plant
from subeps.hil.plant_process import wait_for
from subeps.hil.scenario import load_scenario
from subeps.tools.reliability import scenario_text

DT = 0.05
BAD = {                    # step -> corruption of that one frame
    100: {"depth_m": math.nan}, 120: {"pitch_rad": math.inf}, 140: {"speed_mps": -math.inf},
    160: {"depth_m": "+50"}, 180: {"pitch_rad": math.pi / 2}, 200: {"depth_m": -100.0},
    220: {"speed_mps": 1e9}, 240: {"q_radps": math.nan, "yaw_rad": 99.0},
    260: {"pitch_rad": math.radians(91.0)},
}
NAN_DEPTH = range(300, 340)          # 2 s of NaN depth


def fly(tmp_path, corrupt: bool) -> tuple[np.ndarray, FirmwareNode]:
    """The plant and the firmware node (as the firmware process runs it) in lockstep over an
    in-process link; returns the plant's truth rows and the node."""
    p = tmp_path / f"values_{corrupt}.toml"
    p.write_text(scenario_text(25.0, seed=5))
    sc = load_scenario(p).with_link("inproc")
    a, b = inproc_pair()
    plant = Plant(sc)
    node = FirmwareNode(Firmware(sc.vehicle, sc.rate_hz, eps=sc.eps), b)
    truth = []
    for k in range(sc.steps):
        plant.apply_faults(plant.time_s(k))
        f = plant.sensor_frame(k)
        if corrupt and k in BAD:
            kw = {n: (f.depth_m + 50.0 if v == "+50" else v) for n, v in BAD[k].items()}
            f = replace(f, **kw)
        if corrupt and k in NAN_DEPTH:
            f = replace(f, depth_m=math.nan)
        node.on_sensor(f)
        stale = plant.command(k, wait_for(a, k, 0.0))
        truth.append(plant.truth_row(k, stale).copy())
        plant.step()
    return np.concatenate(truth), node


@pytest.mark.reliability(area="Values", row="end to end (plant + firmware node): NaN / ±inf / "
                         "50 m jump / pitch 90° / out-of-range frames in flight, then 2 s of "
                         "NaN depth", expected="each rejected and counted by field and reason; "
                         "the boat's path unchanged; the NaN depth enters the stale failsafe "
                         "0.5 s after the last good value and leaves it at the first good one")
def test_bad_values_end_to_end(tmp_path) -> None:
    clean, _ = fly(tmp_path, False)
    truth, node = fly(tmp_path, True)
    c = node.fw.counters()
    v = c["validator"]
    assert node.errors == 0 and c["internal_errors"] == 0
    assert v["depth_m"]["nonfinite"] == 1 + len(NAN_DEPTH)
    assert v["depth_m"]["jump"] == 1 and v["depth_m"]["out_of_range"] == 1
    assert v["pitch_rad"]["nonfinite"] == 1 and v["pitch_rad"]["jump"] == 1   # 90° in a tick
    assert v["pitch_rad"]["out_of_range"] == 1                                # 91°
    assert v["speed_mps"]["nonfinite"] == 1 and v["speed_mps"]["out_of_range"] == 1
    assert v["q_radps"]["nonfinite"] == 1 and v["yaw_rad"]["out_of_range"] == 1
    events = node.events.events
    modes = [e for e in events if "mode" in e]
    assert [e["mode"] for e in modes] == ["FAILSAFE", "NORMAL"]
    t_last_good = (NAN_DEPTH[0] - 1) * DT
    assert 0.5 <= modes[0]["t_s"] - t_last_good <= 0.5 + 2 * DT       # stale after 0.5 s
    assert abs(modes[1]["t_s"] - NAN_DEPTH[-1] * DT - DT) <= DT + 1e-9  # left at first good
    assert c["failsafe_entries"] == 1
    cmd = np.stack([truth[n] for n in ("stern_plane_cmd_rad", "sail_plane_cmd_rad",
                                       "rudder_cmd_rad", "rpm_cmd")], axis=1)
    assert np.all(np.isfinite(cmd))
    z, z0 = truth["z_m"], clean["z_m"]
    # single corrupt frames: the boat's path is the clean one until the NaN-depth episode
    assert np.max(np.abs(z[:NAN_DEPTH[0]] - z0[:NAN_DEPTH[0]])) < 0.05
    assert np.max(np.abs(z - z0)) < 2.0                                # and stays close after
