"""The ids of the swarm's items, derived from the orders alone: robots and the observer that
heard orders in other batches, or one by one, name every piece and group alike."""
from __future__ import annotations

from collections.abc import Iterable

from gcbha.scenarios.model import Agent, Task

from .tasks import decompose

PIECE_ID_BASE = 1_000_000  # piece k of task t: (k + 1) · base + t
GROUP_ID_BASE = 100_000_000  # a group: base + the smallest id among its members

def pieces(tasks: list[Task], roster: list[Agent], capacity: bool = True) -> list[Task]:
    """The pieces robots auction: piece k of task t is (k + 1) · PIECE_ID_BASE + t, whatever
    else was announced with it or before it, so robots and the observer that heard orders in
    other batches derive the same ids."""
    if not capacity:
        return list(tasks)
    return decompose(tasks, roster, piece_id=lambda task, k: PIECE_ID_BASE * (k + 1) + task.id)


def group_id(members: Iterable[Task]) -> int:
    """An Alg. 3 group's id: GROUP_ID_BASE plus the smallest id among its members."""
    return GROUP_ID_BASE + min(m.id for m in members)
