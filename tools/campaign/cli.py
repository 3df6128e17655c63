"""``subeps campaign``: random closed-loop runs that measure whether the EPS protects.

``subeps campaign --vehicle suboff70 --runs N --seed S [--workers N | --scheduler tcp://…]
--out DIR`` flies N runs of the real firmware (EPS on, the shipped SOE) against the real plant
(sensor noise on), each fully determined by (S, run index) and the campaign spec (``--spec``,
default ``tools/campaign/default_campaign.toml``), judges each (``tools/campaign/verdict.py``)
and writes into DIR: ``campaign.json`` (spec, seed, per-run verdicts, totals with 95 %
Clopper–Pearson bounds; the same bytes on every executor), ``campaign.md``,
``campaign_soe.png``, ``campaign_hist.png``, ``failures/*.toml`` (one scenario per failing run),
``runs.jsonl`` (the runs as they finish) and ``campaign_run.json`` (wall time, µs per tick).

Ctrl-C writes the report of the runs done so far and exits 130; ``--resume`` flies the rest.
``--replay FILE [--link inproc|mavlink|can]`` flies one scenario (a failure file) as ``subeps
sil`` does and prints its verdict; exit 1 if it fails any verdict class.

Exit codes: 0 done (whatever the verdicts say: read the report), 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from subeps.sim.schema import SchemaError


def campaign(vehicle: str, runs: int, seed: int, out: Path, spec_path: str | None = None,
             workers: int | None = None, scheduler: str | None = None, resume: bool = False,
             progress: bool = True, plots: bool = True, quiet: bool = False,
             chunk: int | None = None) -> tuple[dict, bool]:
    """Fly, judge and report a campaign; returns (campaign.json document, interrupted)."""
    from subeps.tools.campaign import report
    from subeps.tools.campaign.envelope import load_envelope
    from subeps.tools.campaign.run import fly
    from subeps.tools.campaign.spec import check_against, load_campaign_spec

    spec = load_campaign_spec(spec_path)
    env = load_envelope(vehicle)
    check_against(spec, env)
    done, interrupted, wall = fly(spec, vehicle, seed, runs, out, workers=workers,
                                  scheduler=scheduler, resume=resume, progress=progress,
                                  chunk=chunk)
    doc = report.build(spec, env, vehicle, seed, runs, done)
    timing = [r["timing"] for r in done.values() if "timing" in r]
    ticks = sum(t["ticks"] for t in timing)
    if ticks:
        wall["us_per_tick"] = 1e6 * sum(t["run_s"] + t["judge_s"] for t in timing) / ticks
        wall["judge_us_per_tick"] = 1e6 * sum(t["judge_s"] for t in timing) / ticks
        wall["runs_per_s"] = wall["runs_flown"] / wall["wall_s"] if wall["wall_s"] else None
        wall["ticks"] = ticks
    paths = report.write(doc, out, wall)
    report.write_failures(doc, spec, env, out)
    if plots and doc["verdicts"]:
        from subeps.tools.campaign.plot import plot_histograms, plot_soe

        plot_soe(doc, env, out / "campaign_soe.png")
        plot_histograms(doc, out / "campaign_hist.png")
    if not quiet:
        print(paths["md"].read_text())
        print(f"wrote {out}/campaign.json, campaign.md, failures/ ({len(doc['failures'])} files)"
              + (", campaign_soe.png, campaign_hist.png" if plots else ""))
    return doc, interrupted


def replay(path: str, link: str | None, out: Path | None, spec_path: str | None = None) -> dict:
    """Fly one scenario file as ``subeps sil`` does and judge it from the SIL logs."""
    from subeps.hil.loop import record_from_logs
    from subeps.hil.scenario import load_scenario
    from subeps.hil.sil import run_sil
    from subeps.tools.campaign.envelope import load_envelope
    from subeps.tools.campaign.spec import load_campaign_spec
    from subeps.tools.campaign.verdict import judge

    sc = load_scenario(path).with_link(link)
    out = out or Path("runs/replay") / f"{sc.name}_{sc.link}"
    run_sil(sc, out, make_plot=False)
    v = judge(record_from_logs(out, sc), load_envelope(sc.vehicle),
              load_campaign_spec(spec_path)["verdict"])
    (out / "verdict.json").write_text(json.dumps(v, indent=1) + "\n")
    return v


def run(args: argparse.Namespace) -> int:
    from subeps.hil.scenario import ScenarioError
    from subeps.tools.campaign.run import CampaignError

    try:
        if args.replay:
            v = replay(args.replay, args.link, Path(args.out) if args.out else None, args.spec)
            print(json.dumps({k: v[k] for k in ("name", "failures", "exit", "false_alarm",
                                                 "detection", "recovery")}, indent=1))
            return 1 if v["failures"] else 0
        if args.runs is None or args.runs < 1:
            print("subeps campaign: --runs N (N >= 1) is required", file=sys.stderr)
            return 2
        _, interrupted = campaign(args.vehicle, args.runs, args.seed,
                                  Path(args.out or "runs/campaign"), args.spec, args.workers,
                                  args.scheduler, args.resume, not args.no_progress,
                                  not args.no_plots)
    except (SchemaError, ScenarioError, CampaignError) as e:
        print(f"subeps campaign: {e}", file=sys.stderr)
        return 2
    if interrupted:
        print("subeps campaign: interrupted; the report holds the runs done so far "
              "(continue with --resume)", file=sys.stderr)
        return 130
    return 0


def register(sub) -> None:
    p = sub.add_parser("campaign", help="assurance campaign: random closed-loop runs, judged",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--vehicle", default="suboff70", help="vehicle (shipped name)")
    p.add_argument("--runs", type=int, help="number of runs")
    p.add_argument("--seed", type=int, default=0, help="campaign seed (default 0)")
    p.add_argument("--spec", help="campaign spec TOML (default: the shipped one)")
    p.add_argument("--out", help="output folder (default runs/campaign)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, help="fly on N local processes")
    g.add_argument("--scheduler", help="fly on a Dask cluster (scheduler address)")
    p.add_argument("--resume", action="store_true", help="continue the campaign in --out")
    p.add_argument("--replay", metavar="FILE", help="fly and judge one scenario file")
    p.add_argument("--link", choices=("inproc", "mavlink", "can"), help="--replay: the link")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def main(argv: list[str] | None = None) -> int:
    from subeps.tools.cli import subcommand_main

    return subcommand_main("subeps.tools.campaign.cli", "campaign", argv)


if __name__ == "__main__":
    sys.exit(main())
