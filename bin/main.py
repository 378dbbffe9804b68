"""The `gcbha` program: assembles the subcommands each package owns, importing only the
package of the command being run so that `gcbha --help` answers at once."""
from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys

from .flags import Parser

DESCRIPTION = """\
Allocate tasks to a heterogeneous warehouse robot fleet with the group consensus-driven
auction (GCBHA), plan collision-free paths for robots of different size and speed, and run
the fleet as a coordinator-free swarm, in one process or as OS processes over Zenoh.

Typical sessions:
  gcbha-swarm --agents 50                     the whole job on a generated instance
  gcbha instance --seed 1 --agents 20 --tasks 40 -o inst.json
  gcbha allocate inst.json -o alloc.json      then: gcbha plan inst.json alloc.json -o plan.json
  gcbha experiment run inst.json -o run.json  then: gcbha render run.json -o routes.png

`gcbha COMMAND --help` describes a command and its flags."""

# command -> (module that registers it, the line `gcbha --help` shows). A module exposes
# `register(subparsers)`, which adds all of its commands; each sets `func(args) -> int`.
COMMANDS: dict[str, tuple[str, str]] = {
    "swarm": ("gcbha.swarm.cli", "run the robot swarm (in-process or over Zenoh)"),
    "instance": ("gcbha.scenarios.cli", "generate a Table III instance (gcbha.instance/1)"),
    "show": ("gcbha.scenarios.cli", "print an instance: map, agents and tasks"),
    "allocate": ("gcbha.agents.cli", "allocate an instance's tasks (gcbha.allocation/1)"),
    "check": ("gcbha.agents.cli", "validate an allocation against its instance"),
    "plan": ("gcbha.planner.cli", "plan collision-free paths (gcbha.plan/1)"),
    "check-plan": ("gcbha.planner.cli", "validate a gcbha.plan/1 against an instance"),
    "distance": ("gcbha.planner.cli", "distances between cell pairs"),
    "mapf": ("gcbha.planner.cli", "one-shot MovingAI MAPF: MAP.map SCEN.scen, K agents"),
    "experiment": ("gcbha.experiments.cli", "run Experiment 1 or 2 of the paper"),
    "render": ("gcbha.experiments.cli", "draw a run: routes, schedule or animation"),
    "view": ("gcbha.web.cli", "show a finished run's report in a browser"),
    "agent": ("gcbha.swarm.cli", "run robots of a Zenoh swarm in this process"),
    "planner": ("gcbha.swarm.cli", "serve path requests of a Zenoh swarm"),
    "router": ("gcbha.swarm.router", "run a standalone Zenoh router for a swarm"),
}

LOG_LEVELS = ("debug", "info", "warning", "error")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows a flag's default where it says something: not for unset (None) options or
    switches, and not where the help already explains its default in words."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        switch_off = isinstance(action, argparse._StoreFalseAction)  # noqa: SLF001 - (--no-X)
        if action.default in (None, False, argparse.SUPPRESS) or switch_off \
                or "default" in text.lower():
            return action.help
        return super()._get_help_string(action)


class _Version(argparse.Action):
    """`--version`, looked up only when asked for (importlib.metadata costs more than the
    rest of `gcbha --help`)."""

    def __init__(self, option_strings, dest, **kw) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print the program's version and exit")

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        from importlib.metadata import PackageNotFoundError, version

        try:
            text = version("gcbha")
        except PackageNotFoundError:
            text = "unknown (not installed)"
        print(f"gcbha {text}")  # on stdout, as argparse's own version action
        parser.exit()


def _add_logging_flags(parser: argparse.ArgumentParser, default) -> None:
    """-v/--log-level, at the top and after any command (`default` SUPPRESS there, so a
    command's parser does not reset what was given before it)."""
    g = parser.add_argument_group("logging")
    g.add_argument("-v", "--verbose", action="count", default=default,
                   help="log more: -v info, -vv debug (to stderr)")
    g.add_argument("--log-level", choices=LOG_LEVELS, default=default,
                   help="log messages of this level and above (default warning; overrides -v)")


def _command_of(argv: list[str]) -> str | None:
    """The command named on a command line, found without building any command's parser."""
    pre = Parser(add_help=False, allow_abbrev=False)
    pre.add_argument("-v", "--verbose", action="count")
    pre.add_argument("--log-level")
    _, rest = pre.parse_known_args(argv)
    return next((a for a in rest if not a.startswith("-")), None)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser with the module of `command` registered; every other command is only
    listed, by name and summary, so no other package is imported."""
    parser = Parser(prog="gcbha", description=DESCRIPTION, formatter_class=HelpFormatter)
    parser.add_argument("--version", action=_Version)
    _add_logging_flags(parser, None)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    if command in COMMANDS:
        importlib.import_module(COMMANDS[command][0]).register(sub)
    for name, child in sub.choices.items():
        _finish(child)
        if child.description is None and name in COMMANDS:
            child.description = COMMANDS[name][1][0].upper() + COMMANDS[name][1][1:] + "."
    for name, (_, summary) in COMMANDS.items():
        if name not in sub.choices:  # listed by `gcbha --help`, never parsed
            sub.add_parser(name, help=summary, add_help=False)
    return parser


def _finish(parser: argparse.ArgumentParser) -> None:
    """One help style for every command (and nested subcommand), and the logging flags."""
    parser.formatter_class = HelpFormatter
    for action in parser._actions:  # noqa: SLF001 - argparse has no public walk
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            for child in action.choices.values():
                _finish(child)
    if "--log-level" not in parser._option_string_actions:  # noqa: SLF001
        _add_logging_flags(parser, argparse.SUPPRESS)


def configure_logging(args: argparse.Namespace) -> None:
    """The one place logging is set up: library code only asks for its module's logger."""
    if getattr(args, "log_level", None):
        level = getattr(logging, args.log_level.upper())
    else:
        level = {0: logging.WARNING, 1: logging.INFO}.get(getattr(args, "verbose", None) or 0,
                                                          logging.DEBUG)
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, as Ctrl-C raises KeyboardInterrupt: the same
    orderly way out (a swarm run handles both itself while it runs)."""


def _terminated(signum, frame) -> None:
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser = build_parser(_command_of(argv))
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0), or a flag refused (2, said in one line)
        return exc.code if isinstance(exc.code, int) else 2
    configure_logging(args)
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return int(args.func(args) or 0)
    except Terminated:
        print("terminated (SIGTERM)", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print("interrupted (SIGINT)", file=sys.stderr)
        return 128 + signal.SIGINT
    finally:
        signal.signal(signal.SIGTERM, previous)


def swarm_main(argv: list[str] | None = None) -> int:
    """`gcbha-swarm ...` is `gcbha swarm ...`."""
    return main(["swarm", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
