"""Message bodies of the swarm protocol, to and from the core's plain objects."""
from __future__ import annotations

from typing import Any

import numpy as np

from gcbha.scenarios.model import Task
from gcbha.transport.messages import BID_ROW, F64S, Message

from .core import ConsensusState

LAUNCHER = "launcher"  # the only sender of orders (`tasks`), and of `start` and `stop`
PLANNER = "planner"


def task_body(t: Task) -> dict[str, Any]:
    return {"id": t.id, "pickup": list(t.pickup), "delivery": list(t.delivery),
            "t_start": t.t_start, "t_end": t.t_end, "request": t.request, "cargo": t.cargo,
            "value": t.value, "parent": t.parent}


def task_from_body(b: dict[str, Any]) -> Task:
    return Task(int(b["id"]), (int(b["pickup"][0]), int(b["pickup"][1])),
                (int(b["delivery"][0]), int(b["delivery"][1])), float(b["t_start"]),
                float(b["t_end"]), float(b["request"]), b["cargo"], float(b["value"]),
                b["parent"])


def state_body(state: ConsensusState, delivered: list[int], dead: list[tuple[int, int]],
               status: str) -> dict[str, Any]:
    return {
        "bids": np.array([(j, w, y) for j, (w, y) in sorted(state.winners.items())],
                         dtype=BID_ROW).tobytes(),
        "stamps": state.stamps.astype("<f8").tobytes(),
        "committed": [[j, w] for j, w in sorted(state.final.items())],
        "delivered": sorted(delivered),
        "dead": [[m, inc] for m, inc in dead],
        "status": status,
    }


def bid_winners(body: dict[str, Any]) -> dict[int, int]:
    """Task -> winner from a validated state body."""
    rows = np.frombuffer(body["bids"], dtype=BID_ROW)
    return dict(zip(rows["task"].tolist(), rows["winner"].tolist()))


def message_state(msg: Message) -> ConsensusState:
    """`state_from_body` of a state message, derived once per message (see `Message.memo`)."""
    state = msg.memo.get("state")
    if state is None:
        state = msg.memo["state"] = state_from_body(msg.src, msg.body)
    return state


def state_from_body(src: int, b: dict[str, Any]) -> ConsensusState:
    """The body was validated on receipt (the packed rows hold finite numbers), so the rows
    become the core's maps without per-item checks. Whether the stamps fit this robot's fleet
    is the receiver's to check."""
    rows = np.frombuffer(b["bids"], dtype=BID_ROW)
    return ConsensusState(
        sender=src,
        winners=dict(zip(rows["task"].tolist(), zip(rows["winner"].tolist(),
                                                    rows["bid"].tolist()))),
        stamps=np.frombuffer(b["stamps"], dtype=F64S.dtype),
        final=dict(b["committed"]),
    )
