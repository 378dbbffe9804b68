"""The swarm's OS processes over Zenoh: robot processes and the planner process.

A robot process drives the very `SwarmMember` + `RobotActor` of the in-process swarm, only
with a `ZenohTransport` and the wall clock (`time_unit` seconds per time unit); the planner
process wraps the very `LegPlanner` + `PlannerService`. Nothing here allocates or plans
differently: this module only opens Zenoh, waits for the swarm's time zero, runs the actors,
reports what they executed, and shuts down in order.

Protocol between the processes and the launcher (`agents/zenoh_swarm.py`), all on
`gcbha/<swarm>/...` and signed like every other message when a swarm key is set:

- liveliness tokens `members/<id>.<inc>` for robots and `members/planner` for the planner,
  declared once the process is subscribed, so a token means "ready"; SIGKILL withdraws it at
  once, and a robot that still hears the rest of the swarm declares a peer whose token
  went and who is heard of no more dead (`TokenWatch`: at once after a death, after a
  grace after a lease of silence), instead of waiting `dead_after`, which is therefore
  raised to `DEAD_AFTER_S` wall seconds (`wall_dead_after`): on a busy machine a live
  process can be silent for seconds;
- `start {epoch}`: the wall time (Unix seconds) of the swarm's time zero, re-sent with the
  task announcement, so late joiners and restarted robots agree on the clock (machines
  must share the time, e.g. by NTP);
- `summary`: what each robot executed (moves, pickups/deliveries, committed routes, final
  view, counters), every `summary_every` time units when it changed and once more at
  shutdown (`final`). A SIGKILLed robot's record is its last periodic summary; deliveries
  are also seen live on `delivery`, so none is lost from the report;
- `stop {reason}`: every process shuts down (so do SIGTERM, SIGINT, and with
  `stop_on_eof` the end of stdin, which is how spawned processes never outlive a launcher
  that died).

Fault scenarios: the link table of a scenario (`[link]`) is applied at receive in each
robot's transport, on the swarm clock (delays and partition times are in time units, as
in-process, where one time unit is one virtual second). The communication range is not
applied across processes (no process knows the others' positions).

Shutdown order (see transport/zenoh.py): cancel the actors, publish final summaries,
undeclare (transport close), then close the session; never in `atexit`/`__del__`.
"""
from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcbha.planner.distance import Estimator, Exact, make_estimator
from gcbha.scenarios.formats import load_instance
from gcbha.scenarios.model import Instance
from gcbha.transport.base import member_token, parse_token
from gcbha.transport.faults import Delay, FaultModel
from gcbha.transport.messages import Decoder, Message, Sender

from .actor import RobotActor
from .allocators import DEFAULT_ESTIMATOR
from .launcher import SwarmOptions, parking
from .member import RELAY_MODES, SwarmMember

log = logging.getLogger(__name__)

PLANNER = "planner"
DEAD_AFTER_S = 10.0  # see wall_dead_after
LINGER_S = 0.2  # after the final summaries, before the session closes (let puts drain)
CLOSE_TIMEOUT_S = 10.0  # the most a robot process waits for its Zenoh session to close
GRACE_S = 0.5  # wall seconds, at least, before a lease-expired robot is judged (TokenWatch)


@dataclass
class ProcessConfig:
    """What every swarm process needs besides its role: the `gcbha agent/planner` flags."""

    router: tuple[str, ...]
    instance: str
    options: SwarmOptions = field(default_factory=SwarmOptions)
    mode: str = "peer"
    lease_s: float = 1.0
    listen: tuple[str, ...] | None = None  # Zenoh endpoints (default: loopback only)
    link: Mapping[str, Any] | None = None  # a scenario's [link] table
    liveliness: bool = True  # a withdrawn token counts as silence (noticed at once)
    summary_every: float = 2.0  # time units between periodic summaries
    stop_on_eof: bool = False
    plan_timeout_s: float = 3.0  # wall seconds a robot waits for the planner


@dataclass(frozen=True)
class RobotSpec:
    """One robot of a process: its id, incarnation, and where it stands (None: its start)."""

    id: int
    inc: int = 0
    pos: tuple[int, int] | None = None


