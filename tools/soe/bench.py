"""``subeps bench soe``: time the default SOE end to end and how it scales.

Measures (after a warm-up that compiles the integrator):

- the default SOE end to end in process (sweep, table, JSON/CSV/histories, plots): wall time,
  scenarios (casualty runs) per second and vehicle-steps per second of the sweep;
- the robust SOE of ``--samples`` perturbed vehicles (default 20; 0 skips it) after the
  nominal one: wall time, vehicle-steps, rounds;
- growth with the number of speeds: the default spec on 2, 4 and 8 speeds spread over its
  range (time per speed should stay flat: the work is linear in the number of speeds);
- growth with the number of depths: one batch of N start depths of the jam to dive at 12 kn,
  N = 8 … 64 (time per start should stay flat or fall as the batch fills both threads).

:func:`bench_soe` returns the results dict that ``tools.bench`` prints and writes as JSON;
``python -m subeps.tools.soe.bench`` runs it on its own and writes ``bench/results/soe.json``.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np


def _stats(values: list[float]) -> dict:
    return {"min": min(values), "median": statistics.median(values), "max": max(values),
            "repeats": len(values)}


def _slope_check(xs: list[float], ts: list[float]) -> dict:
    """Least-squares line t = a + b·x and the largest deviation from it (fraction of t)."""
    b, a = np.polyfit(np.array(xs, float), np.array(ts, float), 1)
    fit = a + b * np.array(xs, float)
    dev = float(np.max(np.abs(fit - np.array(ts)) / np.array(ts)))
    return {"intercept_s": float(a), "slope_s_per_unit": float(b), "max_rel_deviation": dev}


def bench_soe(args: argparse.Namespace) -> dict:
    from subeps.sim import casualty
    from subeps.sim.vehicle import load_vehicle
    from subeps.tools.soe.cli import build
    from subeps.tools.soe.spec import load_spec, resolve
    from subeps.tools.soe.sweep import in_process_executor, sweep

    vehicle_name = getattr(args, "vehicle", "suboff70")
    repeats = max(1, min(int(getattr(args, "repeats", 1) or 1), 5))
    v = load_vehicle(vehicle_name)
    spec = load_spec(getattr(args, "spec", None))
    res = resolve(spec, v)
    t0 = time.perf_counter()
    casualty.run(v, res.scenarios["jam_dive"], [12.0], [100.0])
    warm = time.perf_counter() - t0
    print(f"== subeps bench soe ({vehicle_name}): warm-up (numba compile) {warm:.1f} s")

    results: dict = {"vehicle": vehicle_name, "spec": spec["name"], "warmup_s": warm}
    walls, sweeps, rates, steps_rates = [], [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            out = build(vehicle_name, getattr(args, "spec", None), Path(tmp), progress=False,
                        quiet=True)
        raw = out["raw"]
        walls.append(out["wall_s"])
        sweeps.append(raw["wall_s"])
        rates.append(raw["n_runs"] / raw["wall_s"])
        steps_rates.append(raw["n_steps"] / raw["wall_s"])
    results["default_soe_wall_s"] = _stats(walls)
    results["default_soe_sweep_s"] = _stats(sweeps)
    results["default_soe_scenarios_per_s"] = _stats(rates)
    results["default_soe_vehicle_steps_per_s"] = _stats(steps_rates)
    results["default_soe_runs"] = raw["n_runs"]
    results["default_soe_speeds"] = len(raw["speeds"])
    print(f"  default SOE end to end: {statistics.median(walls):.1f} s "
          f"(sweep {statistics.median(sweeps):.1f} s, {raw['n_runs']} runs over "
          f"{len(raw['speeds'])} speeds: {statistics.median(rates):.0f} scenarios/s, "
          f"{statistics.median(steps_rates):,.0f} vehicle-steps/s)")

    # growth with the number of speeds
    by_speed = []
    for n in (2, 4, 8):            # n speeds spread over the whole range: like for like
        s = copy.deepcopy(spec)
        s["speeds"]["step_kn"] = (s["speeds"]["max_kn"] - s["speeds"]["min_kn"]) / (n - 1)
        t0 = time.perf_counter()
        r = sweep(s, v, progress=False)
        by_speed.append({"speeds": n, "wall_s": time.perf_counter() - t0,
                         "runs": r["n_runs"]})
    for row in by_speed:
        row["s_per_speed"] = row["wall_s"] / row["speeds"]
    results["scaling_speeds"] = {"points": by_speed, "fit": _slope_check(
        [p["speeds"] for p in by_speed], [p["wall_s"] for p in by_speed])}
    print("  speeds : " + ", ".join(f"{p['speeds']} → {p['wall_s']:.2f} s "
                                    f"({p['s_per_speed']:.2f} s/speed)" for p in by_speed))

    # growth with the number of start depths (one batch, one casualty)
    by_depth = []
    scen = res.scenarios["jam_dive"]
    stops = {"surface_m": spec["criteria"]["surface_m"], "z_stop_m": res.limit_depth_m}
    for n in (8, 16, 32, 64):
        z0 = np.linspace(40.0, 280.0, n)
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            casualty.run(v, scen, np.full(n, 12.0), z0, **stops)
            ts.append(time.perf_counter() - t0)
        t = statistics.median(ts)
        by_depth.append({"depths": n, "wall_s": t, "ms_per_start": 1e3 * t / n})
    results["scaling_depths"] = {"points": by_depth, "fit": _slope_check(
        [p["depths"] for p in by_depth], [p["wall_s"] for p in by_depth])}
    print("  depths : " + ", ".join(f"{p['depths']} → {p['wall_s']:.2f} s "
                                    f"({p['ms_per_start']:.0f} ms/start)" for p in by_depth))
    samples = int(getattr(args, "samples", 20) or 0)
    if samples:
        from subeps.tools.soe.robust import robust_sweep
        from subeps.tools.soe.sweep import _NoBar, _robust_executor, _run_chunks

        nominal = sweep(spec, v, progress=False, record_every=0)["results"]
        with _robust_executor(in_process_executor()) as ex:
            t0 = time.perf_counter()
            rob = robust_sweep(spec, v, nominal, samples,
                               lambda calls: _run_chunks(ex, calls, _NoBar(), None))
            wall = time.perf_counter() - t0
        results["robust"] = {"samples": samples, "wall_s": wall, "s_per_sample": wall / samples,
                             "vehicle_steps": rob["n_steps"], "runs": rob["n_runs"],
                             "rounds": rob["rounds"],
                             "vehicle_steps_per_s": rob["n_steps"] / wall}
        print(f"  robust : {samples} samples in {wall:.1f} s ({wall / samples:.2f} s/sample, "
              f"{rob['n_runs']} runs, {rob['n_steps'] / 1e6:.1f} M vehicle-steps, "
              f"{rob['rounds']} rounds)")
    results["targets"] = {"default_soe_wall_s": 10.0, "robust_200_samples_wall_s": 600.0}
    return results


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m subeps.tools.soe.bench", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicle", default="suboff70")
    p.add_argument("--spec")
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--samples", type=int, default=20, help="robust SOE samples (0: skip)")
    p.add_argument("--out", default="bench/results/soe.json")
    args = p.parse_args(argv)
    results = bench_soe(args)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"  wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
