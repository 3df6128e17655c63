"""``subeps soe``: build the safety operational envelope (SOE) of a vehicle from a spec.

Runs the casualties of the spec (jam to dive, flooding, jam to rise) from level trims over the
speed grid and start depths, finds each speed's boundaries by batch grid and batched bisection,
and writes ``<vehicle>.json`` (the versioned table the firmware loads), ``<vehicle>.csv``,
``histories/*.csv`` (the edge runs), ``<vehicle>.png`` (the diagram) and
``<vehicle>_histories.png`` into ``--out``, plus ``soe_run.json`` (timings, not part of the
table). The sweep runs in this process by default, on local processes with ``--workers N``, or
on a Dask distributed cluster with ``--scheduler ADDRESS``; the table is the same on all three.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from subeps.sim.schema import SchemaError


def _fmt(v, nd=1):
    return "—" if v is None else f"{v:.{nd}f}"


def print_summary(table: dict, wall_s: float, n_runs: int, out=sys.stdout) -> None:
    cas = list(table["casualties"])
    head = f"{'kn':>5} {'z_min':>6} {'z_max':>6}  {'limiting':<10}"
    for c in cas:
        head += f" {c + (' z_min' if c == 'jam_rise' else ' z_max'):>15}"
    print(head, file=out)
    for i, u in enumerate(table["speed_kn"]):
        line = (f"{u:5.1f} {_fmt(table['z_min_m'][i]):>6} {_fmt(table['z_max_m'][i]):>6}  "
                f"{str(table['limiting_casualty'][i] or '-'):<10}")
        for c in cas:
            d = table["casualties"][c]
            key = "z_min_m" if c == "jam_rise" else "z_max_m"
            cause = d[key[:-2] + "_cause"][i]
            line += f" {_fmt(d[key][i]):>8} {('(' + cause + ')') if cause else '':<6}"
        print(line, file=out)
    lim = table["speed_limits"]
    print(f"speed limits: {lim['min_kn']:g}–{_fmt(lim['max_kn'], 1)} kn; limit depth "
          f"{table['limit_depth_m']:g} m; {n_runs} runs in {wall_s:.1f} s "
          f"({n_runs / wall_s:.0f} scenarios/s)", file=out)


def build(vehicle_name: str, spec_path: str | None, out: Path, workers: int | None = None,
          scheduler: str | None = None, plots: bool = True, progress: bool = True,
          quiet: bool = False) -> dict:
    """Build and write an SOE; return {"table", "raw", "paths", "wall_s"}."""
    from subeps.sim.vehicle import load_vehicle
    from subeps.tools.soe.spec import load_spec, resolve
    from subeps.tools.soe.sweep import executor_for, sweep
    from subeps.tools.soe.table import build_table, write_outputs

    t0 = time.perf_counter()
    vehicle = load_vehicle(vehicle_name)
    spec = load_spec(spec_path)
    resolve(spec, vehicle, str(spec_path or "default spec"))
    with executor_for(workers, scheduler) as ex:
        raw = sweep(spec, vehicle, ex, progress=progress)
    table = build_table(spec, vehicle, raw)
    paths = write_outputs(table, raw, out, vehicle.name)
    if plots:
        from subeps.tools.soe.plot import plot_diagram, plot_histories

        paths["png"] = plot_diagram(table, out / f"{vehicle.name}.png")
        paths["histories_png"] = plot_histories(raw, table, out / f"{vehicle.name}_histories.png")
    wall = time.perf_counter() - t0
    run_log = {"wall_s": wall, "sweep_wall_s": raw["wall_s"], "n_runs": raw["n_runs"],
               "n_speeds": len(raw["speeds"]), "executor": ("dask " + scheduler if scheduler
                                                            else f"processes x{workers}"
                                                            if workers else "in process"),
               "files": {k: str(p) for k, p in paths.items()}}
    (out / "soe_run.json").write_text(json.dumps(run_log, indent=1) + "\n")
    if not quiet:
        print_summary(table, raw["wall_s"], raw["n_runs"])
        print(f"wrote {', '.join(str(p) for p in paths.values())} in {wall:.1f} s")
    return {"table": table, "raw": raw, "paths": paths, "wall_s": wall}


def run(args: argparse.Namespace) -> int:
    try:
        build(args.vehicle, args.spec, Path(args.out), workers=args.workers,
              scheduler=args.scheduler, plots=not args.no_plots,
              progress=not args.no_progress)
    except SchemaError as e:
        print(f"subeps soe: {e}", file=sys.stderr)
        return 2
    return 0


def register(sub) -> None:
    p = sub.add_parser("soe", help="build the SOE (safety operational envelope) of a vehicle",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicle", default="suboff70", help="shipped vehicle name or .toml path")
    p.add_argument("--spec", help="SOE spec TOML (default: tools/soe/default_spec.toml)")
    p.add_argument("--out", default="runs/soe", help="output folder (default runs/soe)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, help="run the sweep on N local processes")
    g.add_argument("--scheduler", help="run the sweep on a Dask cluster (scheduler address)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m subeps.tools.soe.cli")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    register(sub)
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != "soe":
        argv = ["soe", *argv]
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