def wall_dead_after(options: SwarmOptions, liveliness: bool, floor_s: float) -> SwarmOptions:
    """`options` with `dead_after` raised to at least `floor_s` wall seconds when liveliness
    tokens watch the members. A killed or hung process loses its token (at once, or after
    the Zenoh lease), so silence only has to catch what tokens cannot see (a live process
    whose messages do not arrive); on a busy machine a process can stall for longer than a
    few time units while it builds its bundle, and declaring it dead then only churns the
    auction. Without tokens, silence is the only detector and `dead_after` is kept."""
    if not liveliness or options.dead_after * options.time_unit >= floor_s:
        return options
    return replace(options, dead_after=floor_s / options.time_unit)


def estimator_for(instance: Instance, options: SwarmOptions) -> Estimator:
    """The estimator `run_swarm` uses, so both launchers score alike."""
    name = (options.estimator or DEFAULT_ESTIMATOR.get(options.algorithm, "eq8")
            if instance.layout is not None else "exact")
    return make_estimator(name, instance.grid, instance.layout)


def swarm_clock_faults(link: Mapping[str, Any] | None, time_unit: float) -> FaultModel:
    """A scenario's link faults with their times (delays, partitions) in wall seconds."""
    model = FaultModel.from_dict(dict(link) if link else None)

    def scale(d: Delay) -> Delay:
        return replace(d, a=d.a * time_unit, b=d.b if d.dist == "lognormal" else d.b * time_unit)

    return replace(model, delay=scale(model.delay), reorder_delay=scale(model.reorder_delay),
                   partitions=tuple(replace(p, start=p.start * time_unit, end=p.end * time_unit)
                                    for p in model.partitions))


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


async def _open_session(cfg: ProcessConfig):
    import zenoh

    from gcbha.transport.zenoh import zenoh_config

    zcfg = zenoh_config(cfg.mode, connect=list(cfg.router), lease_s=cfg.lease_s,
                        listen=list(cfg.listen) if cfg.listen else None)
    return await asyncio.to_thread(zenoh.open, zcfg)


async def _close_session(session, timeout: float = CLOSE_TIMEOUT_S) -> None:
    async with asyncio.timeout(timeout):
        await asyncio.to_thread(session.close)


@dataclass
class _Robot:
    spec: RobotSpec
    transport: Any
    sender: Sender
    actor: RobotActor | None = None
    task: asyncio.Task | None = None
    sent: tuple = ()


def summary_body(robot: _Robot, final: bool, drops: Mapping[str, int]) -> dict[str, Any]:
    """A robot's `summary`: what its actor executed so far (see `Executed`)."""
    actor = robot.actor
    ex = actor.executed
    counters = sorted(robot.transport.stats.as_dict().items())
    counters += sorted((f"dropped:{k}", int(v)) for k, v in drops.items())
    return {
        "agent": robot.spec.id, "final": final, "pos": list(actor.pos),
        "moves": [list(m) for m in ex.moves], "leg": [list(m) for m in actor.leg],
        "tick": ex.tick,
        "events": [[e["task"], e["kind"], e["t"]] for e in ex.events],
        "committed": [[p.task.id, p.kind, p.pos[0], p.pos[1], p.eta] for p in ex.committed],
        "plan_failures": ex.plan_failures,
        "views": sorted(actor.member.views(actor.now()).items()),
        "counters": counters,
    }


