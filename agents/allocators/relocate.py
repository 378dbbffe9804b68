"""Relocation: a leftover order taken by an agent that hands one of its own to another.

After the last auction of multi-trip routes, an order no agent can insert on time is often
blocked only because the agents that could reach it have full schedules. If one of those
agents gives up an item of its path that a third agent can still insert on time, and the
freed path takes the leftover on time, one more order is served and none is lost. The move
keeps every route feasible (each insertion is a best insertion, which keeps every item
already on a path on time), so it never makes a served order late.

The insertions are the array ones of agents/insertion.py: for one agent and one path, the
best insertion of every item in play (the leftovers and every item on a path) at once, kept
until that path changes. The move chosen is checked with the scalar `Scorer.path_score`.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gcbha.scenarios.model import Agent, Task

from .. import insertion
from ..score import Scorer, Stop

Eligible = Callable[[Agent, Task], bool]
Move = tuple[float, int, int, int, int, int]  # (-gain, agent a, its item i, pos, agent b, pos)


def relocate(leftovers: list[Task], paths: dict[int, list[Task]], stops: dict[int, Stop],
             scorers: dict[int, Scorer], agents: list[Agent], eligible: Eligible,
             max_items: int | None = None) -> list[Task]:
    """Serve what relocations can, the most valuable leftovers first; `paths` are changed in
    place, and none grows beyond `max_items`. Returns the leftovers still unserved. Of the
    moves that serve a leftover, the one that costs the routes' total score least is made."""
    play = _Insertions(stops, scorers, leftovers + [t for a in agents for t in paths[a.id]])
    left = []
    for task in sorted(leftovers, key=lambda t: (-t.value, t.id)):
        if not _relocate_one(task, paths, play, agents, eligible, max_items):
            left.append(task)
    return sorted(left, key=lambda t: t.id)


class _Insertions:
    """Per agent and path: the path's score and the best insertion of every item in play."""

    def __init__(self, stops: dict[int, Stop], scorers: dict[int, Scorer],
                 items: list[Task]) -> None:
        self.stops, self.scorers = stops, scorers
        self.items = {t.id: t for t in items}
        self.index = {j: n for n, j in enumerate(self.items)}
        self._cands: dict[int, insertion.Candidates] = {}
        self._found: dict[tuple, tuple[float, np.ndarray, np.ndarray] | None] = {}

    def of(self, agent: int, path: list[Task]) -> tuple[float, np.ndarray, np.ndarray] | None:
        """(the path's score, per item in play its best gain and position); None: the path
        itself is late."""
        key = (agent, tuple(t.id for t in path))
        if key not in self._found:
            sc = self.scorers[agent]
            table = sc.distance.table(sc.agent.size)
            cands = self._cands.get(agent)
            if cands is None:
                cands = self._cands[agent] = insertion.Candidates.of(
                    list(self.items), [insertion.shape_of(sc, t) for t in self.items.values()],
                    table)
            at = np.array([self.index[t.id] for t in path], dtype=np.intp)
            route = insertion.route_of(sc, cands, at, self.stops[agent], table)
            self._found[key] = None if route is None else (
                float(route.score.sum()), *insertion.best_insertions(sc, route, cands, table))
        return self._found[key]

    def insertion(self, agent: int, path: list[Task], item: Task) -> tuple[float, int] | None:
        """`Scorer.best_insertion` of `item` into `path`: (gain, position), or None."""
        found = self.of(agent, path)
        if found is None:
            return None
        n = self.index[item.id]
        gain = float(found[1][n])
        return None if gain == -np.inf else (gain, int(found[2][n]))

    def score(self, agent: int, path: list[Task]) -> float:
        found = self.of(agent, path)
        return 0.0 if found is None else found[0]


def _relocate_one(task: Task, paths: dict[int, list[Task]], play: _Insertions,
                  agents: list[Agent], eligible: Eligible, max_items: int | None) -> bool:
    banned: set[tuple[int, int, int]] = set()  # moves late by a few ulps of the arithmetic
    while True:
        best = _best_move(task, paths, play, agents, eligible, max_items, banned)
        if best is None:
            return False
        _, a_id, i, pos, b_id, pos_b = best
        given = paths[a_id][i]
        rest = paths[a_id][:i] + paths[a_id][i + 1:]
        rest.insert(pos, task)
        handed = list(paths[b_id])
        handed.insert(pos_b, given)
        if (play.scorers[a_id].path_score(rest, play.stops[a_id]) is None
                or play.scorers[b_id].path_score(handed, play.stops[b_id]) is None):
            banned.add((a_id, i, b_id))
            continue
        paths[a_id], paths[b_id] = rest, handed
        return True


def _best_move(task: Task, paths: dict[int, list[Task]], play: _Insertions,
               agents: list[Agent], eligible: Eligible, max_items: int | None,
               banned: set[tuple[int, int, int]]) -> Move | None:
    best: Move | None = None
    for a in agents:
        if not eligible(a, task):
            continue
        path = paths[a.id]
        whole = play.score(a.id, path)
        for i, given in enumerate(path):
            rest = path[:i] + path[i + 1:]
            taken = play.insertion(a.id, rest, task)
            if taken is None:
                continue
            loss = whole - play.score(a.id, rest)
            for b in agents:
                if b.id == a.id or (a.id, i, b.id) in banned or not eligible(b, given) or (
                        max_items is not None and len(paths[b.id]) >= max_items):
                    continue
                handed = play.insertion(b.id, paths[b.id], given)
                if handed is None:
                    continue
                gain = taken[0] + handed[0] - loss
                if best is None or -gain < best[0]:
                    best = (-gain, a.id, i, taken[1], b.id, handed[1])
    return best
