"""``subeps bench``: throughput and timing benchmarks that print figures and write results.

Each benchmark repeats its measurement, reports min / median / max (the machine is shared and
noisy), and writes a JSON results file. ``--baseline FILE`` prints the ratio of each median to
the same figure in an earlier results file run side by side.
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np

# Benchmarks defined in other modules: name -> "module:function(args) -> results dict".
EXTERNAL = {"sil": "subeps.tools.bench_sil:bench_sil", "soe": "subeps.tools.soe.bench:bench_soe",
            "campaign": "subeps.tools.campaign.bench:bench_campaign"}


def _stats(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values),
            "repeats": len(values)}


def bench_plant(args: argparse.Namespace) -> dict:
    """Single-vehicle and batch RK4 steps per second of the full suboff70 model."""
    from subeps.sim.trim import trim_level
    from subeps.sim.vehicle import load_vehicle

    v = load_vehicle(args.vehicle)
    trim = trim_level(v, 12.0, 150.0)
    x = trim.x.copy()
    u = trim.u.copy()
    u[v.input_index["blow_fwd"]] = 1.0                 # ballast, crossflow, propeller all live
    x[v.state_index["w_mps"]] = 0.3
    x[v.state_index["q_radps"]] = 0.01
    dt = 0.05
    v.step(x, u, dt, 10)                               # compile outside the timing
    steps = args.steps
    results: dict = {}

    runs = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        v.step(x, u, dt, steps)
        runs.append(steps / (time.perf_counter() - t0))
    results["single_steps_per_s_in_loop"] = _stats(runs)

    runs = []
    xs = x.copy()
    n_call = steps // 10
    for _ in range(args.repeats):
        xs[:] = x
        t0 = time.perf_counter()
        for _ in range(n_call):
            v.step_inplace(xs, u, dt, 1)
        runs.append(n_call / (time.perf_counter() - t0))
    results["single_steps_per_s_one_call_per_step"] = _stats(runs)

    for N in (1, 64, 1024, 8192):
        X0 = np.tile(x, (N, 1))
        U = np.tile(u, (N, 1))
        U[:, v.input_index["stern_plane_cmd_rad"]] = np.linspace(-0.3, 0.3, N)
        for per_call in (1, 50):
            n_steps = max(per_call, int(args.batch_vehicle_steps / N) // per_call * per_call)
            X = X0.copy()
            v.step_batch_inplace(X, U, dt, 1)
            runs = []
            for _ in range(args.repeats):
                X[:] = X0
                t0 = time.perf_counter()
                for _ in range(n_steps // per_call):
                    v.step_batch_inplace(X, U, dt, per_call)
                runs.append(N * n_steps / (time.perf_counter() - t0))
            results[f"batch_N{N}_vehicle_steps_per_s_{per_call}_steps_per_call"] = _stats(runs)
    results["targets"] = {"single_steps_per_s": 25_000,
                          "batch_N1024_vehicle_steps_per_s": 500_000}
    return results


def bench_firmware(args: argparse.Namespace) -> dict:
    """Tick compute time of the firmware (autopilot + EPS) flying the plant in one process.

    Only the ``tick`` call is timed (perf_counter_ns around it); the plant step between ticks is
    not. Manoeuvres keep the EPS busy: depth orders beyond the SOE, speed changes, a turn.
    Allocations per tick are measured separately with tracemalloc over 10,000 ticks.
    """
    import tracemalloc

    from subeps.firmware_py.eps import DATA_DIR, build_eps
    from subeps.firmware_py.firmware import Firmware
    from subeps.firmware_py.io import COMMAND_FIELDS, SENSOR_FIELDS
    from subeps.sim.trim import trim_level
    from subeps.sim.vehicle import load_vehicle

    soe = DATA_DIR / "soe" / f"{args.vehicle}.json"
    synthetic = Path(__file__).resolve().parents[1] / "tests/firmware/data/soe_synthetic.json"
    soe_path = soe if soe.exists() else synthetic
    v = load_vehicle(args.vehicle)
    t = trim_level(v, 12.0, 100.0)
    si = v.state_index
    cmd_idx = [v.input_index[n] for n in COMMAND_FIELDS]
    n_ticks = args.ticks
    times = np.empty(n_ticks, dtype=np.int64)
    fw = Firmware(args.vehicle, 20.0, eps=build_eps(args.vehicle, 0.05, soe_path=soe_path))
    x, u = t.x.copy(), t.u.copy()
    s = np.zeros(len(SENSOR_FIELDS))
    fb = np.zeros(3)
    orders = {0: dict(depth_m=280.0), 6000: dict(speed_kn=18.0), 12000: dict(heading_deg=90.0),
              18000: dict(depth_m=60.0, speed_kn=8.0)}
    perf = time.perf_counter_ns
    import gc
    import math
    # as the firmware process does: the tick allocates nothing, so the cyclic collector has
    # nothing to find and is switched off (its pauses would be the worst ticks)
    gc.collect()
    gc.freeze()
    gc_was = gc.isenabled()
    gc.disable()
    for k in range(n_ticks):
        if k % 24000 in orders:
            fw.set_orders(**orders[k % 24000])
        th, ph = x[si["theta_rad"]], x[si["phi_rad"]]
        s[0] = x[si["z_m"]]
        s[1] = (-x[0] * math.sin(th) + x[1] * math.cos(th) * math.sin(ph)
                + x[2] * math.cos(th) * math.cos(ph))
        s[2], s[3], s[4], s[5] = th, x[si["q_radps"]], ph, x[si["p_radps"]]
        s[6] = (x[si["psi_rad"]] + math.pi) % (2 * math.pi) - math.pi
        s[7], s[8], s[9] = x[si["r_radps"]], x[0], x[si["shaft_rpm"]]
        fb[0], fb[1], fb[2] = x[12], x[13], x[14]
        now = k * 0.05
        t0 = perf()
        fw.tick(now, s, now, fb)
        times[k] = perf() - t0
        u[cmd_idx] = fw.cmd
        v.step_inplace(x, u, 0.05, 1)
    if gc_was:
        gc.enable()
    us = times[1000:] / 1000.0
    tracemalloc.start()
    base = tracemalloc.get_traced_memory()[0]
    n_alloc = 10_000
    for k in range(n_ticks, n_ticks + n_alloc):
        now = k * 0.05
        fw.tick(now, s, now, fb)
    growth = tracemalloc.get_traced_memory()[0] - base
    tracemalloc.stop()
    pct = {p: float(np.percentile(us, p)) for p in (50, 99, 99.9)}
    return {
        "tick_us_p50": {"min": pct[50], "median": pct[50], "max": pct[50], "repeats": 1},
        "tick_us_p99": {"min": pct[99], "median": pct[99], "max": pct[99], "repeats": 1},
        "tick_us_p99_9": {"min": pct[99.9], "median": pct[99.9], "max": pct[99.9],
                          "repeats": 1},
        "tick_us_max": {"min": float(us.max()), "median": float(us.max()),
                        "max": float(us.max()), "repeats": 1},
        "ticks_timed": int(us.size),
        "traced_bytes_growth_over_10000_ticks": int(growth),
        "bytes_per_tick": growth / n_alloc,
        "soe_table": str(soe_path),
        "internal_errors": fw.internal_errors,
        "targets": {"tick_us_p99": 250, "tick_us_max": 1000, "allocations_per_tick": 0},
    }


BENCHMARKS = {"plant": bench_plant, "firmware": bench_firmware}


def _print(name: str, results: dict, baseline: dict | None) -> None:
    print(f"== subeps bench {name} ({platform.machine()}, {platform.python_version()}) ==")
    for key, val in results.items():
        if not isinstance(val, dict) or "median" not in val:
            continue
        line = (f"  {key:<58} median {val['median']:>12,.1f}   "
                f"min {val['min']:>12,.1f}   max {val['max']:>12,.1f}")
        base = (baseline or {}).get(key)
        if isinstance(base, dict) and base.get("median"):
            line += f"   x{val['median'] / base['median']:.2f} vs baseline"
        print(line)
    for key, val in results.items():
        if isinstance(val, int | float) and not isinstance(val, bool):
            print(f"  {key:<58} {val}")


def run(args: argparse.Namespace) -> int:
    if args.which in EXTERNAL:
        mod, fn = EXTERNAL[args.which].split(":")
        results = getattr(importlib.import_module(mod), fn)(args)
    else:
        results = BENCHMARKS[args.which](args)
    results["machine"] = {"platform": platform.platform(), "python": platform.python_version(),
                          "cpu_count": __import__("os").cpu_count()}
    baseline = json.loads(Path(args.baseline).read_text()) if args.baseline else None
    _print(args.which, results, baseline)
    out = Path(args.out or f"bench/results/{args.which}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"  wrote {out}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks: plant, firmware, soe, sil, campaign",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("which", choices=sorted(set(BENCHMARKS) | set(EXTERNAL)))
    p.add_argument("--ticks", type=int, default=100_000, help="firmware ticks to time")
    p.add_argument("--vehicle", default="suboff70")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--steps", type=int, default=20_000, help="single-vehicle steps per repeat")
    p.add_argument("--batch-vehicle-steps", type=float, default=200_000,
                   help="vehicle-steps per batch repeat")
    p.add_argument("--runs", type=int, default=10, help="campaign: runs per repeat")
    p.add_argument("--duration", type=float, default=None,
                   help="campaign: seconds per run (default: the campaign spec's)")
    p.add_argument("--seed", type=int, default=0, help="campaign: seed of the runs")
    p.add_argument("--baseline", help="an earlier results JSON to compare medians with")
    p.add_argument("--out", help="results file (default bench/results/WHICH.json)")
    p.set_defaults(func=run)