async def run_robots(cfg: ProcessConfig, specs: list[RobotSpec],
                     ready: Callable[[], None] | None = None) -> dict[str, Any]:
    """Run the robots `specs` in this process until stopped; return the process counters.

    One Zenoh session serves them all (one `ZenohTransport` per robot, so faults, own-message
    filtering and membership stay per robot)."""
    from gcbha.transport.zenoh import SharedSubscriptions, ZenohTransport

    opts = cfg.options
    instance = load_instance(cfg.instance)
    roster = instance.agents
    est = estimator_for(instance, opts)
    config = opts.swarm_config(instance)
    homes = parking(instance)
    exact = Exact(instance.grid)  # the actor's travel-time lower bound, as in run_swarm
    link = swarm_clock_faults(cfg.link, opts.time_unit)
    decoder = Decoder(opts.swarm, key=opts.swarm_key)
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals = StopSignals(stop, cfg.stop_on_eof)
    epoch: asyncio.Future[float] = loop.create_future()
    robots: list[_Robot] = []
    summaries: asyncio.Task | None = None
    watch: TokenWatch | None = None
    hello: asyncio.Future | None = None
    session = await _open_session(cfg)
    shared = SharedSubscriptions(session, loop, "robots")  # one subscriber per topic here
    try:
        for spec in specs:
            rng = np.random.default_rng([opts.seed, spec.id, spec.inc])
            t = ZenohTransport(session, str(spec.id), opts.swarm, faults=link, rng=rng,
                               decoder=decoder, owns_session=False, shared=shared)
            robots.append(_Robot(spec, t, Sender(opts.swarm, spec.id, spec.inc, opts.swarm_key)))
        control = robots[0].transport

        def on_control(_topic: str, msg: Message) -> None:
            if msg.src != "observer":
                return
            if msg.type == "start" and not epoch.done():
                epoch.set_result(msg.body["epoch"])
            elif msg.type == "stop":
                stop.set()

        control.subscribe_messages("start", on_control)
        control.subscribe_messages("stop", on_control)
        if cfg.liveliness:
            watch = TokenWatch(robots, cfg.lease_s)
            control.watch_members(watch.on_member)
        for r in robots:
            r.transport.declare_member(member_token(r.spec.id, r.spec.inc))
        if ready is not None:
            ready()
        waiter = asyncio.ensure_future(stop.wait())
        hello = asyncio.ensure_future(_hello(robots, instance))
        await asyncio.wait([epoch, waiter], return_when=asyncio.FIRST_COMPLETED)
        waiter.cancel()
        hello.cancel()
        await asyncio.gather(waiter, hello, return_exceptions=True)
        if epoch.done():
            t0 = loop.time() - (time.time() - epoch.result())
            now = max(0.0, (loop.time() - t0) / opts.time_unit)
            groupings: dict = {}  # one Alg. 3 per announcement batch for the whole process
            for r in robots:
                r.transport.epoch = epoch.result()
                agent = instance.agent(r.spec.id)
                if r.spec.pos is not None:
                    agent = replace(agent, pos=r.spec.pos)
                member = SwarmMember(agent, roster, est, config, inc=r.spec.inc,
                                     started=now if r.spec.inc else 0.0, home=homes[agent.id],
                                     groupings=groupings)
                r.actor = RobotActor(member, r.transport, r.sender, decoder, opts.time_unit,
                                     plan_timeout=max(5.0, cfg.plan_timeout_s / opts.time_unit),
                                     travel=exact)
                r.task = asyncio.create_task(r.actor.run(t0), name=f"robot-{agent.id}")
            summaries = asyncio.create_task(_summaries(robots, decoder, cfg, stop))
            await stop.wait()
    finally:
        signals.remove()
        if watch is not None:
            watch.close()
        tasks = [t for t in [hello, summaries, *(r.task for r in robots)] if t is not None]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for n, r in enumerate(robots):
            if r.actor is not None and not r.transport.closed:
                try:
                    await _publish_summary(r, True, decoder.dropped if n == 0 else {})
                except Exception as exc:  # the session may be gone already
                    log.warning("robot %s: final summary not sent: %r", r.spec.id, exc)
        if robots:
            await asyncio.sleep(LINGER_S)
        for r in robots:
            await r.transport.close()
        shared.close()
        await _close_session(session)
    return {"robots": [r.spec.id for r in robots], "dropped": dict(decoder.dropped),
            **{f"robot {r.spec.id}": r.transport.stats.as_dict() for r in robots}}


