"""What every process of a Zenoh swarm shares: its configuration and flags (the launcher
passes the same, `process_argv`), its Zenoh session, its stop signals, and how it runs."""
from __future__ import annotations

import argparse
import asyncio
import gc
import json
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcbha import flags
from gcbha.agents.protocol import LAUNCHER
from gcbha.scenarios.formats import load_instance
from gcbha.scenarios.jsonio import InputFileError, read_json
from gcbha.transport.freshness import Freshness
from gcbha.transport.messages import Decoder, Message, Sender

from .options import (CLOSE_TIMEOUT_S, DEAD_AFTER_S, START_SKEW_S, SwarmOptions, ZenohMode,
                      wall_dead_after)
from .schema import Role, add_flags, from_args, to_argv


CONNECT_TIMEOUT_S = 5.0  # a process started by hand: how long it tries to reach a router


class SessionError(RuntimeError):
    """This process's Zenoh session could not be opened (one line: which router, why)."""


@dataclass
class ProcessConfig:
    """What every swarm process needs besides its role: the `gcbha agent/planner` flags."""

    router: tuple[str, ...]
    instance: str
    options: SwarmOptions = field(default_factory=SwarmOptions)
    mode: ZenohMode = ZenohMode.PEER
    lease_s: float = 1.0
    listen: tuple[str, ...] | None = None  # Zenoh endpoints (default: loopback only)
    link: Mapping[str, Any] | None = None  # a scenario's [link] table
    liveliness: bool = True  # a withdrawn token counts as silence (noticed at once)
    summary_every: float = 2.0  # time units between periodic summaries
    stop_on_eof: bool = False
    plan_timeout_s: float = 3.0  # wall seconds a robot waits for the planner
    # wall seconds to reach a router before giving up (0: keep trying for ever, as a process
    # the launcher spawned does: its router is up)
    connect_timeout_s: float = CONNECT_TIMEOUT_S


@dataclass(frozen=True)
class RobotSpec:
    """One robot of a process: its id, incarnation, and where it stands (None: its start)."""

    id: int
    inc: int = 0
    pos: tuple[int, int] | None = None


class Control:
    """The launcher's `start` and `stop` as a process hears them: only the launcher's, each
    once, of this run. A process not told its run (started by hand) adopts the run of the
    first `start` sent within `START_SKEW_S` of its own wall clock (one recorded in an
    earlier run and replayed is older), and until then heeds no `stop`."""

    def __init__(self, decoder: Decoder, senders: list[Sender], time_unit: float,
                 stop: asyncio.Event) -> None:
        self.decoder, self.senders, self.time_unit, self.stop = decoder, senders, time_unit, stop
        self.epoch: asyncio.Future[float] = asyncio.get_running_loop().create_future()
        self.fresh = Freshness()
        self.refused: Counter = Counter()

    def on_message(self, _topic: str, msg: Message) -> None:
        if msg.src != LAUNCHER or not self.fresh.accept(msg):
            return
        if msg.type == "start" and not self.epoch.done():
            sent = msg.body.epoch + msg.sent_at * self.time_unit  # wall time it was sent
            if abs(sent - time.time()) > START_SKEW_S:
                self.refused["stale_start"] += 1
                return
            if self.decoder.run is None:
                self.decoder.adopt_run(msg.run)
                for sender in self.senders:
                    sender.run = msg.run
            self.epoch.set_result(msg.body.epoch)
        elif msg.type == "stop" and self.decoder.run is not None:
            self.stop.set()


