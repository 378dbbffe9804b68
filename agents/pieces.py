"""The ids of the swarm's items, derived from the orders alone: robots and the observer that
heard orders in other batches, or one by one, name every piece and group alike."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace

from gcbha.scenarios.model import Agent, Task

from .tasks import decompose

PIECE_ID_BASE = 1_000_000  # piece k of task t: (k + 1) · base + t
GROUP_ID_BASE = 100_000_000  # a group: base + the smallest id among its members
HANDED_ID_BASE = 1_000_000_000  # a piece handed back by its robot: n · base + the piece's id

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


def handed_id(item_id: int, piece_id: int) -> int:
    """The id a piece is auctioned again under after the robot that committed to it (as item
    `item_id`) handed it back: derived from the two alone, so that every robot names it
    alike (the n-th hand-back of a piece is n · HANDED_ID_BASE + its id)."""
    return (item_id // HANDED_ID_BASE + 1) * HANDED_ID_BASE + piece_id


def handed_item(piece: Task, item_id: int) -> Task:
    """The item `item_id` (a `handed_id`) standing for that one piece."""
    return replace(piece, id=item_id, members=(piece,))


def handed_piece(item_id: int) -> int:
    """The piece a handed-back item stands for."""
    return item_id % HANDED_ID_BASE
