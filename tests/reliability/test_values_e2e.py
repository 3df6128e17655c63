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

from subeps.hil.firmware_process import FirmwareNode
from subeps.hil.links.inproc import inproc_pair
from subeps.hil.plant_process import Plant, wait_for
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


def fly(tmp_path, corrupt: bool) -> tuple[Plant, FirmwareNode]:
    p = tmp_path / f"values_{corrupt}.toml"
    p.write_text(scenario_text(25.0, seed=5))
    sc = load_scenario(p).with_link("inproc")
    a, b = inproc_pair()
    plant, node = Plant(sc), FirmwareNode(sc, b)
    for k in range(sc.steps):
        f = plant.sensor_frame(k)
        if corrupt and k in BAD:
            kw = {n: (f.depth_m + 50.0 if v == "+50" else v) for n, v in BAD[k].items()}
            f = replace(f, **kw)
        if corrupt and k in NAN_DEPTH:
            f = replace(f, depth_m=math.nan)
        a.send(f)
        node.on_sensor(b.recv(0.0))
        plant.record(k, plant.command(k, wait_for(a, k, 0.0)))
        plant.step()
    return plant, node


def test_bad_values_end_to_end(tmp_path) -> None:
    clean_plant, _ = fly(tmp_path, False)
    plant, node = fly(tmp_path, True)
    c = node.fw.counters()
    v = c["validator"]
    assert node.errors == 0 and c["internal_errors"] == 0
    assert v["depth"]["nonfinite"] == 1 + len(NAN_DEPTH)
    assert v["depth"]["jump"] == 1 and v["depth"]["out_of_range"] == 1
    assert v["pitch"]["nonfinite"] == 1 and v["pitch"]["jump"] == 1        # 90° in a tick
    assert v["pitch"]["out_of_range"] == 1                                  # 91°
    assert v["speed"]["nonfinite"] == 1 and v["speed"]["out_of_range"] == 1
    assert v["pitch_rate"]["nonfinite"] == 1 and v["heading"]["out_of_range"] == 1
    modes = [e for e in node.events if "mode" in e]
    assert [e["mode"] for e in modes] == ["FAILSAFE", "NORMAL"]
    t_last_good = (NAN_DEPTH[0] - 1) * DT
    assert 0.5 <= modes[0]["t_s"] - t_last_good <= 0.5 + 2 * DT       # stale after 0.5 s
    assert abs(modes[1]["t_s"] - NAN_DEPTH[-1] * DT - DT) <= DT + 1e-9  # left at first good
    assert c["failsafe_entries"] == 1
    z = np.array([r[1] for r in plant.rows])
    z0 = np.array([r[1] for r in clean_plant.rows])
    cmd = np.array([r[10:14] for r in plant.rows])
    assert np.all(np.isfinite(cmd))
    # single corrupt frames: the boat's path is the clean one until the NaN-depth episode
    assert np.max(np.abs(z[:NAN_DEPTH[0]] - z0[:NAN_DEPTH[0]])) < 0.05
    assert np.max(np.abs(z - z0)) < 2.0                                # and stays close after
