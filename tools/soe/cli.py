"""``subeps soe``: build the safety operational envelope (SOE) of a vehicle from a spec.

Runs the casualties of the spec (stern- and sail-plane jams to dive and rise, a rudder jam,
flooding of every compartment) from level trims over the speed grid and start depths, finds
each speed's boundaries by batch grid and batched bisection, with ``--samples N`` also the
robust SOE of N perturbed vehicles, and writes ``<vehicle>.json`` (the versioned table the
firmware loads), ``<vehicle>.csv``, ``histories/*.csv`` (the edge runs), ``<vehicle>.png``
(the diagram) and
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


SHORT = {"jam_dive": "JD", "jam_rise": "JR", "sail_jam_dive": "SD", "sail_jam_rise": "SR",
         "rudder_jam": "RJ", "flooding_fwd": "Ff", "flooding_mid": "Fm", "flooding_aft": "Fa"}


def print_summary(table: dict, raw: dict, out=sys.stdout) -> None:
    """Per speed: nominal and robust boundaries with their limiting casualty, then each
    casualty's deep edge (and shallow edge where it bounds)."""
    cas = list(table["casualties"])
    nom, rob = table["nominal"], table["robust"]
    head = f"{'kn':>5} {'nominal z_min–z_max':>20} {'limiting':<22}"
    if rob is not None:
        head += f" {'robust z_min–z_max':>19} {'limiting':<14}"
    head += " " + " ".join(f"{SHORT.get(c, c[:6]):>6}" for c in cas)
    print(head, file=out)
    for i, u in enumerate(table["speed_kn"]):
        lim = nom["limiting_casualty"][i]
        cause = nom["limiting_cause"][i]
        line = (f"{u:5.1f} {_fmt(nom['z_min_m'][i]):>9}–{_fmt(nom['z_max_m'][i]):<10} "
                f"{(lim or '-') + (f' ({cause})' if cause else ''):<22}")
        if rob is not None:
            line += (f" {_fmt(rob['z_min_m'][i]):>8}–{_fmt(rob['z_max_m'][i]):<10} "
                     f"{str(rob['limiting_casualty'][i] or '-'):<14}")
        for c in cas:
            d = table["casualties"][c]
            z = d["z_max_m"][i]
            line += f" {'open' if d['z_max_open'][i] and z is not None else _fmt(z):>6}"
        print(line, file=out)
    for name, t in (("nominal", nom), ("robust", rob)):
        if t is None:
            continue
        lim = t["speed_limits"]
        print(f"{name} speed limits: {lim['min_kn']:g}–{_fmt(lim['max_kn'], 1)} kn", file=out)
    print(f"limit depth {table['limit_depth_m']:g} m; nominal: {raw['n_runs']} runs, "
          f"{raw['n_steps'] / 1e6:.2f} M vehicle-steps in {raw['nominal_wall_s']:.1f} s",
          file=out)
    if rob is not None:
        print(f"robust: {rob['samples']} samples (seed {rob['seed']}), {rob['n_runs']} runs, "
              f"{rob['n_steps'] / 1e6:.1f} M vehicle-steps in "
              f"{raw['wall_s'] - raw['nominal_wall_s']:.1f} s; boundary = sample "
              f"{rob['order_statistic']} of {rob['samples']} from the shallow end: holds for "
              f"{rob['share']:g} of the samples with {rob['confidence_achieved']:.3f} confidence"
              + ("" if rob["confidence_met"] else
                 f" (below the spec's {rob['confidence']:g}: more samples needed)"), file=out)


def build(vehicle_name: str, spec_path: str | None, out: Path, workers: int | None = None,
          scheduler: str | None = None, plots: bool = True, progress: bool = True,
          quiet: bool = False, samples: int = 0, seed: int | None = None) -> dict:
    """Build and write an SOE; return {"table", "raw", "paths", "wall_s"}."""
    from subeps.sim.vehicle import load_vehicle
    from subeps.tools.soe.spec import load_spec, resolve
    from subeps.tools.soe.sweep import executor_for, sweep
    from subeps.tools.soe.table import build_table, write_outputs

    t0 = time.perf_counter()
    vehicle = load_vehicle(vehicle_name)
    spec = load_spec(spec_path)
    if seed is not None:
        spec["robust"]["seed"] = int(seed)
    resolve(spec, vehicle, str(spec_path or "default spec"))
    if samples:
        from subeps.tools.soe.robust import check_keys

        check_keys(spec, vehicle, str(spec_path or "default spec"))
    with executor_for(workers, scheduler) as ex:
        raw = sweep(spec, vehicle, ex, progress=progress, samples=samples)
    table = build_table(spec, vehicle, raw)
    paths = write_outputs(table, raw, out, vehicle.name)
    if plots:
        from subeps.tools.soe.plot import plot_diagram, plot_histories

        paths["png"] = plot_diagram(table, out / f"{vehicle.name}.png")
        paths["histories_png"] = plot_histories(raw, table, out / f"{vehicle.name}_histories.png")
    wall = time.perf_counter() - t0
    run_log = {"wall_s": wall, "sweep_wall_s": raw["wall_s"],
               "nominal_wall_s": raw["nominal_wall_s"], "n_runs": raw["n_runs"],
               "n_steps": raw["n_steps"], "samples": samples,
               "robust_n_steps": None if raw["robust"] is None else raw["robust"]["n_steps"],
               "n_speeds": len(raw["speeds"]), "executor": ("dask " + scheduler if scheduler
                                                            else f"processes x{workers}"
                                                            if workers else "in process"),
               "files": {k: str(p) for k, p in paths.items()}}
    (out / "soe_run.json").write_text(json.dumps(run_log, indent=1) + "\n")
    if not quiet:
        print_summary(table, raw)
        print(f"wrote {', '.join(str(p) for p in paths.values())} in {wall:.1f} s")
    return {"table": table, "raw": raw, "paths": paths, "wall_s": wall}


def run(args: argparse.Namespace) -> int:
    try:
        build(args.vehicle, args.spec, Path(args.out), workers=args.workers,
              scheduler=args.scheduler, plots=not args.no_plots,
              progress=not args.no_progress, samples=args.samples, seed=args.seed)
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
    p.add_argument("--samples", type=int, default=0,
                   help="robust SOE: draw N perturbed vehicles from the spec's [robust] "
                        "distributions (0: nominal only)")
    p.add_argument("--seed", type=int, help="seed of the draws (default: the spec's robust.seed)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def main(argv: list[str] | None = None) -> int:
    from subeps.tools.cli import subcommand_main

    return subcommand_main("subeps.tools.soe.cli", "soe", argv)


if __name__ == "__main__":
    sys.exit(main())
