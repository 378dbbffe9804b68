"""What every flag of every command may be, in one place: argparse types that parse a value
and hold it to its range (finite numbers, counts, shares, seeds, ids, Zenoh endpoints, files
and folders to write), the rule for flags that would change nothing, and the parser every
command is built with, whose errors are one line naming the flag, with a hint.

A value is checked when the command line is parsed, before any work starts: a number that
means nothing (NaN, an infinity, zero where a duration is divided by, a negative count) or
an output nobody could write is refused at once, exit 2, as
`gcbha swarm: error: argument --time-unit: ... (see gcbha swarm --help)`.
"""
from __future__ import annotations

import argparse
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

from gcbha.scenarios.limits import LIMITS

EXIT_USAGE = 2


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (`prog: error: ...`) and a hint where to
    look, exit 2, with no usage block; and which refuses flags that would change nothing
    (`pointless`), once the command line is parsed. Sub-parsers inherit the class."""

    def error(self, message: str) -> None:  # type: ignore[override]
        line = " ".join(str(message).split())
        self.exit(EXIT_USAGE, f"{self.prog}: error: {line} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):  # type: ignore[override]
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:  # said by the command's own parser, whose help names its flags
            self._command(namespace).error(f"unrecognized arguments: {' '.join(extras)}")
        return namespace

    def _command(self, namespace: argparse.Namespace) -> argparse.ArgumentParser:
        """The innermost (sub)parser of the command `namespace` was parsed for."""
        for action in self._actions:  # noqa: SLF001 - argparse has no public walk
            if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
                sub = action.choices.get(getattr(namespace, action.dest, None))
                if sub is not None:
                    return sub._command(namespace) if isinstance(sub, Parser) else sub
        return self

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        namespace, extras = super().parse_known_args(args, namespace)
        for rule in getattr(self, "rules", ()):
            if rule.applies(namespace):
                for flag in rule.flags:
                    action = self._option_string_actions[flag]  # noqa: SLF001
                    value = getattr(namespace, action.dest, None)
                    if value is not None and value is not False:
                        self.error(f"argument {'/'.join(action.option_strings)}: {rule.why}")
        return namespace, extras


@dataclass(frozen=True)
class Pointless:
    """Flags that change nothing when `applies` holds of the parsed command line (`why`
    says so); such a flag is refused rather than ignored. A flag counts as given when its
    value is neither None nor False, so its default must be one of those."""

    flags: tuple[str, ...]
    why: str
    applies: Callable[[argparse.Namespace], bool]


def pointless(parser: argparse.ArgumentParser, *rules: Pointless) -> None:
    """Refuse each rule's flags when given where they change nothing (a `Parser` checks
    them once the command line is parsed)."""
    if not hasattr(parser, "rules"):
        parser.rules = []  # type: ignore[attr-defined]
    parser.rules.extend(rules)  # type: ignore[attr-defined]


# --- numbers ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Number:
    """A finite float in [lo, hi] (`open_lo`: lo itself excluded); an argparse `type`."""

    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False

    def __call__(self, text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or (self.lo is not None and (
                value < self.lo or (self.open_lo and value == self.lo))) \
                or (self.hi is not None and value > self.hi):
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}")
        return value

    def describe(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"a number in {'(' if self.open_lo else '['}{_g(self.lo)}, {_g(self.hi)}]"
        if self.lo is not None:
            return f"a finite number {'>' if self.open_lo else '>='} {_g(self.lo)}"
        return "a finite number"


@dataclass(frozen=True)
class Integer:
    """An integer in lo..hi; an argparse `type`."""

    lo: int | None = None
    hi: int | None = None

    def __call__(self, text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if (self.lo is not None and value < self.lo) or (self.hi is not None and value > self.hi):
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {text!r}")
        return value

    def describe(self) -> str:
        if self.lo is not None and self.hi is not None:
            return f"an integer in {self.lo}..{self.hi}"
        return f"an integer >= {self.lo}" if self.lo is not None else "an integer"


def _g(x: float) -> str:
    return f"{x:g}".replace("e+0", "e").replace("e+", "e")


SHARE = Number(0.0, 1.0)  # a probability, or a share of a whole
POSITIVE = Number(0.0, open_lo=True)  # a factor or count-like quantity (finite)
TIME = Number(0.0, LIMITS.max_time, open_lo=True)  # a duration in time units
SECONDS = Number(0.0, 7 * 24 * 3600.0, open_lo=True)  # a duration in wall seconds
WAIT_S = Number(0.0, 7 * 24 * 3600.0)  # a wall-clock wait that may be zero
# wall seconds per time unit: below a millisecond a tick is shorter than a loop's wake-up
TIME_UNIT = Number(1e-3, 60.0)
LEASE_S = Number(0.0, 3600.0, open_lo=True)  # a Zenoh link lease
DELAY_MS = Number(0.0, LIMITS.max_time)  # a link delay in thousandths of a time unit
REQUEST = Number(0.0, LIMITS.max_request, open_lo=True)  # a request (Alg. 3's group)
CAPACITY = Number(0.0, LIMITS.max_capacity, open_lo=True)
VALUE = Number(0.0, LIMITS.max_value)
LAMBDA = Number(0.0, 1.0, open_lo=True)  # Eq. 9's time discount
BOUND = Number(1.0, 1e6)  # a suboptimality bound (ecbs's w)
# orders per time unit: slower than one in a thousand time units a run waits for nothing,
# faster than a thousand the orders of any fleet arrive together
RATE = Number(1e-3, 1e3)

SEED = Integer(0, 2**63 - 1)
COUNT = Integer(0, 2**31 - 1)  # how many, zero allowed
AT_LEAST_ONE = Integer(1, 2**31 - 1)
AGENTS = Integer(1, LIMITS.max_agents)
TASKS = Integer(0, LIMITS.max_tasks)
ROBOT_ID = Integer(0, LIMITS.max_id)
SPEED = Integer(1, LIMITS.max_speed)
SIZE = Integer(1, LIMITS.max_size)
REQUEST_UNITS = Integer(1, int(LIMITS.max_request))
JOBS = Integer(1, 1024)
REPETITIONS = Integer(1, 10_000)


# --- structured values --------------------------------------------------------------------
def ids(text: str) -> tuple[int, ...]:
    """`3,4,5`: robot ids."""
    try:
        out = tuple(ROBOT_ID(i.strip()) for i in text.split(",") if i.strip())
    except argparse.ArgumentTypeError:
        out = ()
    if not out:
        raise argparse.ArgumentTypeError(f"expected robot ids like 3,4,5, got {text!r}")
    return out


def position(text: str) -> tuple[int, tuple[int, int]]:
    """`ID:X,Y`: where a robot stands."""
    try:
        rid, xy = text.split(":")
        x, y = xy.split(",")
        return ROBOT_ID(rid), (Integer(0, LIMITS.max_side)(x), Integer(0, LIMITS.max_side)(y))
    except (ValueError, argparse.ArgumentTypeError):
        raise argparse.ArgumentTypeError(f"expected ID:X,Y, got {text!r}") from None


def per_process(text: str) -> int | None:
    """`auto` (None) or a number of robots per process, at least 1."""
    if text == "auto":
        return None
    try:
        return Integer(1, LIMITS.max_agents)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected a number in 1..{LIMITS.max_agents} or "
                                         f"auto, got {text!r}") from None


def arrivals(text: str) -> float:
    """`poisson:RATE` -> RATE, orders per time unit in `RATE`'s range."""
    kind, _, rate = text.partition(":")
    try:
        if kind != "poisson":
            raise argparse.ArgumentTypeError("")
        return RATE(rate)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected poisson:RATE with RATE (orders per time unit) {RATE.describe()}, "
            f"got {text!r}") from None


