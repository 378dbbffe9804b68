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
from dataclasses import KW_ONLY, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcbha import flags
from gcbha.agents.protocol import LAUNCHER
from gcbha.scenarios.formats import load_instance
from gcbha.scenarios.jsonio import InputFileError, read_json
from gcbha.transport.freshness import Freshness
from gcbha.transport.messages import Decoder, Message, Sender

from .options import (CLOSE_TIMEOUT_S, DEAD_AFTER_S, PROCESS, START_SKEW_S, SwarmOptions,
                      ZenohMode, wall_dead_after)
from .schema import Role, add_flags, from_args, nested, option, to_argv


CONNECT_TIMEOUT_S = 5.0  # a process started by hand: how long it tries to reach a router


class SessionError(RuntimeError):
    """This process's Zenoh session could not be opened (one line: which router, why)."""


@dataclass
class ProcessConfig:
    """What every swarm process needs besides its role: its fields are the `gcbha
    agent/planner` flags (the swarm's options among them), in the order the launcher
    passes them (`process_argv`)."""

    router: tuple[str, ...] = option(
        (), "--router", "a Zenoh router (repeatable)", type=flags.endpoint, roles=PROCESS,
        metavar="tcp/HOST:PORT", required=True, repeat=True)
    instance: str = option("", "--instance", "the gcbha.instance/1 file of the swarm",
                           roles=PROCESS, required=True)
    _: KW_ONLY
    mode: ZenohMode = option(
        ZenohMode.PEER, "--mode", "peer: mesh with the other processes; client: everything "
        "through the router (behind NAT)", choices=(ZenohMode.PEER.value, ZenohMode.CLIENT.value),
        roles=PROCESS, flag_default=ZenohMode.PEER.value)
    lease_s: float = option(1.0, "--lease", "Zenoh link lease, s", type=flags.LEASE_S,
                            metavar="LEASE", roles=PROCESS)
    # the wall-seconds floor of dead-after applied to `options` (`wall_dead_after`); the
    # launcher's options hold theirs already: 0
    dead_after_s: float = option(
        0, "--dead-after-s", "with liveliness, silence declares a member dead only after at "
        "least this many wall seconds", type=flags.WAIT_S, metavar="S", roles=PROCESS,
        flag_default=DEAD_AFTER_S)
    summary_every: float = option(  # time units between periodic summaries
        2.0, "--summary-every", "time units between the summaries a process publishes for the "
        "report", type=flags.TIME, metavar="T", roles=PROCESS)
    # wall seconds to reach a router before giving up (0: keep trying for ever, as a process
    # the launcher spawned does: its router is up)
    connect_timeout_s: float = option(
        CONNECT_TIMEOUT_S, "--connect-timeout", "give up when no router answers within S wall "
        "seconds (0: keep trying, what the launcher passes)", type=flags.WAIT_S, metavar="S",
        roles=PROCESS)
    options: SwarmOptions = nested(SwarmOptions)
    # where `link` came from: a scenario (given by hand; the launcher passes its table as
    # `faults`) or a JSON file of link faults
    scenario: str | None = option(
        None, "--scenario", "fault scenario (TOML file or built-in name): its [link] faults",
        roles=PROCESS, passed=False)
    faults: str | None = option(
        None, "--faults", "a link-fault table as a JSON file (what the launcher passes)",
        metavar="JSON", roles=PROCESS)
    listen: tuple[str, ...] | None = option(  # Zenoh endpoints (default: loopback only)
        None, "--listen", "where this process listens for peers (default tcp/127.0.0.1:0); "
        "across machines e.g. tcp/0.0.0.0:0", type=flags.endpoint, metavar="ENDPOINT",
        roles=PROCESS, repeat=True)
    liveliness: bool = option(  # a withdrawn token counts as silence (noticed at once)
        True, "--no-liveliness", "notice dead peers by silence only (dead-after), not by Zenoh "
        "tokens", roles=PROCESS, negative=True)
    stop_on_eof: bool = option(False, "--stop-on-eof",
                               "stop at the end of stdin (the launcher's pipe)", roles=PROCESS)
    link: Mapping[str, Any] | None = None  # a scenario's [link] table
    plan_timeout_s: float = 3.0  # wall seconds a robot waits for the planner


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
    """The flags every swarm process takes, `ProcessConfig`'s schema (the swarm's options'
    among them); the launcher passes the same (`process_argv`)."""
    add_flags(p, ProcessConfig, Role.PROCESS)


def config_from_args(args: argparse.Namespace) -> ProcessConfig:
    """The configuration a process's command line gives (the inverse of `process_argv`)."""
    from .scenario import load_scenario

    given = from_args(ProcessConfig, args, Role.PROCESS)
    options = SwarmOptions(**{**from_args(SwarmOptions, args, Role.PROCESS),
                              "swarm_key": args.swarm_key or os.environ.get("GCBHA_SWARM_KEY")})
    options = wall_dead_after(options, given["liveliness"], given["dead_after_s"])
    link = None
    if given["faults"]:
        link = read_json(given["faults"])
        if not isinstance(link, dict):
            raise InputFileError(given["faults"], "", "expected a table of link faults (a "
                                                      "JSON object)")
    elif given["scenario"]:
        ids = sorted(a.id for a in load_instance(given["instance"]).agents)
        link = load_scenario(given["scenario"], ids, np.random.default_rng(args.seed)).link
    return ProcessConfig(**{**given, "mode": ZenohMode(given["mode"])}, options=options,
                         link=link)


def process_argv(cfg: ProcessConfig, faults_path: str | None = None) -> list[str]:
    """The flags that make a process of `cfg` (`ProcessConfig`'s schema, `to_argv`), the
    link faults in the file `faults_path`; the swarm key is left out (pass it as
    GCBHA_SWARM_KEY)."""
    return to_argv(replace(cfg, faults=faults_path))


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