class TokenWatch:
    """Turns the withdrawal of a robot's liveliness token into a fast death declaration, but
    only when it is that robot, not this one, that is cut off.

    A token is withdrawn when its process dies (SIGKILL: at once, with its connections) or
    when the link to it stays silent for a Zenoh lease (a cut link, a hung process), which
    is also what an isolated robot sees of every peer (its router restarted before it had
    meshed with them). So each robot of this process judges the lost one from what it hears
    after the loss: the lost robot heard again, directly or second-hand (a peer's stamp for
    it newer than the loss): alive, nothing happens; at least half of the other live members
    heard meanwhile but not the lost one: dead, declared at once (its tasks are re-auctioned);
    neither: this robot may be the one cut off, and only `dead_after` of silence counts, as
    without tokens (DESIGN.md: prefer consistency).

    When: a token that went while its robot had been heard within the last lease went with
    its connection (the process died), and the verdict is given as soon as the evidence is
    in (checked every rebroadcast period); one that went after a lease of silence may be a
    partition that heals, and the verdict waits a grace (the slowest heartbeat interval and
    two rebroadcast periods, at least `GRACE_S`), the evidence must still hold then."""

    def __init__(self, robots: list[_Robot], lease_s: float = 1.0) -> None:
        self.robots = robots
        self.lease_s = lease_s
        self.loop = asyncio.get_running_loop()
        self.timers: set[asyncio.TimerHandle] = set()

    def on_member(self, name: str, alive: bool) -> None:
        who = parse_token(name)
        if who is None:
            return
        rid, inc = who
        if alive:
            self._rejoined(rid)
            return
        for r in self.robots:
            if r.actor is None or r.spec.id == rid:
                continue
            member, tu = r.actor.member, r.actor.time_unit
            peer = member.peers.get(rid)
            if peer is None or peer.inc != inc:
                continue
            now = r.actor.now()
            closed = (now - peer.heard) * tu < self.lease_s
            cfg = member.config
            # long enough to hear the slowest heartbeat (a settled robot's: a third of
            # dead-after, agents/actor.py) and two ordinary ones
            beat = max(cfg.rebroadcast, cfg.dead_after / 3)
            grace = max((beat + 2 * cfg.rebroadcast) * tu, GRACE_S)
            period = max(cfg.rebroadcast * tu, 0.02)
            self._later(period if closed else grace, self._check, r, rid, inc, now,
                        closed, self.loop.time() + grace, period)

    def _rejoined(self, rid: int) -> None:
        """A robot's token appeared while the swarm runs (a restart, or a link that healed):
        send it this process's states at the next step rather than at the next heartbeat,
        which a settled robot sends only every third of dead-after (seconds, over Zenoh),
        so that it catches up at once instead of holding everyone's commitments back."""
        for r in self.robots:
            if r.actor is not None and r.spec.id != rid:
                r.actor.member.dirty = True

    def _later(self, delay: float, fn: Callable[..., None], *args: Any) -> None:
        timer: asyncio.TimerHandle

        def run() -> None:
            self.timers.discard(timer)
            fn(*args)

        timer = self.loop.call_later(delay, run)
        self.timers.add(timer)

    def _check(self, r: _Robot, rid: int, inc: int, lost_at: float, closed: bool,
               deadline: float, period: float) -> None:
        member = r.actor.member
        verdict = token_verdict(member, rid, inc, lost_at)
        last = self.loop.time() >= deadline - 1e-3
        if verdict == "dead" and (closed or last):
            member.declare_dead(rid, inc, r.actor.now())
        elif verdict == "unknown" and not last:
            self._later(min(period, max(0.0, deadline - self.loop.time())), self._check,
                        r, rid, inc, lost_at, closed, deadline, period)

    def close(self) -> None:
        for timer in self.timers:
            timer.cancel()
        self.timers.clear()


def token_verdict(member: SwarmMember, rid: int, inc: int, lost_at: float) -> str:
    """What `member` can tell of robot `rid` (incarnation `inc`), whose token went at
    `lost_at`: "moot" (another incarnation by now, or already declared dead), "alive" (heard
    since, directly or second-hand), "dead" (at least half of the other live members heard
    since, and not it), or "unknown" (too few heard: this robot may be the one cut off)."""
    peer = member.peers.get(rid)
    if peer is None or peer.inc != inc or rid in member.dead:
        return "moot"
    if peer.heard > lost_at or member.heard_of(rid) > lost_at:
        return "alive"
    others = [m for m in member.alive(lost_at) if m != rid]
    heard = sum(1 for m in others if m in member.peers and member.peers[m].heard > lost_at)
    if not others or 2 * heard < len(others):
        return "unknown"
    return "dead"


