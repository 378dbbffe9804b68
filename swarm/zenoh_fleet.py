"""The multi-process launcher: the same swarm as OS processes through a Zenoh router.

`run_zenoh_swarm` does what `run_swarm` does in one process, with processes: it starts a
router (an embedded Python session in router mode, unless one is named), a planner process
and the robot processes (`swarm/process.py`, started with `subprocess`,
`agents_per_process` robots each: by default one per robot while there are at most
`PROCESSES_PER_CORE` robots per core, else grouped, see `auto_agents_per_process`), waits
until every process has declared its liveliness token (a token means "subscribed and ready"), fixes the swarm's time zero (`start {epoch}`,
a Unix time, re-sent with every task announcement), announces the tasks, injects the
scenario's robot faults, and watches with the very `Observer` of the in-process swarm until
`Observer.finished` or the time limit. Like `run_swarm` it never allocates.

Faults. Link faults (the scenario's `[link]` table) are written to `<run_dir>/faults.json`
and applied at receive in each robot process's transport, on the swarm clock. A crash is a
real SIGKILL of the process hosting the robot; with several robots per process, all of them
die (each is listed in `faults`). A restart is a new process for the same robots with the
next incarnation, standing where the first one died.

What robots executed reaches the launcher as `summary` messages (periodic, and a final one
at shutdown), not as files: that works across machines. A SIGKILLed robot's record is its
last periodic summary (at most `summary_every` time units old) and the moves of the path it
was walking (the summary's `leg`) that it had finished when it was killed: it drove its plan
until then, and there its body stays. Deliveries are observed live on `delivery`, so the
report's delivered list is complete in any case.

Run folder (`run_dir`, a temporary folder by default): `instance.json`, `faults.json`, and
one log file per process (`planner.log`, `robots-<ids>-inc<N>.log`: their stderr).

Shutdown, also on Ctrl-C (SIGINT ends the watch early; the report then shows the open
tasks): `stop` is published, the processes send their final summaries and close in order,
stragglers get SIGTERM and then SIGKILL; spawned processes also stop at the end of their
stdin, so they never outlive a launcher that was killed. Children run in their own session
so that a terminal's Ctrl-C reaches only the launcher, which stops them in order.
"""
from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from gcbha.scenarios.formats import save_instance
from gcbha.scenarios.model import Instance
from gcbha.transport.base import member_token, parse_token
from gcbha.transport.messages import Decoder, Message, Sender

from .actor import Executed
from .run import EXECUTING, Observer, SwarmOptions, real_tasks
from .process import (CLOSE_TIMEOUT_S, DEAD_AFTER_S, PLANNER, ProcessConfig, estimator_for,
                      process_argv, wall_dead_after)
from gcbha.agents.protocol import task_body
from .report import RobotRecord, RunFacts
from .scenario import Scenario
from gcbha.agents.tasks import RoutePoint

log = logging.getLogger(__name__)

ProgressFn = Callable[[dict], None]


class SwarmStartError(RuntimeError):
    """The swarm's processes did not all come up (the message says which, and why)."""


@dataclass
class ZenohOptions:
    """How the swarm is spread over processes (the `--transport zenoh` flags)."""

    router: str | None = None  # an existing router's endpoint; None: embed one
    agents_per_process: int | None = None  # None: auto (`auto_agents_per_process`)
    mode: str = "auto"  # robots' Zenoh mode: peer (mesh, survives a router restart), client,
    # or auto (`zenoh_mode`)
    lease_s: float = 1.0
    external: tuple[int, ...] = ()  # robots started by hand (`gcbha agent`), not spawned
    external_planner: bool = False
    startup_timeout: float = 120.0  # wall seconds for every process to declare itself
    summary_every: float = 2.0  # time units
    liveliness: bool = True
    dead_after_s: float = DEAD_AFTER_S  # with liveliness: silence this long (wall) at least
    run_dir: str | None = None
    python: str = sys.executable
    # wall seconds for processes to exit after `stop`, before SIGTERM: more than a robot's own
    # bound on closing its session, so that a slow but orderly close is not cut short (a
    # robot killed that way in the middle of its close exited with -15)
    stop_timeout: float = CLOSE_TIMEOUT_S + 5.0