def parsed_by(parse: Callable[[str], object], errors: type[Exception]) -> Callable[[str], object]:
    """A flag type from a package's own parser (`parse`, raising `errors` with a one-line
    message): the rule stays with the package, the error is the flag's."""
    def typed(text: str) -> object:
        try:
            return parse(text)
        except errors as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return typed


_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")


def name(text: str) -> str:
    """A name that becomes part of a Zenoh key (a swarm's): letters, digits, - and _."""
    if not _NAME.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected 1 to 64 letters, digits, - or _, "
                                         f"got {text!r}")
    return text


# Zenoh endpoints: `proto/host:port` for the socket protocols (IPv6 hosts in brackets),
# `unixsock-stream/PATH` for a local socket; Zenoh's own `#...` and `?...` options allowed
_ENDPOINT = re.compile(r"(?P<proto>tcp|udp|tls|quic|ws)/(?P<host>\[[0-9a-fA-F:.]+\]|[^\s/:\[\]]+)"
                       r":(?P<port>\d{1,5})(?P<rest>[?#]\S*)?")
_UNIXSOCK = re.compile(r"unixsock-stream/\S+")


def endpoint(text: str) -> str:
    """A Zenoh endpoint such as tcp/127.0.0.1:7447."""
    m = _ENDPOINT.fullmatch(text)
    if (m is None or int(m["port"]) > 65535) and not _UNIXSOCK.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected a Zenoh endpoint such as "
                                         f"tcp/127.0.0.1:7447, got {text!r}")
    return text


_HOST = re.compile(r"[0-9A-Za-z.\-]+|\[?[0-9a-fA-F:.]+\]?")


def host(text: str) -> str:
    """An address or host name to listen on."""
    if not _HOST.fullmatch(text):
        raise argparse.ArgumentTypeError(f"expected an address such as 127.0.0.1 or 0.0.0.0, "
                                         f"got {text!r}")
    return text


# --- files --------------------------------------------------------------------------------
def output_file(text: str) -> str:
    """A file a command writes: its folder must exist and be writable, and the path must not
    be a folder (`-`: standard output). See scenarios/output.py for how it is written."""
    from gcbha.scenarios.output import OutputError, check_output

    try:
        check_output(text)
    except OutputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def output_dir(text: str) -> str:
    """A folder a command writes into (made if missing, under a writable folder)."""
    from gcbha.scenarios.output import OutputError, check_output_dir

    try:
        check_output_dir(text)
    except OutputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


# --- the web view -------------------------------------------------------------------------
LOOPBACK = "127.0.0.1"
WEB_SPEED = Number(0.1, 10_000.0)  # time units per wall second of a paced virtual clock


def host_port(text: str) -> tuple[str, int]:
    """`[HOST:]PORT` to listen on: loopback unless a host is given; port 0 is any free one
    (`[::1]:8080` for an IPv6 address)."""
    address, _, port = text.rpartition(":")
    if address.startswith("[") and address.endswith("]"):
        address = address[1:-1]
    try:
        number = Integer(0, 65535)(port)
        if address:
            host(address)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected [HOST:]PORT such as 8080 or "
                                         f"127.0.0.1:8080, got {text!r}") from None
    return address or LOOPBACK, number


def web_speed(text: str) -> float:
    """Time units per wall second, or `max` (inf: as fast as the CPU allows)."""
    if text == "max":
        return math.inf
    try:
        return WEB_SPEED(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected max or {WEB_SPEED.describe()}, "
                                         f"got {text!r}") from None
