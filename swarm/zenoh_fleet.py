"""The Zenoh fleet: the same swarm as OS processes through a Zenoh router (a `run.Fleet`).

It starts a router (an embedded Python session in router mode, unless one is named), a
planner process and the robot processes (`swarm/process.py`, `agents_per_process` robots
each, see `procs.auto_agents_per_process`), waits until every process has declared its
liveliness token (a token means "subscribed and ready"), and fixes the swarm's time zero
(`start {epoch}`, a Unix time, re-sent with every announcement). `run` does the rest.

Faults. The scenario's `[link]` table is written to `<run_dir>/faults.json` and applied at
receive in each robot process's transport (`scenario.link_faults`). A crash is a real
SIGKILL of the process hosting the robot; with several robots per process, all of them die
(each is listed in `faults`). A restart is a new process for the same robots with the next
incarnation, standing where the first one died.

What robots executed reaches the launcher as `summary` messages (periodic, and a final one
at shutdown), not as files: that works across machines. A SIGKILLed robot's record is its
last periodic summary (at most `summary_every` time units old) and the moves of the path it
was walking (the summary's `leg`) that it had finished when it was killed: it drove its plan
until then, and there its body stays.

Run folder (`run_dir`, a temporary folder by default, removed after a run that went well):
`instance.json`, `faults.json`, and one log file per process (`planner.log`,
`robots-<ids>-inc<N>.log`: their stderr).

Shutdown, also on SIGINT or SIGTERM (`interrupt.py`: the watch ends early and the report
shows the open tasks): `stop` is published, the processes send their final summaries and
close in order, stragglers get SIGTERM and then SIGKILL (at once after a second signal);
spawned processes also stop at the end of their stdin, so they never outlive a launcher
that was killed. Children run in their own session so that a terminal's Ctrl-C reaches only
the launcher, which stops them in order. The run folder is removed unless it was asked for
(`run_dir`) or something died.
"""
from __future__ import annotations

import asyncio
import json
import logging
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from gcbha.agents.protocol import LAUNCHER, PLANNER
from gcbha.scenarios.formats import save_instance
from gcbha.scenarios.model import Instance
from gcbha.transport.base import member_token, parse_token

from .interrupt import Interrupt
from .lag import combined
from .options import SwarmOptions, ZenohOptions, wall_dead_after, with_credentials
from .procs import Processes, auto_agents_per_process, zenoh_mode
from .process import ProcessConfig
from .report import RobotRecord, RunFacts
from .run import Observer, ProgressFn, Watch, real_tasks, run
from .scenario import Crash, Scenario
from .protocol import make_decoder, make_sender
from .summary import Collector, executed_from_summary, killed_at, stood

log = logging.getLogger(__name__)


class SwarmStartError(RuntimeError):
    """The swarm's processes did not all come up (the message says which, and why)."""