PROCESSES_PER_CORE = 4
PEERS_PER_CORE = 16  # beyond this many processes per core, robots are Zenoh clients


def usable_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def auto_agents_per_process(robots: int, cores: int | None = None) -> int:
    """One robot per process while there are at most `PROCESSES_PER_CORE` robots per core,
    else as many per process as keeps the processes at about that many per core.

    Why (bench/zenoh_swarm.py, 50 robots and 100 tasks on 2 cores): every robot process
    pays an interpreter, numpy/scipy imports (about 0.5 CPU s at start) and a Zenoh
    session, and decodes every message once, whatever number of robots it hosts; 50
    single-robot processes spent 2-4 times the CPU of 8 processes of 7 robots to reach the
    same consensus, took 15-25 s to start instead of 4-6, and (in peer mode, a mesh of
    1225 links) missed Zenoh leases on the saturated machine."""
    cores = usable_cores() if cores is None else max(1, cores)
    limit = PROCESSES_PER_CORE * cores
    return 1 if robots <= limit else -(-robots // limit)


def zenoh_mode(mode: str, processes: int, cores: int | None = None) -> str:
    """`auto`: a peer mesh (it survives a router restart) while there are at most
    `PEERS_PER_CORE` processes per core, clients through the router beyond. On 2 cores
    (`bench/zenoh_swarm.py`, 100 tasks) meshes of 11 and 26 processes reached consensus in
    2.5 and 4.6 s; one of 51 (1,275 links) did not within 60 time units, while 51 clients did
    in 10-15 s."""
    if mode != "auto":
        return mode
    cores = usable_cores() if cores is None else max(1, cores)
    return "peer" if processes <= PEERS_PER_CORE * cores else "client"


@dataclass
class Proc:
    """A spawned process: robots (`ids`, `inc`) or the planner (`ids` empty)."""

    ids: tuple[int, ...]
    inc: int
    popen: subprocess.Popen
    log: IO
    killed: bool = False
    peak_rss_kb: int = 0
    cpu_s: float = 0.0  # user + system CPU seconds, as last sampled

    @property
    def running(self) -> bool:
        return self.popen.poll() is None


def _rss_kb(pid: int, field_name: str = "VmHWM") -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field_name + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


@dataclass
class Processes:
    """Spawns and stops the swarm's processes; never touches a process it did not start."""

    config: ProcessConfig
    zopts: ZenohOptions
    run_dir: Path
    faults_path: Path
    procs: list[Proc] = field(default_factory=list)

    def spawn(self, role: str, ids: tuple[int, ...] = (), inc: int = 0,
              positions: dict[int, tuple[int, int]] | None = None) -> Proc:
        name = "planner" if role == "planner" else \
            f"robots-{'-'.join(map(str, ids))}-inc{inc}"
        argv = [self.zopts.python, "-m", "gcbha.swarm.cli", role,
                *process_argv(self.config, str(self.faults_path))]
        if role == "agent":
            argv += ["--ids", ",".join(map(str, ids)), "--inc", str(inc)]
            for rid, (x, y) in sorted((positions or {}).items()):
                argv += ["--pos", f"{rid}:{x},{y}"]
        env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "error")}
        key = self.config.options.swarm_key
        if key:  # by environment, not argv: argv is visible to every user of the machine
            env["GCBHA_SWARM_KEY"] = key
        logf = open(self.run_dir / f"{name}.log", "w")  # noqa: SIM115 - closed in close()
        popen = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=logf, stderr=logf,
                                 env=env, start_new_session=True)
        proc = Proc(ids, inc, popen, logf)
        self.procs.append(proc)
        return proc

    def host(self, rid: int) -> Proc | None:
        """The running process of robot `rid`'s latest incarnation."""
        for p in reversed(self.procs):
            if rid in p.ids:
                return p if p.running and not p.killed else None
        return None

    def kill(self, proc: Proc) -> None:
        proc.peak_rss_kb = max(proc.peak_rss_kb, _rss_kb(proc.popen.pid))
        proc.cpu_s = max(proc.cpu_s, _cpu_s(proc.popen.pid))
        proc.killed = True
        proc.popen.send_signal(signal.SIGKILL)

    def sample_rss(self) -> None:
        """Peak memory and CPU time of the running processes, so far."""
        for p in self.procs:
            if p.running:
                p.peak_rss_kb = max(p.peak_rss_kb, _rss_kb(p.popen.pid))
                p.cpu_s = max(p.cpu_s, _cpu_s(p.popen.pid))

    def failed_early(self) -> list[Proc]:
        return [p for p in self.procs if not p.running and not p.killed]

    def log_tail(self, proc: Proc, lines: int = 5) -> str:
        proc.log.flush()
        path = Path(proc.log.name)
        text = path.read_text(errors="replace").strip().splitlines() if path.exists() else []
        return " | ".join(text[-lines:])

    async def stop(self, timeout: float) -> None:
        """Wait for the processes to exit after `stop`; then SIGTERM, then SIGKILL."""
        for p in self.procs:
            if p.running and p.popen.stdin:
                try:
                    p.popen.stdin.close()  # end of stdin: stop (if `stop` was not heard)
                except OSError:
                    pass
        for sig, wait in ((None, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            alive = [p for p in self.procs if p.running]
            if not alive:
                break
            if sig is not None:
                for p in alive:
                    p.popen.send_signal(sig)
            deadline = time.monotonic() + wait
            while any(p.running for p in alive) and time.monotonic() < deadline:
                await asyncio.sleep(0.05)

    def close(self) -> None:
        for p in self.procs:
            if p.running:  # pragma: no cover - stop() ran first
                p.popen.kill()
            try:
                p.popen.wait(5)
            except subprocess.TimeoutExpired:  # pragma: no cover
                log.error("process %s did not exit", p.popen.pid)
            if p.popen.stdin:
                try:
                    p.popen.stdin.close()
                except OSError:
                    pass
            p.log.close()


@dataclass
class Collector:
    """The launcher's view of the swarm on the bus: the `Observer` (states, deliveries),
    the robots' summaries, and the liveliness tokens."""

    observer: Observer
    summaries: dict[tuple[int, int], dict] = field(default_factory=dict)
    final: set[tuple[int, int]] = field(default_factory=set)
    tokens: set[str] = field(default_factory=set)
    committed: dict[int, bool] = field(default_factory=dict)  # robot -> has committed a task
    states: int = 0  # robot states seen (every robot's publications reach the launcher)
    declared_dead: set[tuple[int, int, int]] = field(default_factory=set)  # (by, robot, inc)

    def on_state(self, _topic: str, msg: Message) -> None:
        if msg.type != "state" or not isinstance(msg.src, int):
            return
        self.states += 1
        for m, inc in msg.body["dead"]:
            self.declared_dead.add((msg.src, m, inc))
        if not self.committed.get(msg.src):
            self.committed[msg.src] = any(w == msg.src for _, w in msg.body["committed"])

    def first_consensus(self, live: set[int]) -> bool:
        """Some robot committed, and every live robot has committed or wins nothing: what
        `run_swarm` calls the first consensus, seen from the bus (at most one rebroadcast
        period late)."""
        obs = self.observer
        return any(self.committed.get(a) for a in live) and all(
            self.committed.get(a) or a not in obs.winners.get(a, {a: a}).values()
            for a in live)

    def on_summary(self, _topic: str, msg: Message) -> None:
        if msg.type != "summary" or not isinstance(msg.src, int):
            return
        key = (msg.body["agent"], msg.inc)
        if key in self.final:
            return
        self.summaries[key] = msg.body
        if msg.body["final"]:
            self.final.add(key)

    token_losses: list[str] = field(default_factory=list)  # tokens withdrawn, in order

    def on_member(self, name: str, alive: bool) -> None:
        (self.tokens.add if alive else self.tokens.discard)(name)
        if not alive:
            self.token_losses.append(name)

    def joined(self) -> set[str]:
        """Tokens seen, and robots heard from (their pre-start summaries)."""
        return self.tokens | {member_token(rid, inc) for rid, inc in self.summaries}

    def latest(self, rid: int) -> tuple[int, dict] | None:
        incs = sorted(inc for r, inc in self.summaries if r == rid)
        return (incs[-1], self.summaries[(rid, incs[-1])]) if incs else None


def walked(body: dict, killed_at: float | None = None) -> list[tuple]:
    """The moves a robot made, from its summary; for one killed at `killed_at` (time units),
    also those of the path it was walking that it finished by then (a summary is up to
    `summary_every` old, and the robot drove its plan until it died)."""
    def move(m: list) -> tuple:
        return m[0], int(m[1]), int(m[2]), m[3], int(m[4]), int(m[5])

    moves = [move(m) for m in body["moves"]]
    if killed_at is not None:
        done = moves[-1][3] if moves else -math.inf
        moves += [move(m) for m in body["leg"]
                  if done < m[3] and m[3] * body["tick"] <= killed_at + 1e-9]
    return moves


def stood(body: dict, killed_at: float | None = None) -> tuple[int, int]:
    """Where the robot of this summary stands (for one killed at `killed_at`: where it died)."""
    moves = walked(body, killed_at)
    return (moves[-1][4], moves[-1][5]) if moves else (int(body["pos"][0]), int(body["pos"][1]))


def executed_from_summary(body: dict, pieces: dict, killed_at: float | None = None) -> Executed:
    """Rebuild an actor's `Executed` record from its summary (committed points by piece)."""
    ex = Executed()
    ex.moves = walked(body, killed_at)
    ex.tick = body["tick"]
    ex.events = [{"task": j, "kind": k, "t": t} for j, k, t in body["events"]]
    ex.committed = [RoutePoint(pieces[j], k, (int(x), int(y)), eta)
                    for j, k, x, y, eta in body["committed"] if j in pieces]
    ex.plan_failures = body["plan_failures"]
    return ex


async def run_zenoh_swarm(instance: Instance, options: SwarmOptions, scenario: Scenario,
                          zopts: ZenohOptions | None = None,
                          progress: ProgressFn | None = None) -> tuple[RunFacts, dict]:
    """Run one multi-process swarm; return the report's facts and what tests and benches
    look at (`processes`, `collector`, `endpoint`, `run_dir`, `consensus_wall_s`)."""
    from gcbha.transport.zenoh import ZenohTransport, start_router

    zopts = zopts or ZenohOptions()
    options = wall_dead_after(options, zopts.liveliness, zopts.dead_after_s)
    if zopts.agents_per_process is not None and zopts.agents_per_process < 1:
        raise ValueError("agents_per_process: at least 1 (or None: auto)")
    loop = asyncio.get_running_loop()
    wall0 = time.perf_counter()
    run_dir = Path(zopts.run_dir or tempfile.mkdtemp(prefix="gcbha-zenoh-"))
    run_dir.mkdir(parents=True, exist_ok=True)
    inst_path, faults_path = run_dir / "instance.json", run_dir / "faults.json"
    save_instance(instance, inst_path)
    faults_path.write_text(json.dumps(scenario.link))
    ids = sorted(a.id for a in instance.agents)
    unknown = set(zopts.external) - set(ids)
    if unknown:
        raise ValueError(f"external: no robot {sorted(unknown)[0]}")
    pieces = {t.id: t for t in real_tasks(instance)}
    collector = Collector(Observer(pieces))
    interrupted = asyncio.Event()
    loop.add_signal_handler(signal.SIGINT, interrupted.set)
    router = None
    endpoint = zopts.router
    observer = None
    procs: Processes | None = None
    faults: list[dict] = []
    live: set[int] = set()
    consensus_at = consensus_wall = consensus_messages = None
    cpu: dict[str, dict[str, float]] = {}  # CPU seconds so far at time zero, at consensus
    t0 = loop.time()
    now = lambda: (loop.time() - t0) / options.time_unit  # noqa: E731
    spawned = [i for i in ids if i not in set(zopts.external)]
    k = zopts.agents_per_process or auto_agents_per_process(len(spawned))
    mode = zenoh_mode(zopts.mode, -(-len(spawned) // k) + (not zopts.external_planner))
    try:
        if endpoint is None:
            router, endpoint = start_router(lease_s=zopts.lease_s)
        pcfg = ProcessConfig((endpoint,), str(inst_path), options, mode, zopts.lease_s,
                             link=scenario.link, liveliness=zopts.liveliness,
                             summary_every=zopts.summary_every, stop_on_eof=True)
        procs = Processes(pcfg, zopts, run_dir, faults_path)
        observer = await ZenohTransport.open("observer", options.swarm, router=endpoint,
                                             mode=mode, lease_s=zopts.lease_s,
                                             decoder=Decoder(options.swarm,
                                                             key=options.swarm_key))
        for topic in ("state", "delivery"):
            observer.subscribe_messages(topic, collector.observer.on_message)
        observer.subscribe_messages("summary", collector.on_summary)
        observer.subscribe_messages("state", collector.on_state)
        observer.watch_members(collector.on_member)
        announcer = Sender(options.swarm, "observer", 0, options.swarm_key)
        if not zopts.external_planner:
            procs.spawn("planner")
        for n in range(0, len(spawned), k):
            procs.spawn("agent", tuple(spawned[n:n + k]))
        expected = {member_token(i, 0) for i in ids} | {PLANNER}
        await _wait_ready(collector, expected, procs, zopts.startup_timeout, interrupted,
                          progress)
        cpu["start"] = _cpu_sample(procs)
        epoch = time.time() + 0.05
        t0 = loop.time() + (epoch - time.time())
        wall0 = time.perf_counter()
        announce_every = options.announce_every * options.time_unit
        tasks_body = {"tasks": [task_body(t) for t in instance.tasks]}

        async def announce() -> None:
            while True:
                stamp = max(0.0, now())
                await observer.publish("start", announcer.encode("start", {"epoch": epoch},
                                                                 stamp))
                await observer.publish("tasks", announcer.encode("tasks", tasks_body, stamp))
                await asyncio.sleep(announce_every)

        background = [asyncio.create_task(announce()),
                      asyncio.create_task(_inject(scenario, procs, collector, faults, now,
                                                  options.time_unit, set(zopts.external)))]
        limit = options.time_limit or max((t.t_end for t in instance.tasks),
                                          default=0.0) + 10.0
        last_rss = 0.0
        try:
            while now() < limit and not interrupted.is_set():
                await asyncio.sleep(options.rebroadcast * options.time_unit)
                live = _live(ids, procs, collector, set(zopts.external), faults, now())
                obs = collector.observer
                if consensus_at is None and collector.first_consensus(live):
                    consensus_at, consensus_wall = now(), time.perf_counter() - wall0
                    consensus_messages = collector.states
                    cpu["consensus"] = _cpu_sample(procs)
                if time.monotonic() - last_rss > 1.0:
                    procs.sample_rss()
                    last_rss = time.monotonic()
                if progress is not None:
                    progress(_progress(now(), live, collector, len(pieces)))
                if obs.finished(now(), live) and now() > options.quiet * 2:
                    break
        finally:
            for b in background:
                b.cancel()
            await asyncio.gather(*background, return_exceptions=True)
        if interrupted.is_set():
            faults.append({"t": now(), "event": "interrupted"})
        end = now()
        wall_s = time.perf_counter() - wall0
    finally:
        loop.remove_signal_handler(signal.SIGINT)
        if procs is not None:
            procs.sample_rss()
        stopper = None
        if observer is not None:
            stopper = asyncio.create_task(_keep_stopping(observer, options, now))
        if procs is not None:
            await procs.stop(zopts.stop_timeout)
            external = {member_token(i, _inc(collector, i)) for i in zopts.external}
            external |= {PLANNER} if zopts.external_planner else set()
            # hand-started processes: until they have sent their final summaries and left
            await _until(lambda: not external & collector.tokens and all(
                (i, _inc(collector, i)) in collector.final for i in zopts.external),
                zopts.stop_timeout if external else 0.0)
        if stopper is not None:
            stopper.cancel()
            await asyncio.gather(stopper, return_exceptions=True)
        if procs is not None:
            await asyncio.sleep(0.1)  # the last summaries still in the loop's queue
            procs.close()
        if observer is not None:
            await observer.close()
        if router is not None:
            await asyncio.to_thread(router.close)
    # a hand-started robot whose token lapsed at the last look (a lossy link stalls its
    # lease) but which ran to the end and sent its final summary was live all the same
    live |= {i for i in zopts.external if (i, _inc(collector, i)) in collector.final}
    records = _records(instance, collector, pieces, live, killed_at(faults))
    counters: dict[str, int] = {}
    dropped: dict[str, int] = {}
    for (_rid, _inc_), body in sorted(collector.summaries.items()):
        for name, value in body["counters"]:
            if name.startswith("dropped:"):
                dropped[name[8:]] = dropped.get(name[8:], 0) + value
            else:
                counters[name] = counters.get(name, 0) + value
    counters["processes"] = len(procs.procs) if procs else 0
    counters["observer_dropped"] = observer.stats.dropped_malformed if observer else 0
    facts = RunFacts(records, dict(collector.observer.deliveries), pieces,
                     estimator_for(instance, options), end, wall_s, consensus_at, faults,
                     counters, dropped)
    extra = {"processes": procs.procs if procs else [], "collector": collector,
             "endpoint": endpoint, "run_dir": run_dir, "consensus_wall_s": consensus_wall,
             "consensus_messages": consensus_messages, "cpu": cpu,
             "interrupted": interrupted.is_set()}
    return facts, extra


def _cpu_sample(procs: Processes) -> dict[str, float]:
    """CPU seconds used so far by the robot processes, the planner, and this launcher (the
    embedded router and the observer)."""
    procs.sample_rss()
    return {"robots": sum(p.cpu_s for p in procs.procs if p.ids),
            "planner": sum(p.cpu_s for p in procs.procs if not p.ids),
            "launcher": time.process_time()}


async def _keep_stopping(observer, options: SwarmOptions, now: Callable[[], float]) -> None:
    """Publish `stop` now and every 0.3 s until cancelled: one lost or early copy must not
    leave a hand-started process running (spawned ones also see their stdin close)."""
    sender = Sender(options.swarm, "observer", 0, options.swarm_key)
    while True:
        try:
            await observer.publish("stop", sender.encode("stop", {"reason": "done"},
                                                         max(0.0, now())))
        except Exception as exc:  # noqa: BLE001 - shutting down regardless
            log.warning("stop not published: %r", exc)
            return
        await asyncio.sleep(0.3)


def _inc(collector: Collector, rid: int) -> int:
    latest = collector.latest(rid)
    return latest[0] if latest else 0


async def _until(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    return cond()


async def _wait_ready(collector: Collector, expected: set[str], procs: Processes,
                      timeout: float, interrupted: asyncio.Event,
                      progress: ProgressFn | None) -> None:
    """Until every expected token is declared; fail fast when a process died on the way."""
    deadline = time.monotonic() + timeout
    while not expected <= collector.joined():
        failed = procs.failed_early()
        if failed:
            p = failed[0]
            who = f"robots {list(p.ids)}" if p.ids else "the planner"
            raise SwarmStartError(f"{who} exited with {p.popen.returncode} before joining: "
                                  f"{procs.log_tail(p)}")
        if interrupted.is_set():
            raise SwarmStartError("interrupted while the processes were joining")
        if time.monotonic() > deadline:
            missing = sorted(expected - collector.joined())
            raise SwarmStartError(f"not joined after {timeout:.0f} s: {', '.join(missing[:10])}"
                                  f"{' ...' if len(missing) > 10 else ''}")
        if progress is not None:
            progress({"t": 0.0, "joining": len(expected & collector.joined()),
                      "expected": len(expected)})
        await asyncio.sleep(0.05)


def _live(ids: list[int], procs: Processes, collector: Collector, external: set[int],
          faults: list[dict], now: float) -> set[int]:
    """Spawned robots whose process runs, and hand-started ones whose token is declared. A
    spawned process that exited on its own is reported once as a fault."""
    live = set()
    for rid in ids:
        if rid in external:
            if any(parse_token(t) and parse_token(t)[0] == rid for t in collector.tokens):
                live.add(rid)
            continue
        if procs.host(rid) is not None:
            live.add(rid)
    for p in procs.procs:
        if p.ids and not p.running and not p.killed:
            p.killed = True  # report once
            for rid in p.ids:
                faults.append({"t": now, "event": "exited", "robot": rid, "inc": p.inc,
                               "code": p.popen.returncode})
    return live


async def _inject(scenario: Scenario, procs: Processes, collector: Collector,
                  faults: list[dict], now: Callable[[], float], time_unit: float,
                  external: set[int]) -> None:
    """The scenario's crashes as SIGKILL of the hosting processes, restarts as new ones."""
    events = sorted([(c.at, "crash", c) for c in scenario.crashes]
                    + [(c.at + c.restart_after, "restart", c) for c in scenario.crashes
                       if c.restart_after is not None], key=lambda e: (e[0], e[1]))
    killed: dict[int, tuple[int, ...]] = {}  # crash event -> the robots it took down
    for at, kind, crash in events:
        await asyncio.sleep(max(0.0, (at - now()) * time_unit))
        if kind == "crash":
            down: list[int] = []
            for rid in crash.ids:
                if rid in external:
                    faults.append({"t": now(), "event": "crash skipped", "robot": rid,
                                   "reason": "started by hand"})
                    continue
                proc = procs.host(rid)
                if proc is None:
                    continue
                procs.kill(proc)
                for victim in proc.ids:
                    down.append(victim)
                    faults.append({"t": now(), "event": "crash", "robot": victim,
                                   "inc": proc.inc, "pid": proc.popen.pid})
            killed[id(crash)] = tuple(sorted(down))
        else:
            victims = [r for r in killed.get(id(crash), ()) if procs.host(r) is None]
            if not victims:
                continue
            inc = 1 + max(p.inc for p in procs.procs if set(p.ids) & set(victims))
            positions = {}
            for rid in victims:
                latest = collector.latest(rid)
                if latest is not None:
                    positions[rid] = stood(latest[1], killed_at(faults).get((rid, latest[0])))
            procs.spawn("agent", tuple(victims), inc, positions)
            for rid in victims:
                faults.append({"t": now(), "event": "restart", "robot": rid, "inc": inc})


def killed_at(faults: list[dict]) -> dict[tuple[int, int], float]:
    """(robot, incarnation) -> when the launcher killed it (time units)."""
    return {(f["robot"], f["inc"]): f["t"] for f in faults if f["event"] == "crash"}


def _records(instance: Instance, collector: Collector, pieces: dict, live: set[int],
             killed: dict[tuple[int, int], float]) -> list[RobotRecord]:
    records = []
    for agent in sorted(instance.agents, key=lambda a: a.id):
        incs = sorted(inc for rid, inc in collector.summaries if rid == agent.id)
        executed = [executed_from_summary(collector.summaries[(agent.id, i)], pieces,
                                          killed.get((agent.id, i))) for i in incs]
        alive = agent.id in live
        views = None
        if alive and incs:
            views = {j: w for j, w in collector.summaries[(agent.id, incs[-1])]["views"]}
        records.append(RobotRecord(agent, alive, executed, views))
    return records


def _progress(now: float, live: set[int], collector: Collector, n_pieces: int) -> dict:
    obs = collector.observer
    latest = [collector.latest(r) for r in live]
    counters = [dict(b["counters"]) for _, b in filter(None, latest)]
    return {
        "t": now,
        "robots": len(live),
        "executing": sum(obs.status.get(a) == EXECUTING for a in live),
        "committed": sum(len(b["committed"]) // 2 for b in collector.summaries.values()),
        "delivered": len(obs.deliveries),
        "tasks": n_pieces,
        "sent": sum(c.get("sent", 0) for c in counters),
        "lost": sum(c.get("lost", 0) for c in counters),
    }



def describe(extra: dict[str, Any]) -> dict[str, Any]:
    """Process facts for the report's reader: peak memory per process, where the logs are."""
    procs = extra.get("processes", [])
    return {"run_dir": str(extra.get("run_dir")), "endpoint": extra.get("endpoint"),
            "processes": [{"robots": list(p.ids), "inc": p.inc, "pid": p.popen.pid,
                           "peak_rss_kb": p.peak_rss_kb, "killed": p.killed,
                           "exit": p.popen.returncode} for p in procs]}
