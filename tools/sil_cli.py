"""``subeps sil`` / ``subeps firmware`` / ``subeps plant-proc``: the SIL and its two processes.

``sil --scenario FILE [--out DIR] [--link mavlink|can|inproc]`` runs a scenario with the plant
and the firmware as separate processes (this process is the ground station), prints the summary
table and writes ``summary.json``, ``sil.png`` and the logs into ``--out``. ``firmware`` and
``plant-proc`` run one side each (see :mod:`hil.firmware_process`, :mod:`hil.plant_process`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def run_sil_cli(args: argparse.Namespace) -> int:
    from subeps.hil.scenario import ScenarioError, load_scenario
    from subeps.hil.sil import format_table, run_sil

    try:
        sc = load_scenario(args.scenario).with_link(args.link)
    except ScenarioError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out or f"runs/sil/{sc.name}_{sc.link}")
    summary = run_sil(sc, out, timeout_s=args.timeout, make_plot=not args.no_plot)
    print(format_table(summary))
    print(f"  wrote {out}/summary.json" + ("" if args.no_plot else f", {out}/sil.png"))
    bad = summary["timed_out"] or summary["plant_error"] or summary["firmware_loop_errors"]
    return 1 if bad else 0


def _firmware(args: argparse.Namespace) -> int:
    from subeps.hil.firmware_process import run_cli

    return run_cli(args)


def _plant(args: argparse.Namespace) -> int:
    from subeps.hil.plant_process import run_cli

    return run_cli(args)


def register(sub) -> None:
    from subeps.hil import firmware_process, plant_process

    p = sub.add_parser("sil", help="run a SIL scenario (plant + firmware processes)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", required=True, help="scenario TOML (path or bundled name)")
    p.add_argument("--out", default=None, help="output folder (default runs/sil/<name>_<link>)")
    p.add_argument("--link", choices=("mavlink", "can", "inproc"), default=None,
                   help="override the scenario's link")
    p.add_argument("--timeout", type=float, default=300.0, help="wall-clock bound [s]")
    p.add_argument("--no-plot", action="store_true")
    p.set_defaults(func=run_sil_cli)
    f = sub.add_parser("firmware", help="run the firmware process on a HIL link + GCS port",
                       description=firmware_process.__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    firmware_process.add_arguments(f)
    f.set_defaults(func=_firmware)
    q = sub.add_parser("plant-proc", help="run the plant process of a SIL scenario",
                       description=plant_process.__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    plant_process.add_arguments(q)
    q.set_defaults(func=_plant)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m subeps.tools.sil_cli")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    register(sub)
    try:
        from subeps.tools import decode

        decode.register(sub)
    except ImportError:
        pass
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
