"""``subeps bench sil``: SIL speed and timing with real plant and firmware processes.

For each link (MAVLink over UDP, CAN over our 127.0.0.1 loopback hub):

* **lockstep speed**: the default scenario (``hil/scenarios/depth_change_eps.toml``, 180 s
  simulated) flown in lockstep; ``lockstep_x_realtime`` is simulated time / wall time of the
  control loop only (the plant's loop, after both processes have started and compiled), and
  ``lockstep_wall_s_incl_startup`` the whole run as the caller sees it (spawn, JIT, logs);
* **round trip**: from those runs, the plant-side time from sending SensorFrame k until
  ActuatorFrame k arrives (``rtt_us_p50`` / ``rtt_us_p99`` / ``rtt_us_max`` per run);
* **real-time jitter**: the same scenario shortened to ``sil_rt_duration_s`` (default 20 s) in
  real-time mode; the firmware's tick start minus its ideal time at the scenario rate
  (``rt_jitter_us_p50`` / ``p99`` / ``max`` per run).

Each figure is a {min, median, max, repeats} over the repeats (capped at :data:`MAX_REPEATS`:
a lockstep run takes ~10 s and a real-time run its duration). The machine is shared, so the
1-minute load average is recorded before and after. Optional Namespace attributes (for the
smoke test): ``sil_scenario``, ``sil_duration_s``, ``sil_rt_duration_s``, ``sil_links``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
from dataclasses import replace
from pathlib import Path

DEFAULT_SCENARIO = "depth_change_eps"
MAX_REPEATS = 3
LINKS = ("mavlink", "can")
TARGET_X_REALTIME = 50.0


def _stats(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values),
            "repeats": len(values)}


def _load() -> float:
    return os.getloadavg()[0]


def bench_sil(args: argparse.Namespace) -> dict:
    from subeps.hil.scenario import load_scenario, write_scenario
    from subeps.hil.sil import run_sil

    requested = int(getattr(args, "repeats", MAX_REPEATS) or 1)
    repeats = max(1, min(requested, MAX_REPEATS))
    base = load_scenario(getattr(args, "sil_scenario", None) or DEFAULT_SCENARIO)
    if getattr(args, "sil_duration_s", None):
        base = replace(base, duration_s=float(args.sil_duration_s))
    rt_duration = float(getattr(args, "sil_rt_duration_s", None) or 20.0)
    links = tuple(getattr(args, "sil_links", None) or LINKS)
    results: dict = {"load_avg_1min_start": _load()}
    checks: dict = {}
    with tempfile.TemporaryDirectory(prefix="bench_sil_") as tmp:
        for link in links:
            # the processes read their scenario from a file: write the derived ones
            sc = write_scenario(replace(base.with_link(link), lockstep=True),
                                Path(tmp) / f"{base.name}_{link}_lockstep.toml")
            runs: dict[str, list[float]] = {}
            for r in range(repeats):
                s = run_sil(sc, Path(tmp) / f"{link}_lockstep_{r}", make_plot=False)
                rtt = s["rtt_us"]
                for key, val in (("lockstep_x_realtime", s["realtime_factor"]),
                                 ("lockstep_loop_wall_s", s["loop_wall_s"]),
                                 ("lockstep_wall_s_incl_startup", s["wall_s"]),
                                 ("rtt_us_p50", rtt["p50"]), ("rtt_us_p99", rtt["p99"]),
                                 ("rtt_us_max", rtt["max"])):
                    runs.setdefault(key, []).append(float(val))
                checks[f"{link}_lockstep_{r}"] = {
                    "steps": s["steps"], "ticks": s["ticks"], "timed_out": s["timed_out"],
                    "dropped_frames": s["dropped_frames"], "plant_error": s["plant_error"]}
            rt = write_scenario(replace(sc, lockstep=False,
                                        duration_s=min(rt_duration, sc.duration_s)),
                                Path(tmp) / f"{base.name}_{link}_realtime.toml")
            for r in range(repeats):
                s = run_sil(rt, Path(tmp) / f"{link}_realtime_{r}", make_plot=False)
                jit = s["tick_jitter_us"]
                for key, val in (("rt_jitter_us_p50", jit.get("p50")),
                                 ("rt_jitter_us_p99", jit.get("p99")),
                                 ("rt_jitter_us_max", jit.get("max")),
                                 ("rt_plant_x_realtime", s["realtime_factor"])):
                    runs.setdefault(key, []).append(float("nan") if val is None else val)
                checks[f"{link}_realtime_{r}"] = {
                    "steps": s["steps"], "ticks": s["ticks"], "overruns": s["tick_overruns"],
                    "dropped_frames": s["dropped_frames"], "plant_error": s["plant_error"]}
            for key, vals in runs.items():
                results[f"{link}_{key}"] = _stats(vals)
    results["load_avg_1min_end"] = _load()
    results["repeats_requested"] = requested
    results["repeats_used"] = repeats
    results["note"] = (f"repeats capped at {MAX_REPEATS} (each lockstep run ~10 s wall, each "
                       f"real-time run {rt_duration:g} s)" if requested > repeats else "")
    results["scenario"] = str(base.path)
    results["simulated_s"] = base.duration_s
    results["rate_hz"] = base.rate_hz
    results["rt_duration_s"] = rt_duration
    results["runs"] = checks
    results["targets"] = {"lockstep_x_realtime": TARGET_X_REALTIME}
    for link in links:
        fig = results.get(f"{link}_lockstep_x_realtime")
        if fig:
            results[f"{link}_meets_lockstep_target"] = fig["median"] >= TARGET_X_REALTIME
    print(f"  sil: {repeats} repeat(s) per figure; load average (1 min) "
          f"{results['load_avg_1min_start']:.2f} -> {results['load_avg_1min_end']:.2f}"
          + (f"; {results['note']}" if results["note"] else ""))
    return results
