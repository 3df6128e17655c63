"""``subeps bench sil`` smoke test: a tiny configuration returns sane figures."""

from __future__ import annotations

import argparse
import math

from subeps.tools.bench_sil import bench_sil


def test_bench_sil_smoke() -> None:
    args = argparse.Namespace(repeats=1, out=None, baseline=None, vehicle="suboff70",
                              sil_duration_s=10.0, sil_rt_duration_s=2.0,
                              sil_links=("mavlink",))
    r = bench_sil(args)
    for key in ("lockstep_x_realtime", "lockstep_wall_s_incl_startup", "rtt_us_p50",
                "rtt_us_p99", "rt_jitter_us_p50", "rt_jitter_us_p99", "rt_jitter_us_max"):
        fig = r[f"mavlink_{key}"]
        assert set(fig) == {"min", "median", "max", "repeats"} and fig["repeats"] == 1, key
        assert math.isfinite(fig["median"]) and fig["median"] >= 0, (key, fig)
    assert r["mavlink_lockstep_x_realtime"]["median"] > 2.0
    assert r["mavlink_rtt_us_p50"]["median"] <= r["mavlink_rtt_us_p99"]["median"] < 1e6
    assert (r["mavlink_lockstep_wall_s_incl_startup"]["median"]
            > r["mavlink_lockstep_loop_wall_s"]["median"])
    assert r["mavlink_rt_jitter_us_max"]["median"] < 50_000
    assert r["load_avg_1min_start"] >= 0 and r["repeats_used"] == 1
    assert all(not run["plant_error"] for run in r["runs"].values())
