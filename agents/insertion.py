"""Best insertion of every candidate item at every point of a path at once (Alg. 4's inner
loop as array operations).

An item is served by arriving at its first point at some time A. Point i of it is then
reached at T_i = c_i + max(A, M_i): c_i is the travel from the first point, M_i the latest
`t_start_p - c_p` of its pickups p so far (a pickup waits for its task's start). So an item
is a few numbers per real task (a "unit": its pickup and its delivery) and serving it from
any arrival, at every insertion point, is a handful of array operations.

Inserting an item before path item n makes the robot arrive there at A'_n instead. With P_i
the travel from the start to point i along the path, waiting nowhere, every later point is
then reached at max(T_i, K + P_i), where K = A'_n - P_first(n) (in exact arithmetic, for a
delay that is not negative). So, in O(1) per point from suffix minima of the path:

- the insertion keeps the path on time iff K <= min over later deliveries of (t_end - P);
- it changes nothing later iff K <= min over later points of (T - P);
- otherwise its gain is the item's own score plus the change of the later units' Eq. 9
  scores, summed over the points it reaches. An insertion never gains more than its own
  score (a delay only lowers Eq. 9), so only insertions whose own score beats the best gain
  already found for their item are summed.

This module lays the candidates out as arrays; the path's arrays are `kernels.route`'s and
the loop over candidates and points is `kernels.best_insertions`. Numbers are those of
`Scorer.visit` up to the order of the additions (a few ulps).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcbha.planner.cells import CellTable
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Task

from . import kernels
from .score import Scorer, Stop, point_pos

_UNIT_FIELDS = ("cp", "mp", "cd", "md", "ts", "te", "value")


@dataclass(frozen=True)
class Shape:
    """One item served from its first point, for one agent: per real task (in the order of
    their deliveries) the travel to its pickup and delivery (`cp`, `cd`) and the latest
    pickup start met on the way (`mp`, `md`); where it ends (`c_end`, `m_end`); and `late`,
    the latest arrival at its first point that keeps every delivery on time (-inf: none)."""

    first: Cell
    last: Cell
    units: np.ndarray  # (units, 7): cp, mp, cd, md, ts, te, value
    c_end: float
    m_end: float
    late: float


def item_shape(scorer: Scorer, item: Task) -> Shape:
    v = scorer.agent.speed
    points = scorer.points(item)
    first = point_pos(points[0])
    c, m, pos = 0.0, -math.inf, first
    picked: dict[int, tuple[float, float]] = {}
    rows = []
    for task, kind in points:
        target = task.pickup if kind == "pickup" else task.delivery
        if target != pos:
            c += scorer.d(pos, target) / v
        pos = target
        if kind == "pickup":
            m = max(m, task.t_start - c)
            picked[task.id] = (c, m)
        else:
            cp, mp = picked[task.id]
            rows.append((cp, mp, c, m, task.t_start, task.t_end, task.value))
    units = np.array(rows, dtype=float).reshape(-1, len(_UNIT_FIELDS))
    cd, md, te = units[:, 2], units[:, 3], units[:, 5]
    with np.errstate(invalid="ignore"):
        late = float(np.min(te - cd)) if np.all(md <= te - cd) else -math.inf
    return Shape(first, pos, units, c, m, late)


def shape_of(scorer: Scorer, item: Task) -> Shape:
    """`item_shape`, kept in the scorer's `TypeMemo`."""
    shapes = scorer.typed.shapes
    got = shapes.get(item.id)
    if got is None or got[0] is not item:
        got = shapes[item.id] = (item, item_shape(scorer, item))
    return got[1]


