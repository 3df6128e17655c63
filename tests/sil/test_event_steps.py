"""A scenario's faults take effect at the same steps in the compiled in-process runner, in the
per-step runner through a link's codec (the plant process's loop) and by the count a reader of
the scenario expects: from the first step at or after the start to the last one before the end.

Step times are µs stamps × 1e-6, often an ulp off k/rate_hz (step 154 at 20 Hz is
7.699999999999999 s); a link loss from 7.0 s for 0.7 s once lost 15 frames in the plant
process and 40 in the compiled runner, which read the loss at its chunk boundary (step 154) as
still active and kept it to the next event (the jam at 9 s).
"""

from __future__ import annotations

import numpy as np
import pytest

from subeps.hil.loop import run
from subeps.hil.scenario import load_scenario

RATE_HZ = 20.0
TEXT = """\
vehicle = "suboff70"
duration_s = 10.0
link = "mavlink"
seed = 5
[initial]
depth_m = 100.0
speed_kn = 10.0
[[faults]]
t_s = {loss_t}
kind = "link_loss"
duration_s = {loss_d}
[[faults]]
t_s = {drop_t}
kind = "sensor_dropout"
channel = "depth_m"
duration_s = {drop_d}
[[faults]]
t_s = 9.0
kind = "stern_plane_jam"
angle_deg = 5.0
"""


def steps(t: float, d: float) -> set[int]:
    return set(range(round(t * RATE_HZ), round((t + d) * RATE_HZ)))


@pytest.mark.reliability(area="Determinism",
                         row="fault windows ending between µs stamps (e.g. 7.0 s + 0.7 s)",
                         expected="the same steps lost / dropped in the compiled runner, the codec "
                                  "runner and by count")
@pytest.mark.parametrize("loss, drop", [((7.0, 0.7), (2.35, 0.45)),
                                        ((3.3, 0.1), (5.15, 0.3)),
                                        ((1.0, 1.0), (4.0, 1.0))])
def test_fault_windows_agree_in_every_runner(tmp_path, loss, drop) -> None:
    p = tmp_path / "events.toml"
    p.write_text(TEXT.format(loss_t=loss[0], loss_d=loss[1], drop_t=drop[0], drop_d=drop[1]))
    sc = load_scenario(p)
    compiled, wire = run(sc), run(sc, wire="mavlink")
    lost = steps(*loss)
    for rec in (compiled, wire):
        assert set(np.flatnonzero(rec.truth["stale"]).tolist()) == lost
        assert rec.plant_stats["lost_frames"] == len(lost)
        # the depth gauge reads NaN in the firmware exactly while it drops out or the link is
        # lost (the windows do not overlap)
        depth = rec.counters["validator"]["depth_m"]
        assert depth["nonfinite"] == len(lost) + len(steps(*drop)), depth
    assert compiled.counters["validator"] == wire.counters["validator"]
