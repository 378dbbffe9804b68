"""The ids of the swarm's items, derived from the orders alone: robots and the observer that
heard orders in other batches, or one by one, name every piece and group alike.

An item id is a typed value (`ItemId`: its kind, its order, its piece within the order, its
generation of hand-backs) packed into one int64 for the arrays and the wire, each kind in a
range of its own: an order t is t, piece k of it (k + 1) · PIECE_ID_BASE + t, a group
GROUP_ID_BASE + its smallest member's id, the n-th hand-back of a piece n · HANDED_ID_BASE +
the piece's id. What does not fit its range (an order id of PIECE_ID_BASE or more, an order
of more than MAX_PIECES pieces) cannot be packed and is refused (`ItemId.pack`), so no two
items ever share an id."""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from enum import IntEnum

from gcbha.scenarios.model import Agent, Task

from .tasks import decompose

PIECE_ID_BASE = 1_000_000  # piece k of task t: (k + 1) · base + t
GROUP_ID_BASE = 100_000_000  # a group: base + the smallest id among its members
HANDED_ID_BASE = 1_000_000_000  # a piece handed back by its robot: n · base + the piece's id
MAX_PIECES = GROUP_ID_BASE // PIECE_ID_BASE - 1  # pieces of one order that can be named
MAX_GENERATION = ((1 << 63) - 1 - GROUP_ID_BASE) // HANDED_ID_BASE  # hand-backs of a piece


class Kind(IntEnum):
    """What an item is."""

    ORDER = 0  # an order as announced (when the capacity rule is off, it is not decomposed)
    PIECE = 1  # a piece of an order (Alg. 2)
    GROUP = 2  # an Alg. 3 group, named after its smallest member (an order or a piece)
    HANDED = 3  # a piece (or an order) handed back by its robot and auctioned again


@dataclass(frozen=True)
class ItemId:
    """An item's id as a typed value: its kind, the order it comes from (a group's: its
    smallest member's), the index of that piece within the order (None: the order itself),
    and for a piece handed back, how many times it was (its generation, from 1)."""

    kind: Kind
    order: int
    piece: int | None = None
    generation: int = 0

    def pack(self) -> int:
        """The one int64 of the arrays and the wire; `ValueError` when it cannot be packed."""
        if not 0 <= self.order < PIECE_ID_BASE:
            raise ValueError(f"order {self.order}: an order id must be in 0..{PIECE_ID_BASE - 1}")
        if self.piece is not None and not 0 <= self.piece < MAX_PIECES:
            raise ValueError(f"order {self.order}: piece {self.piece} cannot be named (at most "
                             f"{MAX_PIECES} pieces of one order)")
        if self.kind in (Kind.ORDER, Kind.PIECE) and (self.kind is Kind.PIECE) != (
                self.piece is not None):
            raise ValueError(f"order {self.order}: a piece names its index, an order none")
        if (self.kind is Kind.HANDED) != (self.generation > 0) \
                or self.generation > MAX_GENERATION:
            raise ValueError(f"order {self.order}: generation {self.generation} of a "
                             f"{self.kind.name.lower()} (1..{MAX_GENERATION} for a hand-back)")
        inner = self.order if self.piece is None else \
            (self.piece + 1) * PIECE_ID_BASE + self.order
        if self.kind is Kind.GROUP:
            return GROUP_ID_BASE + inner
        return self.generation * HANDED_ID_BASE + inner

    @classmethod
    def unpack(cls, value: int) -> ItemId:
        """The typed id an int64 packs; `ValueError` for one no item packs to."""
        if value < 0:
            raise ValueError(f"item id {value}: negative")
        generation, inner = divmod(value, HANDED_ID_BASE)
        kind = Kind.HANDED if generation else Kind.ORDER
        if not generation and inner >= GROUP_ID_BASE:
            kind, inner = Kind.GROUP, inner - GROUP_ID_BASE
        if inner >= GROUP_ID_BASE:
            raise ValueError(f"item id {value}: no item packs to it")
        piece, order = divmod(inner, PIECE_ID_BASE)
        if kind is Kind.ORDER and piece:
            kind = Kind.PIECE
        return cls(kind, order, piece - 1 if piece else None, generation)


def generation(item_id: int) -> int:
    """How many times the piece of item `item_id` was handed back (0: never)."""
    return item_id // HANDED_ID_BASE


def pieces(tasks: list[Task], roster: list[Agent], capacity: bool = True) -> list[Task]:
    """The pieces robots auction: piece k of task t is (k + 1) · PIECE_ID_BASE + t, whatever
    else was announced with it or before it, so robots and the observer that heard orders in
    other batches derive the same ids."""
    if not capacity:
        return list(tasks)
    return decompose(tasks, roster, piece_id=lambda task, k: ItemId(Kind.PIECE, task.id, k).pack())


def group_id(members: Iterable[Task]) -> int:
    """An Alg. 3 group's id: GROUP_ID_BASE plus the smallest id among its members."""
    return replace(ItemId.unpack(min(m.id for m in members)), kind=Kind.GROUP).pack()


def handed_id(item_id: int, piece_id: int) -> int:
    """The id a piece is auctioned again under after the robot that committed to it (as item
    `item_id`) handed it back: derived from the two alone, so that every robot names it
    alike (the n-th hand-back of a piece is n · HANDED_ID_BASE + its id)."""
    return replace(ItemId.unpack(piece_id), kind=Kind.HANDED,
                   generation=generation(item_id) + 1).pack()


def handed_item(piece: Task, item_id: int) -> Task:
    """The item `item_id` (a `handed_id`) standing for that one piece."""
    return replace(piece, id=item_id, members=(piece,))


def handed_piece(item_id: int) -> int:
    """The piece a handed-back item stands for."""
    return item_id % HANDED_ID_BASE