@dataclass(frozen=True)
class Candidates:
    """The shapes of a list of candidate items, concatenated unit by unit."""

    ids: np.ndarray  # item ids, in the candidates' order
    first: np.ndarray  # table column of each first point
    last: np.ndarray  # table row of each last point
    c_end: np.ndarray
    m_end: np.ndarray
    late: np.ndarray
    owner: np.ndarray  # per unit: its candidate
    starts: np.ndarray  # per candidate: its first unit
    counts: np.ndarray  # per candidate: its units
    units: np.ndarray  # (units, 7), columns as `Shape.units`

    @classmethod
    def of(cls, ids: Sequence[int], shapes: Sequence[Shape], table: CellTable) -> Candidates:
        counts = np.array([len(s.units) for s in shapes], dtype=np.intp)
        return cls(
            ids=np.asarray(ids, dtype=np.int64),
            first=table.cols([s.first for s in shapes]),
            last=table.rows([s.last for s in shapes]),
            c_end=np.array([s.c_end for s in shapes]),
            m_end=np.array([s.m_end for s in shapes]),
            late=np.array([s.late for s in shapes]),
            owner=np.repeat(np.arange(len(shapes)), counts),
            starts=np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.intp),
            counts=counts,
            units=(np.concatenate([s.units for s in shapes]) if shapes
                   else np.zeros((0, len(_UNIT_FIELDS)))),
        )

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class Route:
    """A path served from a start: its stops (where and when each insertion point leaves
    from), its items' first points, and per unit its times, travel offsets and score; with
    the suffix minima that decide an insertion's effect on the rest (module docstring).
    Laid out by `kernels.route`, in the order of its fields."""

    stop_rows: np.ndarray  # (L+1,) table rows of the stops: the start, then each item's end
    stop_times: np.ndarray  # (L+1,)
    first: np.ndarray  # (L,) table columns of the items' first points
    pf: np.ndarray  # (L,) travel to each item's first point, waiting nowhere
    feasible_k: np.ndarray  # (L,) S_n: the largest K that keeps items n.. on time
    free_k: np.ndarray  # (L,) Q_n: the largest K that changes nothing from item n on
    item: np.ndarray  # per unit: its path position
    tp: np.ndarray
    td: np.ndarray
    pp: np.ndarray
    pd: np.ndarray
    units: np.ndarray  # (units, 7)
    score: np.ndarray  # per unit: its Eq. 9 score on this path
    ustart: np.ndarray  # (L,) each item's first unit

    @property
    def length(self) -> int:
        return len(self.first)


def route(scorer: Scorer, shapes: Sequence[Shape], start: Stop, table: CellTable
          ) -> Route | None:
    """The path of these item shapes from `start`; None if a delivery is late."""
    return route_of(scorer, Candidates.of(range(len(shapes)), shapes, table),
                    np.arange(len(shapes), dtype=np.intp), start, table)


def route_of(scorer: Scorer, cands: Candidates, path: np.ndarray, start: Stop,
             table: CellTable) -> Route | None:
    """The path of the candidates at positions `path` (in this order) from `start`; None if
    a delivery is late."""
    ok, *arrays = kernels.route(
        path, int(table.rows([start.pos])[0]), float(start.time), table.matrix,
        float(scorer.agent.speed), float(scorer.lam), cands.first, cands.last, cands.c_end,
        cands.m_end, cands.starts, cands.counts, cands.units)
    return Route(*arrays) if ok else None


def best_insertions(scorer: Scorer, path: Route, cands: Candidates, table: CellTable,
                    hope: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate (of `hope`, positions in `cands`; default all): its best marginal gain
    over every insertion point (-inf: none keeps the path and itself on time) and that point
    (the first of equal gains)."""
    if hope is None:
        hope = np.arange(len(cands))
    return kernels.best_insertions(
        np.asarray(hope, dtype=np.intp), table.matrix, float(scorer.agent.speed),
        float(scorer.lam), path.stop_rows, path.stop_times, path.first, path.pf,
        path.feasible_k, path.free_k, path.ustart, path.tp, path.td, path.pp, path.pd,
        path.units, path.score, cands.first, cands.last, cands.c_end, cands.m_end,
        cands.late, cands.starts, cands.counts, cands.units)
