"""Entry point: assembles the subcommands each package owns into one `gcbha` program."""
from __future__ import annotations

import argparse
import importlib
import sys

# Each module exposes `register(subparsers)`; a subcommand sets `func(args) -> int`.
COMMAND_MODULES = (
    "gcbha.scenarios.cli",
    "gcbha.planner.cli",
    "gcbha.agents.cli",
    "gcbha.swarm.cli",
    "gcbha.experiments.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gcbha", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


def swarm_main(argv: list[str] | None = None) -> int:
    """`gcbha-swarm ...` is `gcbha swarm ...`."""
    return main(["swarm", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
