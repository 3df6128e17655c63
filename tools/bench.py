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
            "campaign": "subeps.tools.campaign.bench:bench_campaign",
            "firmware": "subeps.tools.bench_firmware:bench_firmware"}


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


BENCHMARKS = {"plant": bench_plant}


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
    if "table" in results:
        print(results["table"])
    _print(args.which, results, baseline)
    name = results.get("results_name", args.which)
    out = Path(args.out).with_suffix(".json") if args.out else Path(f"bench/results/{name}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"  wrote {out}")
    # a benchmark gate (subeps bench firmware --budget): non-zero when a figure exceeds it
    return 0 if results.get("gate", {}).get("passed", True) else 1


def register(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks: plant, firmware, soe, sil, campaign",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("which", choices=sorted(set(BENCHMARKS) | set(EXTERNAL)))
    p.add_argument("--vehicle", default="suboff70")
    p.add_argument("--rate", type=float, default=20.0, help="firmware: tick rate [Hz]")
    p.add_argument("--budget", default=None,
                   help="firmware: timing budget file (default firmware_py/data/"
                   "budget_VEHICLE.toml); exit 1 when a p99 exceeds it")
    p.add_argument("--paths", default=None,
                   help="firmware: worst paths to fly, comma-separated (default: all)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--steps", type=int, default=20_000, help="single-vehicle steps per repeat")
    p.add_argument("--batch-vehicle-steps", type=float, default=200_000,
                   help="vehicle-steps per batch repeat")
    p.add_argument("--runs", type=int, default=10, help="campaign: runs per repeat")
    p.add_argument("--duration", type=float, default=None,
                   help="campaign: seconds per run (default: the campaign spec's); firmware: "
                   "seconds of the ordinary flight (default 300)")
    p.add_argument("--seed", type=int, default=0, help="campaign: seed of the runs")
    p.add_argument("--baseline", help="an earlier results JSON to compare medians with")
    p.add_argument("--out", help="results file (default bench/results/WHICH.json)")
    p.set_defaults(func=run)
