"""The ``subeps`` command: one subcommand per job, each registered by its own module."""

from __future__ import annotations

import argparse
import importlib
import sys

# Each module provides ``register(subparsers)`` adding its subcommand(s); the handler is set
# with ``parser.set_defaults(func=...)`` and returns an exit code.
SUBCOMMAND_MODULES = (
    "subeps.tools.plant_cli",
    "subeps.tools.bench",
    "subeps.tools.soe.cli",
    "subeps.tools.campaign.cli",
    "subeps.tools.sil_cli",
    "subeps.tools.decode",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="subeps", description="Submarine safety-operational-envelope protection system")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


def subcommand_main(module: str, command: str, argv: list[str] | None = None) -> int:
    """``python -m <module>`` of one subcommand module: its ``register`` on a parser of its own,
    the subcommand's name optional on the command line."""
    parser = argparse.ArgumentParser(prog=f"python -m {module}")
    importlib.import_module(module).register(parser.add_subparsers(dest="command",
                                                                   metavar="COMMAND"))
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] != command:
        argv = [command, *argv]
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
