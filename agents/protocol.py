"""Message bodies of the swarm protocol, to and from the core's plain objects."""
from __future__ import annotations

from typing import Any

import numpy as np

from collections.abc import Mapping
from types import MappingProxyType

from gcbha.scenarios.model import Task
from gcbha.transport.messages import Body, Count, Finite, Message, packed_problem

from .core import ConsensusState
from .table import NONE

LAUNCHER = "launcher"  # the only sender of orders (`tasks`), and of `start` and `stop`
PLANNER = "planner"


def task_body(t: Task) -> dict[str, Any]:
    return {"id": t.id, "pickup": list(t.pickup), "delivery": list(t.delivery),
            "t_start": t.t_start, "t_end": t.t_end, "request": t.request, "cargo": t.cargo,
            "value": t.value, "parent": t.parent}


def task_from_body(b: TaskBody) -> Task:
    return Task(int(b.id), (int(b.pickup[0]), int(b.pickup[1])),
                (int(b.delivery[0]), int(b.delivery[1])), float(b.t_start),
                float(b.t_end), float(b.request), b.cargo, float(b.value), b.parent)


def state_body(state: ConsensusState, delivered: list[int], dead: list[tuple[int, int]],
               status: str, split: list[int] | tuple[int, ...] = (),
               handed: list[int] | tuple[int, ...] = (),
               relayed: list[tuple[int, int]] | tuple = (),
               carrying: list[int] | tuple[int, ...] = ()) -> dict[str, Any]:
    return {
        "bids": bid_rows(state),
        "stamps": state.stamps.astype("<f8").tobytes(),
        "committed": [[j, w] for j, w in sorted(state.final.items())],
        "delivered": sorted(delivered),
        "dead": [[m, inc] for m, inc in dead],
        "status": status,
        "split": sorted(split),
        "handed": sorted(handed),
        "relayed": [[t, a] for t, a in sorted(relayed)],
        "carrying": sorted(carrying),
    }


def bid_rows(state: ConsensusState) -> bytes:
    rows = np.empty(len(state.ids), dtype=BID_ROW)
    rows["task"], rows["winner"], rows["bid"] = state.ids, state.winner, state.bid
    return rows.tobytes()


def bid_winners(body: State) -> dict[int, int]:
    """Task -> winner from a validated state body (rows of no winner, -1, left out)."""
    return row_winners(body.bids)


def row_winners(bids: bytes) -> dict[int, int]:
    """Task -> winner from a state's packed bid rows (rows of no winner left out)."""
    rows = np.frombuffer(bids, dtype=BID_ROW)
    rows = rows[rows["winner"] != NONE]
    return dict(zip(rows["task"].tolist(), rows["winner"].tolist()))


def message_state(msg: Message) -> ConsensusState:
    """`state_from_body` of a state message, derived once per message (see `Message.memo`)."""
    state = msg.memo.get("state")
    if state is None:
        state = msg.memo["state"] = state_from_body(msg.src, msg.body)
    return state


def state_from_body(src: int, b: State) -> ConsensusState:
    """The body was validated on receipt (the packed rows hold finite numbers), so the rows
    become the core's arrays straight from the received bytes, one contiguous column each,
    with no object per item (a receiver lays them over its own columns by id, in whatever
    order they come). Whether the stamps fit this robot's fleet is the receiver's to check."""
    rows = np.frombuffer(b.bids, dtype=BID_ROW)
    return ConsensusState(src, np.ascontiguousarray(rows["task"]),
                          np.ascontiguousarray(rows["winner"]), np.ascontiguousarray(rows["bid"]),
                          np.frombuffer(b.stamps, dtype=STAMP), dict(b.committed))


# --- the bodies of the robots' messages (typed: gcbha.transport.messages.Body) -----------
BID_ROW = np.dtype([("task", "<i8"), ("winner", "<i8"), ("bid", "<f8")])  # packed bids
STAMP = np.dtype("<f8")  # packed stamps: one per fleet member, in the fleet's order
XY = tuple[Finite, Finite]
MOVE = tuple[Finite, Finite, Finite, Finite, Finite, Finite]


class TaskBody(Body):
    id: Count
    pickup: XY
    delivery: XY
    t_start: Finite
    t_end: Finite
    request: Finite
    cargo: str
    value: Finite
    parent: int | None


class Tasks(Body):
    tasks: list[TaskBody]


class State(Body):
    bids: bytes  # BID_ROW rows
    stamps: bytes  # STAMP rows (-inf: never heard of)
    committed: list[tuple[int, int]]
    delivered: list[int]
    dead: list[tuple[int, int]]
    status: str
    split: list[int] = []  # groups the sender auctions member by member (SwarmMember._split)
    handed: list[int] = []  # pieces handed back, as the items they are auctioned again as
    relayed: list[tuple[int, int]] = []  # (task, deliverer) of members the sender believes dead
    carrying: list[int] = []  # pieces the sender picked up and has not delivered (doubles.py)

    def problem(self) -> str | None:
        return (packed_problem(self.bids, 3, (2,), "body.bids")  # BID_ROW: the bid floats
                or packed_problem(self.stamps, 1, (0,), "body.stamps", neg_inf=True))


class Delivery(Body):
    task: int
    agent: int
    t: Finite
    pickup_t: Finite


class PlanRequest(Body):
    agent: int
    size: int
    speed: int
    start: XY
    t0: Finite
    targets: list[XY]
    hold_until: Finite  # stay at `start` until then first (0: no hold)


class PlanAck(Body):  # took up the path asked for at `t0`: these moves (absolute ticks)
    agent: int
    t0: Finite
    moves: list[MOVE] = []  # (the observer's record of a robot killed before its summary)
    tick: Finite = 1.0


class PlanReply(Body):
    agent: int
    ok: bool
    moves: list[MOVE]
    tick: Finite
    solver: str
    reason: str


class Replan(Body):
    """The planner to robots whose reserved paths cross a robot standing where its plan did
    not have it (or a body it holds now), each with the time it was seen, and in `due` the
    first time each path meets it: stop before it and ask again."""

    robots: list[tuple[int, Finite]]
    due: list[tuple[int, Finite]] = []  # (none from an older planner: stop at once)


BODIES: Mapping[str, type[Body]] = MappingProxyType({
    "tasks": Tasks, "state": State, "delivery": Delivery, "plan_request": PlanRequest,
    "plan_ack": PlanAck, "plan_reply": PlanReply, "replan": Replan})
