"""Relocation: a leftover order taken by an agent that hands one of its own to another.

After the last auction of multi-trip routes, an order no agent can insert on time is often
blocked only because the agents that could reach it have full schedules. If one of those
agents gives up an item of its path that a third agent can still insert on time, and the
freed path takes the leftover on time, one more order is served and none is lost. The move
keeps every route feasible (each insertion is `Scorer.best_insertion`'s, which keeps every
item already on a path on time), so it never makes a served order late.
"""
from __future__ import annotations

from collections.abc import Callable

from gcbha.scenarios.model import Agent, Task

from ..score import Scorer, Stop

Eligible = Callable[[Agent, Task], bool]


def relocate(leftovers: list[Task], paths: dict[int, list[Task]], stops: dict[int, Stop],
             scorers: dict[int, Scorer], agents: list[Agent], eligible: Eligible,
             max_items: int | None = None) -> list[Task]:
    """Serve what relocations can, the most valuable leftovers first; `paths` are changed in
    place, and none grows beyond `max_items`. Returns the leftovers still unserved. Of the
    moves that serve a leftover, the one that costs the routes' total score least is made."""
    left = []
    for task in sorted(leftovers, key=lambda t: (-t.value, t.id)):
        if not _relocate_one(task, paths, stops, scorers, agents, eligible, max_items):
            left.append(task)
    return sorted(left, key=lambda t: t.id)


def _relocate_one(task: Task, paths: dict[int, list[Task]], stops: dict[int, Stop],
                  scorers: dict[int, Scorer], agents: list[Agent], eligible: Eligible,
                  max_items: int | None) -> bool:
    best: tuple[float, int, int, int, int, int] | None = None  # (-gain, a, i, pos, b, pos_b)
    handed_by: dict[tuple[int, int], tuple[float, int] | None] = {}  # (agent, item) -> insertion
    for a in agents:
        if not eligible(a, task):
            continue
        path, sa = paths[a.id], scorers[a.id]
        whole = _score(sa, path, stops[a.id])
        for i, given in enumerate(path):
            rest = path[:i] + path[i + 1:]
            taken = sa.best_insertion(rest, stops[a.id], task)
            if taken is None:
                continue
            loss = whole - _score(sa, rest, stops[a.id])
            for b in agents:
                if b.id == a.id or not eligible(b, given) or (
                        max_items is not None and len(paths[b.id]) >= max_items):
                    continue
                key = (b.id, given.id)
                if key not in handed_by:
                    handed_by[key] = scorers[b.id].best_insertion(paths[b.id], stops[b.id], given)
                handed = handed_by[key]
                if handed is None:
                    continue
                gain = taken[0] + handed[0] - loss
                if best is None or -gain < best[0]:
                    best = (-gain, a.id, i, taken[1], b.id, handed[1])
    if best is None:
        return False
    _, a_id, i, pos, b_id, pos_b = best
    given = paths[a_id][i]
    rest = paths[a_id][:i] + paths[a_id][i + 1:]
    rest.insert(pos, task)
    paths[a_id] = rest
    paths[b_id].insert(pos_b, given)
    return True


def _score(scorer: Scorer, path: list[Task], start: Stop) -> float:
    return scorer.path_score(path, start) or 0.0
