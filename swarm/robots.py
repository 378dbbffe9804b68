"""A robot process of the Zenoh swarm.

It drives the very `SwarmMember` + `RobotActor` of the in-process swarm, only with a
`ZenohTransport` and the wall clock (`time_unit` seconds per time unit). Nothing here
allocates differently: it opens Zenoh, waits for the swarm's time zero, runs the actors,
reports what they executed, and shuts down in order.

Protocol between the processes and the launcher (`swarm/zenoh_fleet.py`), all on
`gcbha/<swarm>/...` and signed like every other message (the swarm key is always on):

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
in-process, where one time unit is one virtual second). A radio that reaches only so far is
applied by each receiver to where the sender stood, as its publication's attachment says,
and where the receiver stands (transport/zenoh.py).

Shutdown order (see transport/zenoh.py): cancel the actors, publish final summaries,
undeclare (transport close), then close the session; never in `atexit`/`__del__`.
"""
from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from gcbha.scenarios.formats import load_instance
from gcbha.scenarios.model import Instance
from gcbha.transport.base import member_token, parse_token
from gcbha.transport.messages import Decoder, Sender

from .actor import RobotActor
from .assembly import FleetParts
from .lag import LoopLag, sample
from .process import (Control, ProcessConfig, RobotSpec, StopSignals, close_session,
                      open_session)
from .scenario import link_faults
from .protocol import make_decoder
from .summary import summary_body

log = logging.getLogger(__name__)

LINGER_S = 0.2  # after the final summaries, before the session closes (let puts drain)
GRACE_S = 0.5  # wall seconds, at least, before a lease-expired robot is judged (TokenWatch)


@dataclass
class _Robot:
    spec: RobotSpec
    transport: Any
    sender: Sender
    actor: RobotActor | None = None
    task: asyncio.Task | None = None
    sent: tuple = ()