async def _hello(robots: list[_Robot], instance: Instance) -> None:
    """Until time zero, an empty summary per robot every half second: the launcher counts a
    robot as joined by its token or by this (in a large peer mesh a token can be missed)."""
    while True:
        for r in robots:
            pos = r.spec.pos or instance.agent(r.spec.id).pos
            body = {"agent": r.spec.id, "final": False, "pos": list(pos), "moves": [],
                    "tick": 1.0, "events": [], "committed": [], "plan_failures": 0,
                    "views": [], "counters": []}
            try:
                await r.transport.publish("summary", r.sender.encode("summary", body, 0.0))
            except Exception as exc:  # noqa: BLE001 - only a hint; the token may do
                log.debug("robot %s: hello not sent: %r", r.spec.id, exc)
        await asyncio.sleep(0.5)


async def _publish_summary(r: _Robot, final: bool, drops: Mapping[str, int]) -> None:
    now = r.actor.now()
    await r.transport.publish("summary", r.sender.encode("summary",
                                                         summary_body(r, final, drops), now))


async def _summaries(robots: list[_Robot], decoder: Decoder, cfg: ProcessConfig,
                     stop: asyncio.Event) -> None:
    """Every `summary_every` time units, the summary of each robot whose record changed."""
    period = cfg.summary_every * cfg.options.time_unit
    while not stop.is_set():
        await asyncio.sleep(period)
        for n, r in enumerate(robots):
            ex = r.actor.executed
            sig = (len(ex.moves), len(ex.events), len(ex.committed), ex.plan_failures,
                   len(r.actor.leg), r.actor.leg[:1],
                   sum(decoder.dropped.values()) if n == 0 else 0)
            if sig != r.sent:
                r.sent = sig
                try:
                    await _publish_summary(r, False, decoder.dropped if n == 0 else {})
                except Exception as exc:
                    log.debug("robot %s: summary not sent: %r", r.spec.id, exc)


async def run_planner(cfg: ProcessConfig, ready: Callable[[], None] | None = None
                      ) -> dict[str, Any]:
    """Serve `plan` with the in-process swarm's `LegPlanner` until stopped."""
    from gcbha.planner.service import LegPlanner, PlannerService
    from gcbha.transport.zenoh import SharedSubscriptions, ZenohTransport

    opts = cfg.options
    instance = load_instance(cfg.instance)
    stop = asyncio.Event()
    signals = StopSignals(stop, cfg.stop_on_eof)
    session = await _open_session(cfg)
    transport = service = None
    try:
        decoder = Decoder(opts.swarm, key=opts.swarm_key)
        transport = ZenohTransport(session, PLANNER, opts.swarm, decoder=decoder,
                                   owns_session=False)
        planner = LegPlanner(instance.grid, instance.agents)
        epoch: list[float] = []  # the swarm's time zero (wall clock), once it has started

        def clock() -> float | None:
            return (time.time() - epoch[0]) / opts.time_unit if epoch else None

        service = PlannerService(planner, transport, Sender(opts.swarm, PLANNER, 0,
                                                            opts.swarm_key), decoder,
                                 clock=clock, notice_every_s=opts.time_unit)

        def on_control(_topic: str, msg: Message) -> None:
            if msg.src != "observer":
                return
            if msg.type == "start" and not epoch:
                epoch.append(msg.body["epoch"])
            elif msg.type == "stop":
                stop.set()

        transport.subscribe_messages("start", on_control)
        transport.subscribe_messages("stop", on_control)
        transport.declare_member(PLANNER)
        if ready is not None:
            ready()
        await stop.wait()
        return {"calls": planner.calls, "failures": planner.failures, "halts": service.halts,
                "notices": service.notices, **transport.stats.as_dict()}
    finally:
        signals.remove()
        if service is not None:
            await service.close()
        if transport is not None:
            await transport.close()
        await _close_session(session)


