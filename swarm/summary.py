"""The processes' messages: `start`, `stop`, and a robot's `summary` both ways (what a robot
process sends of what its actor executed, and how the launcher rebuilds the actor's
`Executed` record from it, the report's input), registered in `BODIES` (swarm/protocol.py
joins them with the robots' into the swarm's `PROTOCOL`); and the `Collector`, the
launcher's view of the processes (their summaries and liveliness tokens)."""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, NamedTuple

from gcbha.agents.protocol import MOVE, XY
from gcbha.agents.tasks import RoutePoint
from gcbha.transport.base import member_token
from gcbha.transport.messages import Body, Finite, Message

from .actor import RobotActor
from gcbha.agents.executed import EventKind, Executed, ExecutedEvent

TAKEN_KEPT = 16  # paths taken up kept per robot incarnation (a summary comes every few)


def summary_body(rid: int, pos: tuple[int, int], final: bool = False,
                 actor: RobotActor | None = None, counters: list | None = None,
                 lag: list | None = None) -> dict[str, Any]:
    """A robot's `summary`: what its actor executed so far (see `Executed`); without an
    actor, the empty one a robot sends before time zero (it has joined). `lag`: how late
    its process's loop woke (`LoopLag.as_list`, the process's first robot only)."""
    body: dict[str, Any] = {
        "agent": rid, "final": final, "pos": list(pos), "moves": [], "leg": [], "tick": 1.0,
        "events": [], "committed": [], "plan_failures": 0, "views": [],
        "counters": counters or [], "lag": lag or []}
    if actor is not None:
        ex = actor.executed
        body.update(
            moves=[list(m) for m in ex.moves], leg=[list(m) for m in actor.leg], tick=ex.tick,
            events=[[e.task, e.kind.value, e.t] for e in ex.events],
            committed=[[p.task.id, p.kind, p.pos[0], p.pos[1], p.eta] for p in ex.committed],
            plan_failures=ex.plan_failures,
            views=sorted(actor.member.views(actor.now()).items()))
    return body


class Taken(NamedTuple):
    """A path a robot took up (its `plan_ack`): from `t0` (time units), these moves."""

    t0: float
    moves: list
    tick: float


def walked(body: Summary, killed_at: float | None = None, taken: Sequence[Taken] = ()
           ) -> list[tuple]:
    """The moves a robot made, from its summary; for one killed at `killed_at` (time units),
    also those it made by then on the path it was walking, or on a path it took up after
    (`taken`: a summary is up to `summary_every` old, and the robot drove its plan until it
    died). A path taken up replaces, from its `t0`, what the robot walked before."""
    def move(m: list) -> tuple:
        return m[0], int(m[1]), int(m[2]), m[3], int(m[4]), int(m[5])

    moves = [move(m) for m in body.moves]
    if killed_at is not None:
        leg, tick = body.leg, body.tick
        paths = [Taken(leg[0][0] * tick, leg, tick)] if leg else []
        ahead: list[tuple] = []  # (end, move) with the end in time units
        for p in sorted([*paths, *taken], key=lambda p: p.t0):
            ahead = [e for e in ahead if e[0] <= p.t0 + 1e-9] + [(m[3] * p.tick, move(m))
                                                                  for m in p.moves]
        done = moves[-1][3] * tick if moves else -math.inf
        moves += [m for end, m in ahead if done < end <= killed_at + 1e-9]
    return moves


def robot_tick(body: Summary, taken: Sequence[Taken] = ()) -> float:
    """Time units per tick of a robot's moves: its summary's, or (a summary sent before the
    robot had a path says 1) that of a path it took up."""
    return taken[-1].tick if taken and not (body.moves or body.leg) else body.tick


def stood(body: Summary, killed_at: float | None = None, taken: Sequence[Taken] = ()
          ) -> tuple[int, int]:
    """Where the robot of this summary stands (for one killed at `killed_at`: where it died)."""
    moves = walked(body, killed_at, taken)
    return (moves[-1][4], moves[-1][5]) if moves else (int(body.pos[0]), int(body.pos[1]))


def executed_from_summary(body: Summary, pieces: dict, killed_at: float | None = None,
                          taken: Sequence[Taken] = ()) -> Executed:
    """Rebuild an actor's `Executed` record from its summary (committed points by piece)."""
    ex = Executed()
    ex.moves = walked(body, killed_at, taken)
    ex.tick = robot_tick(body, taken)
    ex.events = [ExecutedEvent(j, EventKind(k), t) for j, k, t in body.events]
    ex.committed = [RoutePoint(pieces[j], k, (int(x), int(y)), eta)
                    for j, k, x, y, eta in body.committed if j in pieces]
    ex.plan_failures = body.plan_failures
    return ex


def killed_at(faults: list[dict]) -> dict[tuple[int, int], float]:
    """(robot, incarnation) -> when the launcher killed it (time units)."""
    return {(f["robot"], f["inc"]): f["t"] for f in faults if f["event"] == "crash"}


class Start(Body):
    epoch: Finite  # the Unix time of the swarm's time zero


class Stop(Body):
    reason: str


class Summary(Body):
    agent: int
    final: bool
    pos: XY
    moves: list[MOVE]
    leg: list[MOVE]  # the path being walked
    tick: Finite
    events: list[tuple[int, EventKind, Finite]]
    committed: list[tuple[int, str, Finite, Finite, Finite]]
    plan_failures: int
    views: list[tuple[int, int]]
    counters: list[tuple[str, int]]
    lag: list[Finite] = []  # [late_s, samples, late, worst_s] (swarm/lag.py)


BODIES: Mapping[str, type[Body]] = MappingProxyType(
    {"start": Start, "stop": Stop, "summary": Summary})


@dataclass
class Collector:
    """The launcher's view of the processes on the bus: robots' summaries and the tokens."""

    summaries: dict[tuple[int, int], Summary] = field(default_factory=dict)
    final: set[tuple[int, int]] = field(default_factory=set)
    tokens: set[str] = field(default_factory=set)
    token_losses: list[str] = field(default_factory=list)  # tokens withdrawn, in order
    taken: dict[tuple[int, int], deque[Taken]] = field(default_factory=dict)  # (id, inc)

    def on_summary(self, _topic: str, msg: Message) -> None:
        if msg.type != "summary" or msg.src != msg.body.agent:
            return  # a robot speaks only for itself
        key = (msg.body.agent, msg.inc)
        if key in self.final:
            return
        self.summaries[key] = msg.body
        if msg.body.final:
            self.final.add(key)

    def on_ack(self, _topic: str, msg: Message) -> None:
        """A robot took up a path: kept (the last few per incarnation) until the run's end."""
        b = msg.body
        if msg.type == "plan_ack" and msg.src == b.agent and b.moves:
            kept = self.taken.setdefault((b.agent, msg.inc), deque(maxlen=TAKEN_KEPT))
            kept.append(Taken(float(b.t0), b.moves, float(b.tick)))

    def on_member(self, name: str, alive: bool) -> None:
        (self.tokens.add if alive else self.tokens.discard)(name)
        if not alive:
            self.token_losses.append(name)

    def joined(self) -> set[str]:
        """Tokens seen, and robots heard from (their pre-start summaries)."""
        return self.tokens | {member_token(rid, inc) for rid, inc in self.summaries}

    def latest(self, rid: int) -> tuple[int, Summary] | None:
        incs = sorted(inc for r, inc in self.summaries if r == rid)
        return (incs[-1], self.summaries[(rid, incs[-1])]) if incs else None

    def inc(self, rid: int) -> int:
        latest = self.latest(rid)
        return latest[0] if latest else 0