async def run_robots(cfg: ProcessConfig, specs: list[RobotSpec],
                     ready: Callable[[], None] | None = None) -> dict[str, Any]:
    """Run the robots `specs` in this process until stopped; return the process counters.

    One Zenoh session serves them all (one `ZenohTransport` per robot, so faults, own-message
    filtering and membership stay per robot)."""
    from gcbha.transport.zenoh import SharedSubscriptions, ZenohTransport

    opts = cfg.options
    instance = load_instance(cfg.instance)
    link = link_faults(cfg.link, opts.time_unit)
    decoder = make_decoder(opts.swarm, opts.swarm_key, opts.run)
    parts = FleetParts.of(instance, opts, decoder, link)  # shared by this process's robots
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    signals = StopSignals(stop, cfg.stop_on_eof)
    robots: list[_Robot] = []
    died: list[str] = []  # robots whose actor died of an exception
    summaries: asyncio.Task | None = None
    lag = LoopLag.of_swarm(opts.time_unit, instance.max_speed)
    sampler: asyncio.Task | None = None
    watch: TokenWatch | None = None
    hello: asyncio.Future | None = None
    session = await open_session(cfg)
    shared = SharedSubscriptions(session, loop, "robots")  # one subscriber per topic here
    try:
        for spec in specs:
            rng = np.random.default_rng([opts.seed, spec.id, spec.inc])
            t = ZenohTransport(session, str(spec.id), opts.swarm, faults=link, rng=rng,
                               decoder=decoder, owns_session=False, shared=shared,
                               sight=parts.sight)
            robots.append(_Robot(spec, t, parts.sender(spec.id, spec.inc)))
        control = robots[0].transport
        heard = Control(decoder, [r.sender for r in robots], opts.time_unit, stop)
        epoch = heard.epoch
        control.subscribe_messages("start", heard.on_message)
        control.subscribe_messages("stop", heard.on_message)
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
            for r in robots:
                r.transport.epoch = epoch.result()
                agent = instance.agent(r.spec.id)
                if r.spec.pos is not None:
                    agent = replace(agent, pos=r.spec.pos)
                r.actor = parts.robot(agent, r.spec.inc, now if r.spec.inc else 0.0,
                                      r.transport, r.sender,
                                      plan_timeout=max(5.0, cfg.plan_timeout_s / opts.time_unit))
                r.task = asyncio.create_task(r.actor.run(t0), name=f"robot-{agent.id}")
                r.task.add_done_callback(lambda t, rid=agent.id: _ended(rid, t, died, stop))
            summaries = asyncio.create_task(_summaries(robots, decoder, cfg, stop, lag))
            sampler = asyncio.create_task(sample(lag))
            await stop.wait()
    finally:
        signals.remove()
        if watch is not None:
            watch.close()
        tasks = [t for t in [hello, summaries, sampler, *(r.task for r in robots)]
                 if t is not None]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        for n, r in enumerate(robots):
            if r.actor is not None and not r.transport.closed:
                try:
                    await _publish_summary(r, True, *_process_wide(n, decoder, lag))
                except Exception as exc:  # the session may be gone already
                    log.warning("robot %s: final summary not sent: %r", r.spec.id, exc)
        if robots:
            await asyncio.sleep(LINGER_S)
        for r in robots:
            await r.transport.close()
        shared.close()
        await close_session(session)
    return {"robots": [r.spec.id for r in robots], "dropped": dict(decoder.dropped),
            "died": died,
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
    without tokens (`SwarmMember.token_verdict`).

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
            peer = member.peer(rid)
            if peer is None or peer.inc != inc:
                continue
            now = r.actor.now()
            closed = (now - peer.heard) * tu < self.lease_s
            cfg = member.config
            # long enough to hear the slowest heartbeat (a settled robot's: a third of
            # dead-after, swarm/actor.py) and two ordinary ones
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
                r.actor.member.speak_soon()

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
        verdict = member.token_verdict(rid, inc, lost_at)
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


async def _hello(robots: list[_Robot], instance: Instance) -> None:
    """Until time zero, an empty summary per robot every half second: the launcher counts a
    robot as joined by its token or by this (in a large peer mesh a token can be missed)."""
    while True:
        for r in robots:
            body = summary_body(r.spec.id, r.spec.pos or instance.agent(r.spec.id).pos)
            try:
                await r.transport.publish("summary", r.sender.encode("summary", body, 0.0))
            except Exception as exc:  # noqa: BLE001 - only a hint; the token may do
                log.debug("robot %s: hello not sent: %r", r.spec.id, exc)
        await asyncio.sleep(0.5)


def _ended(rid: int, task: asyncio.Task, died: list[str], stop: asyncio.Event) -> None:
    """A robot's actor died of an exception: said at once (the process log, which the
    launcher shows), and the process stops and exits non-zero: no robot dies in silence."""
    if task.cancelled() or task.exception() is None:
        return
    exc = task.exception()
    died.append(f"robot {rid} died: {type(exc).__name__}: {exc}")
    log.error("%s", died[-1], exc_info=exc)
    stop.set()


def _process_wide(n: int, decoder: Decoder, lag: LoopLag) -> tuple[Mapping[str, int], list]:
    """What the process's first robot reports for the whole process: messages dropped, and
    how late the loop woke."""
    return (decoder.dropped, lag.as_list()) if n == 0 else ({}, [])


async def _publish_summary(r: _Robot, final: bool, drops: Mapping[str, int],
                           lag: list) -> None:
    counters = sorted(r.transport.stats.as_dict().items())
    counters += sorted((f"dropped:{k}", int(v))
                       for k, v in (Counter(drops) + r.actor.fresh.dropped).items())
    body = summary_body(r.spec.id, r.actor.pos, final, r.actor, counters, lag)
    await r.transport.publish("summary", r.sender.encode("summary", body, r.actor.now()))


async def _summaries(robots: list[_Robot], decoder: Decoder, cfg: ProcessConfig,
                     stop: asyncio.Event, lag: LoopLag) -> None:
    """Every `summary_every` time units, the summary of each robot whose record changed."""
    period = cfg.summary_every * cfg.options.time_unit
    while not stop.is_set():
        await asyncio.sleep(period)
        for n, r in enumerate(robots):
            ex = r.actor.executed
            # (the views too: should the final summary be lost, the record still shows what
            # the robot last believed, not what it believed before it heard the orders)
            sig = (len(ex.moves), len(ex.events), len(ex.committed), ex.plan_failures,
                   len(r.actor.leg), r.actor.leg[:1],
                   (sum(decoder.dropped.values()), lag.late) if n == 0 else 0,
                   hash(tuple(sorted(r.actor.member.views(r.actor.now()).items()))))
            if sig != r.sent:
                r.sent = sig
                try:
                    await _publish_summary(r, False, *_process_wide(n, decoder, lag))
                except Exception as exc:
                    log.debug("robot %s: summary not sent: %r", r.spec.id, exc)
