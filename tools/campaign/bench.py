"""``subeps bench campaign``: µs per closed-loop tick and runs per second of the campaign.

Flies ``--runs`` campaign runs (default spec, ``--duration`` s each, seed ``--seed``) in this
process, ``--repeats`` times, after one warm-up run (JIT caches, file reads). Per repeat:
µs per closed-loop tick (firmware tick + plant step + sensor model + the runner's records +
the verdict), the verdict's share of it, and runs per second scaled to the campaign's 300 s
runs. The budget: ≤ 50 µs per tick per core, i.e. 10,000 runs of 300 s at 20 Hz in
30 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import statistics
import time


def _stats(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values),
            "repeats": len(values)}


def bench_campaign(args: argparse.Namespace) -> dict:
    from subeps.hil.loop import run
    from subeps.tools.campaign.envelope import load_envelope
    from subeps.tools.campaign.sample import sample_run
    from subeps.tools.campaign.spec import load_campaign_spec
    from subeps.tools.campaign.verdict import judge

    spec = load_campaign_spec()
    full_s = spec["run"]["duration_s"]
    duration = getattr(args, "duration", None) or full_s
    spec["run"]["duration_s"] = duration
    c = spec["casualty"]
    c["onset_s_min"] = min(c["onset_s_min"], 0.2 * duration)
    c["tail_s"] = min(c["tail_s"], 0.5 * duration)
    env = load_envelope(args.vehicle)
    runs = getattr(args, "runs", None) or 10
    seed = getattr(args, "seed", None) or 0
    scenarios = [sample_run(spec, env, seed, i)[0] for i in range(runs)]
    judge(run(scenarios[0]), env, spec["verdict"])                      # warm-up
    us_tick, us_judge, runs_per_s = [], [], []
    for _ in range(args.repeats):
        t_loop = t_judge = 0.0
        ticks = 0
        t0 = time.perf_counter()
        for sc in scenarios:
            a = time.perf_counter()
            rec = run(sc)
            b = time.perf_counter()
            judge(rec, env, spec["verdict"])
            t_loop += b - a
            t_judge += time.perf_counter() - b
            ticks += len(rec.truth)
        wall = time.perf_counter() - t0
        us_tick.append(1e6 * wall / ticks)
        us_judge.append(1e6 * t_judge / ticks)
        runs_per_s.append(runs / wall * duration / full_s)
    return {"us_per_closed_loop_tick": _stats(us_tick),
            "verdict_us_per_tick": _stats(us_judge),
            "runs_per_s_of_300s_one_core": _stats(runs_per_s),
            "runs": runs, "duration_s": duration, "seed": seed,
            "targets": {"us_per_closed_loop_tick": 50.0,
                        "runs_per_s_of_300s_one_core": 10_000 / 1800 / 2}}