class StopSignals:
    """SIGTERM, SIGINT (and optionally end of stdin) set `event`; `remove` undoes it."""

    def __init__(self, event: asyncio.Event, stop_on_eof: bool) -> None:
        self.loop = asyncio.get_running_loop()
        self.event = event
        self.eof = stop_on_eof
        for sig in (signal.SIGTERM, signal.SIGINT):
            self.loop.add_signal_handler(sig, event.set)
        if stop_on_eof:
            self.loop.add_reader(sys.stdin.fileno(), self._read)

    def _read(self) -> None:
        if not sys.stdin.buffer.read1(4096):
            self.event.set()
            self.loop.remove_reader(sys.stdin.fileno())
            self.eof = False

    def remove(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            self.loop.remove_signal_handler(sig)
        if self.eof:
            self.loop.remove_reader(sys.stdin.fileno())


async def open_session(cfg: ProcessConfig):
    """The process's session; `SessionError` when no router answers within
    `connect_timeout_s` or Zenoh refuses the endpoints."""
    import zenoh

    from gcbha.transport.zenoh import zenoh_config

    extra = {}
    if cfg.connect_timeout_s:
        extra = {"connect/timeout_ms": int(cfg.connect_timeout_s * 1000),
                 "connect/exit_on_failure": True}
    try:
        zcfg = zenoh_config(cfg.mode, connect=list(cfg.router), lease_s=cfg.lease_s,
                            listen=list(cfg.listen) if cfg.listen else None, extra=extra)
        return await asyncio.to_thread(zenoh.open, zcfg)
    except Exception as exc:  # noqa: BLE001 - Zenoh's errors have no finer type
        text = str(exc).split(" at /")[0].strip()  # Zenoh's message, without its source
        if "Unable to connect" in text:
            raise SessionError(f"no router answered at {', '.join(cfg.router)} within "
                               f"{cfg.connect_timeout_s:g} s") from None
        raise SessionError(f"cannot open a Zenoh session: {text}") from None


async def close_session(session, timeout: float = CLOSE_TIMEOUT_S) -> None:
    async with asyncio.timeout(timeout):
        await asyncio.to_thread(session.close)




def add_process_arguments(p: argparse.ArgumentParser) -> None:
    """The flags every swarm process takes; the launcher passes the same (`process_argv`):
    the options' (`SwarmOptions`' schema) and the process's own."""
    p.add_argument("--router", action="append", required=True, metavar="tcp/HOST:PORT",
                   type=flags.endpoint, help="a Zenoh router (repeatable)")
    p.add_argument("--connect-timeout", type=flags.WAIT_S, default=CONNECT_TIMEOUT_S,
                   metavar="S", help="give up when no router answers within S wall seconds "
                                     "(0: keep trying, what the launcher passes)")
    p.add_argument("--instance", required=True, help="the gcbha.instance/1 file of the swarm")
    p.add_argument("--mode", default=ZenohMode.PEER.value,
                   choices=(ZenohMode.PEER.value, ZenohMode.CLIENT.value),
                   help="peer: mesh with the other processes; client: everything through "
                        "the router (behind NAT)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   type=flags.endpoint,
                   help="where this process listens for peers (default tcp/127.0.0.1:0); "
                        "across machines e.g. tcp/0.0.0.0:0")
    p.add_argument("--lease", type=flags.LEASE_S, default=1.0, help="Zenoh link lease, s")
    p.add_argument("--scenario", default=None,
                   help="fault scenario (TOML file or built-in name): its [link] faults")
    p.add_argument("--faults", default=None, metavar="JSON",
                   help="a link-fault table as a JSON file (what the launcher passes)")
    add_flags(p, SwarmOptions, Role.PROCESS)
    p.add_argument("--dead-after-s", type=flags.WAIT_S, default=DEAD_AFTER_S, metavar="S",
                   help="with liveliness, silence declares a member dead only after at least "
                        "this many wall seconds")
    p.add_argument("--summary-every", type=flags.TIME, default=2.0, metavar="T",
                   help="time units between the summaries a process publishes for the report")
    p.add_argument("--no-liveliness", action="store_true",
                   help="notice dead peers by silence only (dead-after), not by Zenoh tokens")
    p.add_argument("--stop-on-eof", action="store_true",
                   help="stop at the end of stdin (the launcher's pipe)")


def config_from_args(args: argparse.Namespace) -> ProcessConfig:
    from .scenario import load_scenario

    options = SwarmOptions(**{**from_args(SwarmOptions, args, Role.PROCESS),
                              "swarm_key": args.swarm_key or os.environ.get("GCBHA_SWARM_KEY")})
    options = wall_dead_after(options, not args.no_liveliness, args.dead_after_s)
    link = None
    if args.faults:
        link = read_json(args.faults)
        if not isinstance(link, dict):
            raise InputFileError(args.faults, "", "expected a table of link faults (a JSON "
                                                  "object)")
    elif args.scenario:
        ids = sorted(a.id for a in load_instance(args.instance).agents)
        link = load_scenario(args.scenario, ids, np.random.default_rng(args.seed)).link
    return ProcessConfig(tuple(args.router), args.instance, options, ZenohMode(args.mode),
                         args.lease, tuple(args.listen) if args.listen else None, link,
                         not args.no_liveliness, args.summary_every, args.stop_on_eof,
                         connect_timeout_s=args.connect_timeout)


def process_argv(cfg: ProcessConfig, faults_path: str | None = None) -> list[str]:
    """The flags that make a process of `cfg` (the inverse of `config_from_args`); the
    swarm key is left out (pass it as GCBHA_SWARM_KEY)."""
    argv = [f"--router={r}" for r in cfg.router]
    argv += ["--instance", cfg.instance, "--mode", str(cfg.mode), "--lease", repr(cfg.lease_s),
             "--dead-after-s", "0", "--summary-every", repr(cfg.summary_every),
             "--connect-timeout", repr(cfg.connect_timeout_s), *to_argv(cfg.options)]
    if faults_path:
        argv += ["--faults", faults_path]
    argv += [f"--listen={e}" for e in cfg.listen or ()]
    if not cfg.liveliness:
        argv.append("--no-liveliness")
    if cfg.stop_on_eof:
        argv.append("--stop-on-eof")
    return argv


def diagnostics() -> None:
    """SIGUSR1 dumps every thread's stack to stderr (the process log): how to see where a
    process that does not stop is stuck, without a debugger."""
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)


# the cyclic garbage collector runs once this many container objects were allocated (and
# not freed) since its last run; CPython's default is 700
GC_ALLOCATIONS = 100_000


def collect_less() -> None:
    """Run the cyclic garbage collector less often (this process, from now on). A robot
    allocates thousands of short-lived containers per state it merges (the state's maps,
    rows, tuples), and nearly all of them die young by reference counting; with the default
    threshold the collector still scans them, and promotes the ones alive at that moment
    to be scanned again, which costs a swarm a large share of its CPU
    (docs/notes/2026-12-24-robot-process-memory-and-scale.md). The swarm makes few cycles,
    so memory does not grow for it."""
    gc.set_threshold(GC_ALLOCATIONS, *gc.get_threshold()[1:])


def run_main(coro_fn: Callable[[], Any], name: str) -> Any:
    """`asyncio.run` the process (`collect_less`) and return what it returned; with
    `GCBHA_PROFILE=DIR` in the environment, under cProfile (the loop's thread only), the
    stats written to `DIR/<name>-<pid>.prof`."""
    collect_less()
    out = os.environ.get("GCBHA_PROFILE")
    if not out:
        return asyncio.run(coro_fn())
    import cProfile

    prof = cProfile.Profile()
    try:
        return prof.runcall(lambda: asyncio.run(coro_fn()))
    finally:
        Path(out).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(Path(out) / f"{name}-{os.getpid()}.prof"))


def ready_line(what: str) -> Callable[[], None]:
    def say() -> None:
        sys.stdout.write(f"READY {what}\n")
        sys.stdout.flush()
    return say