# --- command line (`gcbha agent`, `gcbha planner`; agents/zenoh_cli.py registers them) ----
def add_process_arguments(p: argparse.ArgumentParser) -> None:
    """The flags every swarm process takes; the launcher passes the same (`process_argv`)."""
    d = SwarmOptions()
    p.add_argument("--router", action="append", required=True, metavar="tcp/HOST:PORT",
                   help="a Zenoh router (repeatable)")
    p.add_argument("--instance", required=True, help="the gcbha.instance/1 file of the swarm")
    p.add_argument("--swarm", default=d.swarm, help="swarm name (key prefix gcbha/<swarm>)")
    p.add_argument("--mode", default="peer", choices=("peer", "client"),
                   help="peer: mesh with the other processes; client: everything through "
                        "the router (behind NAT)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="where this process listens for peers (default tcp/127.0.0.1:0); "
                        "across machines e.g. tcp/0.0.0.0:0")
    p.add_argument("--lease", type=float, default=1.0, help="Zenoh link lease, s")
    p.add_argument("--time-unit", type=float, default=0.05, metavar="S",
                   help="wall seconds per time unit (the same in every process)")
    p.add_argument("--swarm-key", default=None, help="sign messages (or GCBHA_SWARM_KEY)")
    p.add_argument("--scenario", default=None,
                   help="fault scenario (TOML file or built-in name): its [link] faults")
    p.add_argument("--faults", default=None, metavar="JSON",
                   help="a link-fault table as a JSON file (what the launcher passes)")
    p.add_argument("--seed", type=int, default=d.seed,
                   help="the swarm's seed (the same in every process)")
    p.add_argument("--algorithm", default=d.algorithm, choices=("gcbha", "cbga", "cbba"),
                   help="the robots' auction (the same in every process)")
    p.add_argument("--group", type=float, default=None, metavar="R",
                   help="request_group of Alg. 3 (default: the instance's)")
    p.add_argument("--group-bid", default=d.group_bid, choices=("virtual", "route"),
                   help="score a group as its virtual task (paper) or as its members' route")
    p.add_argument("--estimator", default=None, choices=("euclid", "manhattan", "eq8", "exact"),
                   help="distance estimator (default: the algorithm's own)")
    p.add_argument("--quiet-period", type=float, default=d.quiet, metavar="T",
                   help="time units a robot's view must stay unchanged before it commits")
    p.add_argument("--rebroadcast", type=float, default=d.rebroadcast, metavar="T",
                   help="time units between heartbeats (a robot's state re-sent)")
    p.add_argument("--dead-after", type=float, default=d.dead_after, metavar="T",
                   help="time units of silence before a robot is declared dead")
    p.add_argument("--dead-after-s", type=float, default=DEAD_AFTER_S, metavar="S",
                   help="with liveliness, silence declares a member dead only after at least "
                        "this many wall seconds")
    p.add_argument("--relay", default=d.relay, choices=RELAY_MODES,
                   help="re-send news adopted from another robot at once (auto: once states "
                        "are seen missing)")
    p.add_argument("--summary-every", type=float, default=2.0, metavar="T",
                   help="time units between the summaries a process publishes for the report")
    p.add_argument("--no-liveliness", action="store_true",
                   help="notice dead peers by silence only (dead-after), not by Zenoh tokens")
    p.add_argument("--stop-on-eof", action="store_true",
                   help="stop at the end of stdin (the launcher's pipe)")


def config_from_args(args: argparse.Namespace) -> ProcessConfig:
    import json
    import os

    from .scenario import load_scenario

    options = SwarmOptions(swarm=args.swarm, algorithm=args.algorithm,
                           request_group=args.group, group_bid=args.group_bid,
                           estimator=args.estimator, seed=args.seed, quiet=args.quiet_period,
                           rebroadcast=args.rebroadcast, dead_after=args.dead_after,
                           time_unit=args.time_unit, relay=args.relay,
                           swarm_key=args.swarm_key or os.environ.get("GCBHA_SWARM_KEY"))
    options = wall_dead_after(options, not args.no_liveliness, args.dead_after_s)
    link = None
    if args.faults:
        link = json.loads(Path(args.faults).read_text())
    elif args.scenario:
        ids = sorted(a.id for a in load_instance(args.instance).agents)
        link = load_scenario(args.scenario, ids, np.random.default_rng(args.seed)).link
    return ProcessConfig(tuple(args.router), args.instance, options, args.mode, args.lease,
                         tuple(args.listen) if args.listen else None, link,
                         not args.no_liveliness, args.summary_every, args.stop_on_eof)


