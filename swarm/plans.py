"""A robot's side of the planner protocol: `plan_request`, its reply and the `plan_ack`.

A path is what the planner service reserved for the robot, so the rules here keep the two
in step: a request that got no reply is sent again at once (the service may have reserved a
path the robot never received; the new request, from where the robot still stands, makes it
reserve the robot there instead), and a reply is acknowledged only when the robot takes the
path up (until then the service holds the cell the robot asked from, and for a path asked
from a point ahead the rest of the path the robot walks).
"""
from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass

from gcbha.agents.protocol import PLANNER
from gcbha.agents.trip import EPS, Cell, Move
from gcbha.scenarios.model import Agent
from gcbha.transport.base import NoResponder, RequestTimeout, Transport, TransportError
from gcbha.transport.freshness import Freshness
from gcbha.transport.messages import Decoder, Sender

from gcbha.agents.executed import Executed

log = logging.getLogger(__name__)

MAX_BACKOFF = 4.0  # time units between plan requests that found no path
PLAN_WAIT_FLOOR_S = 2.0  # loop seconds: below this a busy planner's reply is often late
PLAN_WAIT_FACTOR = 4.0  # times the slowest reply seen


@dataclass
class PlanClient:
    agent: Agent
    transport: Transport
    sender: Sender
    decoder: Decoder
    fresh: Freshness
    clock: Callable[[], float]  # the swarm's time, in time units
    executed: Executed  # where failures and timeouts are counted
    time_unit: float = 1.0  # loop seconds per time unit
    timeout: float = 5.0  # time units to wait for a reply, at least
    backoff: float = 1.0  # time units before asking again after "no path" (then doubled)
    slowest_reply: float = 0.0  # loop seconds of the slowest reply so far
    on_reply: Callable[[float], None] | None = None  # told the loop seconds of each reply

    def wait(self) -> float:
        """Loop seconds to wait for a reply: the configured timeout, but never less than a
        floor nor than a few times the slowest reply seen so far (a loaded planner answers
        slowly; giving up on a reply that is merely late costs a re-plan)."""
        return max(self.timeout * self.time_unit, PLAN_WAIT_FLOOR_S,
                   PLAN_WAIT_FACTOR * self.slowest_reply)

    async def ack(self, t0: float, moves: list[Move], tick: float) -> None:
        """The robot takes up the path it asked for at `t0`: the service may free what held
        it where it asked from, and the rest of the path it walked; the observer learns the
        path before the robot's next summary (should it die first, it died on this one)."""
        body = {"agent": self.agent.id, "t0": t0, "moves": [list(m) for m in moves],
                "tick": tick}
        try:
            await self.transport.publish("plan_ack", self.sender.encode("plan_ack", body,
                                                                        self.clock()))
        except TransportError as exc:
            log.debug("robot %s: plan_ack not sent: %s", self.agent.id, exc)

    async def request(self, start: Cell, cells: list[Cell], hold: float, deadline: float,
                      at: float | None = None, on_send: Callable[[float], None] | None = None,
                      slack: float = 0.0) -> tuple[list[Move], float] | None:
        """A path from `start` through `cells`, first staying at `start` until `hold`.
        Without `at` the robot stands at `start` now: it backs off while the service finds
        no path (e.g. another robot holds a cell) and gives up once `deadline` has passed;
        `on_send(t)` is told each time a request goes out. With `at` the path starts at `start`
        at that time, on the path the robot walks: one try, waited for until then (None when
        it fails or comes later: the robot drives on and asks again further on), and not
        acknowledged here: the robot does (`ack`) when it takes the path up. A reply up to
        `slack` time units after `at` still counts (the robot's loop runs a little late)."""
        me = self.agent
        backoff = self.backoff
        loop = asyncio.get_running_loop()
        while True:
            now = self.clock()
            t0 = now if at is None else at
            body = {"agent": me.id, "size": me.size, "speed": me.speed, "start": list(start),
                    "t0": t0, "targets": [list(c) for c in cells], "hold_until": hold}
            payload = self.sender.encode("plan_request", body, now)
            if on_send is not None:
                on_send(now)
            sent = loop.time()
            wait = self.wait() if at is None else min(self.wait(),
                                                      (at + slack - now) * self.time_unit)
            try:
                if wait <= 0:
                    return None
                raw = await self.transport.request("plan", payload, timeout=wait)
                took = loop.time() - sent
                self.slowest_reply = max(self.slowest_reply, took)
                if self.on_reply is not None:
                    self.on_reply(took)
                reply = self.decoder.decode(raw)
            except TransportError as exc:
                log.info("robot %s: planner did not answer (%s)", me.id, exc)
                if isinstance(exc, RequestTimeout) and not isinstance(exc, NoResponder):
                    self.executed.plan_timeouts += 1
                    if at is not None or self.clock() > deadline:
                        return None
                    continue  # it waited for the reply: ask again at once
                reply = None
            if reply is not None and not (reply.type == "plan_reply" and reply.src == PLANNER
                                          and reply.body.agent == me.id
                                          and self.fresh.accept(reply)):
                reply = None  # not the planner's answer to this robot
            if at is not None and self.clock() > at + slack + EPS:
                return None  # too late to take up: the service holds the cell asked from
            if reply is not None and reply.body.ok:
                moves, tick = [tuple(mv) for mv in reply.body.moves], float(reply.body.tick)
                if at is None:
                    await self.ack(t0, moves, tick)
                return moves, tick
            self.executed.plan_failures += 1
            if at is not None or self.clock() + backoff > deadline:
                return None
            await asyncio.sleep(backoff * self.time_unit)
            backoff = min(2 * backoff, MAX_BACKOFF)