class ZenohFleet:
    """The `Fleet` of robot and planner processes (see `run.Fleet`)."""

    def __init__(self, instance: Instance, options: SwarmOptions, scenario: Scenario,
                 zopts: ZenohOptions | None = None) -> None:
        self.zopts = zopts = zopts or ZenohOptions()
        if zopts.agents_per_process is not None and zopts.agents_per_process < 1:
            raise ValueError("agents_per_process: at least 1 (or None: auto)")
        self.ids = sorted(a.id for a in instance.agents)
        unknown = set(zopts.external) - set(self.ids)
        if unknown:
            raise ValueError(f"external: no robot {sorted(unknown)[0]}")
        if (zopts.external or zopts.external_planner) and not options.swarm_key:
            raise ValueError("--external-agents/--external-planner: hand-started processes "
                             "sign with the launcher's key: give --swarm-key (or "
                             "GCBHA_SWARM_KEY) to both")
        options = with_credentials(options)  # a fresh random key and run id, unless given
        self.instance, self.options, self.scenario = instance, options, scenario
        self.observer = Observer({t.id: t for t in real_tasks(instance)}, set(self.ids),
                                 options.freshness(self._clock))
        self.collector = Collector()
        self.faults: list[dict] = []
        self.notify: Callable[[str], None] | None = None
        self._started = False
        self.epoch = 0.0
        self.external = set(zopts.external)
        self.procs: Processes | None = None
        self.cpu: dict[str, dict[str, float]] = {}  # CPU seconds at time zero, at consensus
        self.consensus_wall: float | None = None
        self.consensus_messages: int | None = None
        self.run_dir = Path(zopts.run_dir or tempfile.mkdtemp(prefix="gcbha-zenoh-"))
        self.endpoint = zopts.router
        self._router = self._transport = None
        self._announcer = make_sender(options.swarm, LAUNCHER, 0, options.swarm_key,
                                      options.run)
        self.interrupt = Interrupt()  # (`run` gives its own)
        self._t0 = 0.0
        self._last_rss = 0.0
        self._stopped = False

    def now(self) -> float:
        return (asyncio.get_running_loop().time() - self._t0) / self.options.time_unit

    def _clock(self) -> float | None:
        """The swarm's time once it has started (stamps before then are not compared)."""
        return self.now() if self._started else None

    async def start(self) -> None:
        from gcbha.transport.zenoh import ZenohTransport, start_router

        zopts, options = self.zopts, self.options
        loop = asyncio.get_running_loop()
        self._t0 = loop.time()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        inst_path, faults_path = self.run_dir / "instance.json", self.run_dir / "faults.json"
        save_instance(self.instance, inst_path)
        faults_path.write_text(json.dumps(self.scenario.link))
        spawned = [i for i in self.ids if i not in self.external]
        k = zopts.agents_per_process or auto_agents_per_process(len(spawned))
        mode = zenoh_mode(zopts.mode, -(-len(spawned) // k) + (not zopts.external_planner))
        if self.endpoint is None:
            self._router, self.endpoint = start_router(lease_s=zopts.lease_s)
        pcfg = ProcessConfig((self.endpoint,), str(inst_path), options=options, mode=mode,
                             lease_s=zopts.lease_s, link=self.scenario.link, liveliness=zopts.liveliness,
                             summary_every=zopts.summary_every, stop_on_eof=True,
                             connect_timeout_s=0.0)
        self.procs = Processes(pcfg, zopts, self.run_dir, faults_path)
        self._transport = t = await ZenohTransport.open(
            LAUNCHER, options.swarm, router=self.endpoint, mode=mode, lease_s=zopts.lease_s,
            decoder=make_decoder(options.swarm, options.swarm_key, options.run))
        for topic in ("state", "delivery", "plan_ack"):
            t.subscribe_messages(topic, self.observer.on_message)
        t.subscribe_messages("summary", self.collector.on_summary)
        t.subscribe_messages("plan_ack", self.collector.on_ack)
        t.watch_members(self.collector.on_member)
        if not zopts.external_planner:
            self.procs.spawn("planner")
        for n in range(0, len(spawned), k):
            self.procs.spawn("agent", tuple(spawned[n:n + k]))
        expected = {member_token(i, 0) for i in self.ids} | {PLANNER}
        await self._wait_ready(expected)
        if self.interrupt.asked.is_set():
            return  # (the run ends before it starts)
        self.cpu["start"] = self._cpu_sample()
        self.epoch = time.time() + 0.05
        self._t0 = loop.time() + (self.epoch - time.time())
        self._started = True

    async def _wait_ready(self, expected: set[str]) -> None:
        """Until every expected token is declared; fail fast when a process died on the way."""
        procs, collector = self.procs, self.collector
        timeout = self.zopts.startup_timeout
        deadline = time.monotonic() + timeout
        while not expected <= collector.joined():
            failed = procs.failed_early()
            if failed:
                p = failed[0]
                who = f"robots {list(p.ids)}" if p.ids else "the planner"
                raise SwarmStartError(f"{who} exited with {p.popen.returncode} before "
                                      f"joining: {procs.log_tail(p)}")
            if self.interrupt.asked.is_set():
                return
            if time.monotonic() > deadline:
                missing = sorted(expected - collector.joined())
                raise SwarmStartError(f"not joined after {timeout:.0f} s: "
                                      f"{', '.join(missing[:10])}"
                                      f"{' ...' if len(missing) > 10 else ''}")
            if self.progress is not None:
                self.progress({"t": 0.0, "joining": len(expected & collector.joined()),
                               "expected": len(expected)})
            await asyncio.sleep(0.05)

    progress: ProgressFn | None = None

    async def publish(self, type: str, body: dict) -> None:
        stamp = max(0.0, self.now())
        await self._transport.publish(type, self._announcer.encode(type, body, stamp))

    def live(self, now: float) -> set[int]:
        """Spawned robots whose process runs, and hand-started ones whose token is declared
        or whose states were heard within dead-after: a lossy link stalls a token's lease
        well short of that, and a run that ended while one was stalled ended without the
        robot's agreement, which its final summary then reported.
        A spawned process that exited on its own is reported once as a fault."""
        live = set()
        for rid in self.ids:
            if rid in self.external:
                if any(parse_token(t) and parse_token(t)[0] == rid
                       for t in self.collector.tokens) or \
                        self.observer.silent_for(rid, now) <= self.options.dead_after:
                    live.add(rid)
            elif self.procs.host(rid) is not None:
                live.add(rid)
        for p in self.procs.procs:
            if not p.running and not p.killed:
                p.killed = True  # report once
                who = f"robots {','.join(map(str, p.ids))}" if p.ids else "the planner"
                line = (f"{who} exited with {p.popen.returncode}: "
                        f"{self.procs.log_tail(p, 2) or 'no log'}")
                for rid in p.ids or (None,):
                    self.faults.append({"t": now, "event": "exited", "robot": rid,
                                        "inc": p.inc, "code": p.popen.returncode,
                                        "error": line})
                if self.notify is not None:
                    self.notify(line)
        return live

    def crash(self, crash: Crash, now: float) -> tuple[int, ...]:
        down: list[int] = []
        for rid in crash.ids:
            if rid in self.external:
                self.faults.append({"t": now, "event": "crash skipped", "robot": rid,
                                    "reason": "started by hand"})
                continue
            proc = self.procs.host(rid)
            if proc is None:
                continue
            self.procs.kill(proc)
            for victim in proc.ids:
                down.append(victim)
                self.faults.append({"t": now, "event": "crash", "robot": victim,
                                    "inc": proc.inc, "pid": proc.popen.pid})
        return tuple(sorted(down))

    def restart(self, robots: tuple[int, ...], now: float) -> None:
        procs = self.procs
        victims = [r for r in robots if procs.host(r) is None]
        if not victims:
            return
        inc = 1 + max(p.inc for p in procs.procs if set(p.ids) & set(victims))
        positions = {}
        for rid in victims:
            latest = self.collector.latest(rid)
            if latest is not None:
                positions[rid] = stood(latest[1], killed_at(self.faults).get((rid, latest[0])),
                                       self.collector.taken.get((rid, latest[0]), ()))
        procs.spawn("agent", tuple(victims), inc, positions)
        for rid in victims:
            self.faults.append({"t": now, "event": "restart", "robot": rid, "inc": inc})

    def tick(self, now: float, progress: dict) -> None:
        if time.monotonic() - self._last_rss > 1.0:
            self.procs.sample_rss()
            self._last_rss = time.monotonic()
        latest = [self.collector.latest(r) for r in self.live(now)]
        counters = [dict(b.counters) for _, b in filter(None, latest)]
        progress.update(sent=sum(c.get("sent", 0) for c in counters),
                        lost=sum(c.get("lost", 0) for c in counters))

    def consensus(self, wall_s: float) -> None:
        self.consensus_wall, self.consensus_messages = wall_s, self.observer.states
        self.cpu["consensus"] = self._cpu_sample()

    def _cpu_sample(self) -> dict[str, float]:
        """CPU seconds used so far by the robot processes, the planner, and this launcher
        (the embedded router and the observer)."""
        procs = self.procs
        procs.sample_rss()
        return {"robots": sum(p.cpu_s for p in procs.procs if p.ids),
                "planner": sum(p.cpu_s for p in procs.procs if not p.ids),
                "launcher": time.process_time()}

    async def stop(self, hurry: asyncio.Event | None = None) -> None:
        if self._stopped:
            return
        self._stopped = True
        zopts, collector, procs = self.zopts, self.collector, self.procs
        hurry = hurry or asyncio.Event()
        stopper = None
        if self._transport is not None:
            stopper = asyncio.create_task(self._keep_stopping())
        if procs is not None:
            procs.sample_rss()
            await procs.stop(zopts.stop_timeout, hurry)
            external = {member_token(i, collector.inc(i)) for i in zopts.external}
            external |= {PLANNER} if zopts.external_planner else set()
            # hand-started processes: until they have sent their final summaries and left
            await _until(lambda: hurry.is_set() or not external & collector.tokens and all(
                (i, collector.inc(i)) in collector.final for i in zopts.external),
                zopts.stop_timeout if external else 0.0)
        if stopper is not None:
            stopper.cancel()
            await asyncio.gather(stopper, return_exceptions=True)
        if procs is not None:
            await asyncio.sleep(0.1)  # the last summaries still in the loop's queue
            procs.close()
        if self._transport is not None:
            await self._transport.close()
        if self._router is not None:
            await asyncio.to_thread(self._router.close)
        if not self.kept_logs:  # a temporary folder of a run that went well: nothing to read
            shutil.rmtree(self.run_dir, ignore_errors=True)

    @property
    def kept_logs(self) -> bool:
        """The run folder stays when it was asked for, or when something went wrong."""
        return self.zopts.run_dir is not None or any(
            f["event"] in ("died", "exited") for f in self.faults)

    async def _keep_stopping(self) -> None:
        """Publish `stop` now and every 0.3 s until cancelled: one lost or early copy must
        not leave a hand-started process running (spawned ones also see their stdin close)."""
        while True:
            try:
                await self.publish("stop", {"reason": "done"})
            except Exception as exc:  # noqa: BLE001 - shutting down regardless
                log.warning("stop not published: %r", exc)
                return
            await asyncio.sleep(0.3)

    def records(self, end: float, live: set[int]) -> list[RobotRecord]:
        # a hand-started robot whose token lapsed at the last look (a lossy link stalls its
        # lease) but which ran to the end and sent its final summary was live all the same
        collector = self.collector
        live = live | {i for i in self.external if (i, collector.inc(i)) in collector.final}
        killed = killed_at(self.faults)
        records = []
        for agent in sorted(self.instance.agents, key=lambda a: a.id):
            incs = sorted(inc for rid, inc in collector.summaries if rid == agent.id)
            executed = [executed_from_summary(collector.summaries[(agent.id, i)],
                                              self.observer.pieces, killed.get((agent.id, i)),
                                              collector.taken.get((agent.id, i), ()))
                        for i in incs]
            alive = agent.id in live
            views = None
            if alive and incs:
                views = dict(collector.summaries[(agent.id, incs[-1])].views)
            records.append(RobotRecord(agent, alive, executed, views))
        return records

    def counters(self) -> tuple[dict[str, int], dict[str, int]]:
        counters: dict[str, int] = {}
        dropped: dict[str, int] = {}
        for body in self.collector.summaries.values():
            for name, value in body.counters:
                if name.startswith("dropped:"):
                    dropped[name[8:]] = dropped.get(name[8:], 0) + value
                else:
                    counters[name] = counters.get(name, 0) + value
        counters["processes"] = len(self.procs.procs) if self.procs else 0
        t = self._transport
        counters["observer_dropped"] = t.stats.dropped_malformed if t else 0
        return counters, dropped

    def loop_lag(self) -> dict | None:
        return combined([b.lag for b in self.collector.summaries.values()])

    def extra(self) -> dict[str, Any]:
        return {"processes": self.procs.procs if self.procs else [],
                "collector": self.collector, "observer": self.observer,
                "endpoint": self.endpoint, "run_dir": self.run_dir,
                "consensus_wall_s": self.consensus_wall,
                "consensus_messages": self.consensus_messages, "cpu": self.cpu,
                "kept_logs": self.kept_logs,
                "interrupted": self.interrupt.name}


async def run_zenoh_swarm(instance: Instance, options: SwarmOptions, scenario: Scenario,
                          zopts: ZenohOptions | None = None,
                          progress: ProgressFn | None = None,
                          notify: Callable[[str], None] | None = None,
                          watch: Watch | None = None) -> tuple[RunFacts, dict]:
    """One multi-process swarm (`run` with a `ZenohFleet`); returns the report's facts and
    what tests and benches look at (`processes`, `collector`, `endpoint`, `run_dir`, ...)."""
    zopts = zopts or ZenohOptions()
    options = wall_dead_after(options, zopts.liveliness, zopts.dead_after_s)
    fleet = ZenohFleet(instance, options, scenario, zopts)
    fleet.progress = progress
    return await run(instance, fleet.options, scenario, fleet, progress, notify, watch)


async def _until(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    return cond()


def describe(extra: dict[str, Any]) -> dict[str, Any]:
    """Process facts for the report's reader: peak memory per process, where the logs are."""
    procs = extra.get("processes", [])
    return {"run_dir": str(extra.get("run_dir")), "endpoint": extra.get("endpoint"),
            "processes": [{"robots": list(p.ids), "inc": p.inc, "pid": p.popen.pid,
                           "peak_rss_kb": p.peak_rss_kb, "peak_pss_kb": p.peak_pss_kb,
                           "killed": p.killed,
                           "exit": p.popen.returncode} for p in procs]}