def process_argv(cfg: ProcessConfig, faults_path: str | None = None) -> list[str]:
    """The flags that make a process of `cfg` (the inverse of `config_from_args`); the
    swarm key is left out (pass it as GCBHA_SWARM_KEY)."""
    o = cfg.options
    argv = [f"--router={r}" for r in cfg.router]
    argv += ["--instance", cfg.instance, "--swarm", o.swarm, "--mode", cfg.mode,
             "--lease", repr(cfg.lease_s), "--time-unit", repr(o.time_unit),
             "--seed", str(o.seed), "--algorithm", o.algorithm, "--group-bid", o.group_bid,
             "--quiet-period", repr(o.quiet), "--rebroadcast", repr(o.rebroadcast),
             "--dead-after", repr(o.dead_after), "--dead-after-s", "0", "--relay", o.relay,
             "--summary-every", repr(cfg.summary_every)]
    if o.request_group is not None:
        argv += ["--group", repr(o.request_group)]
    if o.estimator:
        argv += ["--estimator", o.estimator]
    if faults_path:
        argv += ["--faults", faults_path]
    argv += [f"--listen={e}" for e in cfg.listen or ()]
    if not cfg.liveliness:
        argv.append("--no-liveliness")
    if cfg.stop_on_eof:
        argv.append("--stop-on-eof")
    return argv


def _diagnostics() -> None:
    """SIGUSR1 dumps every thread's stack to stderr (the process log): how to see where a
    process that does not stop is stuck, without a debugger."""
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)


def _run_main(coro_fn: Callable[[], Any], name: str) -> None:
    """`asyncio.run` the process; with `GCBHA_PROFILE=DIR` in the environment, under
    cProfile (the loop's thread only), the stats written to `DIR/<name>-<pid>.prof`."""
    import os

    out = os.environ.get("GCBHA_PROFILE")
    if not out:
        asyncio.run(coro_fn())
        return
    import cProfile

    prof = cProfile.Profile()
    try:
        prof.runcall(lambda: asyncio.run(coro_fn()))
    finally:
        Path(out).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(Path(out) / f"{name}-{os.getpid()}.prof"))


def _ready(what: str) -> Callable[[], None]:
    def say() -> None:
        sys.stdout.write(f"READY {what}\n")
        sys.stdout.flush()
    return say


def agent_main(args: argparse.Namespace) -> int:
    """`gcbha agent`: run robots `--id`/`--ids` of the swarm until stopped."""
    ids = [int(i) for part in (args.ids or []) for i in part.split(",") if i.strip()]
    ids += list(args.id or [])
    if not ids:
        print("gcbha agent: give --id I or --ids I,J,...", file=sys.stderr)
        return 2
    positions: dict[int, tuple[int, int]] = {}
    for spec in args.pos or []:
        try:
            rid, xy = spec.split(":")
            x, y = xy.split(",")
            positions[int(rid)] = (int(x), int(y))
        except ValueError:
            print(f"gcbha agent: --pos {spec!r}: expected ID:X,Y", file=sys.stderr)
            return 2
    cfg = config_from_args(args)
    known = {a.id for a in load_instance(cfg.instance).agents}
    bad = [i for i in ids if i not in known]
    if bad:
        print(f"gcbha agent: {cfg.instance}: no robot {bad[0]}", file=sys.stderr)
        return 2
    specs = [RobotSpec(i, args.inc, positions.get(i)) for i in dict.fromkeys(ids)]
    logging.basicConfig(level=logging.WARNING, format=f"robots {ids}: %(message)s")
    _diagnostics()
    _run_main(lambda: run_robots(cfg, specs, _ready("robots " + ",".join(map(str, ids)))),
              "robots-" + "-".join(map(str, ids)))
    return 0


def planner_main(args: argparse.Namespace) -> int:
    """`gcbha planner`: serve the swarm's `plan` requests until stopped."""
    cfg = config_from_args(args)
    logging.basicConfig(level=logging.WARNING, format="planner: %(message)s")
    _diagnostics()
    _run_main(lambda: run_planner(cfg, _ready("planner")), "planner")
    return 0
