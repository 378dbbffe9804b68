"""Independent plan checking: it reads moves as a plan file states them, not planner internals.

A plan is valid when every agent starts at its position at tick 0 (or its given start tick),
its moves follow one another in time and place (a gap between two moves is a wait in place, as
the plan format and the simulator read it; a move may not start before the previous one
ends, nor anywhere else than where it ended), every move goes to an adjacent anchor where the whole footprint is
free and takes exactly the ticks its speed needs (waits any positive number), no two agents'
occupied cells overlap at any tick (a moving agent holds both footprints; a finished one stays),
no two unit agents swap cells in one tick, and each agent's targets are reached in order.
"""
from __future__ import annotations

from dataclasses import dataclass

from gcbha.scenarios.grid import Cell, GridMap
from gcbha.scenarios.model import Agent

from .plan import Move


@dataclass(frozen=True, order=True)
class Violation:
    tick: int
    agent: int
    message: str

    def __str__(self) -> str:
        return f"tick {self.tick}: agent {self.agent}: {self.message}"


def _footprint(cell: Cell, k: int) -> list[Cell]:
    return [(cell[0] + dx, cell[1] + dy) for dy in range(k) for dx in range(k)]


def _agent_moves(grid: GridMap, agent: Agent, moves: list[Move], tick: float,
                 start_tick: int) -> list[Violation]:
    out = []
    per = 1.0 / (agent.speed * tick)
    period = round(per)
    if abs(per - period) > 1e-9 or period < 1:
        return [Violation(0, agent.id, f"speed {agent.speed} is not a whole number of ticks "
                                       f"of {tick} per cell")]
    if not grid.footprint_free(agent.pos, agent.size):
        out.append(Violation(start_tick, agent.id, f"footprint at start {agent.pos} is not free"))
    t, here = start_tick, tuple(agent.pos)
    for i, m in enumerate(moves):
        t0, x0, y0, t1, x1, y1 = m
        if t0 < t or (x0, y0) != here:
            out.append(Violation(t0, agent.id, f"move {i} starts at tick {t0} at {(x0, y0)}, "
                                               f"expected tick {t} or later at {here}"))
            return out
        if (x1, y1) == here:
            if t1 <= t0:
                out.append(Violation(t0, agent.id, f"move {i}: wait must last at least a tick"))
                return out
        else:
            if abs(x1 - x0) + abs(y1 - y0) != 1:
                out.append(Violation(t0, agent.id, f"move {i}: {(x0, y0)} -> {(x1, y1)} is not "
                                                   "to an adjacent cell"))
                return out
            if t1 - t0 != period:
                out.append(Violation(t0, agent.id, f"move {i} takes {t1 - t0} ticks, speed "
                                                   f"{agent.speed} needs {period}"))
            if not grid.footprint_free((x1, y1), agent.size):
                out.append(Violation(t1, agent.id, f"move {i}: footprint at {(x1, y1)} is not "
                                                   "free"))
        t, here = t1, (x1, y1)
    return out


def _occupancy(agent: Agent, moves: list[Move], start_tick: int, horizon: int):
    """Yield (tick, cells) for ticks start_tick..horizon."""
    k = agent.size
    t = start_tick
    here = tuple(agent.pos)
    for t0, x0, y0, t1, x1, y1 in moves:
        a, b = _footprint((x0, y0), k), _footprint((x1, y1), k)
        both = list(dict.fromkeys(a + b))
        for m in range(t, t0):  # a gap: it waits where it is
            yield m, a
        yield t0, a
        for m in range(t0 + 1, t1):
            yield m, (a if (x0, y0) == (x1, y1) else both)
        t, here = t1, (x1, y1)
    last = _footprint(here, k)
    for m in range(t, horizon + 1):
        yield m, last


def validate(grid: GridMap, agents: list[Agent], moves: dict[int, list[Move]], tick: float,
             targets: dict[int, list[Cell]] | None = None,
             start_ticks: dict[int, int] | None = None) -> list[Violation]:
    """All violations found, earliest first (an empty list means the plan is valid)."""
    out: list[Violation] = []
    start_ticks = start_ticks or {}
    known = {a.id for a in agents}
    for aid in moves:
        if aid not in known:
            out.append(Violation(0, aid, "not an agent of the instance"))
    for a in agents:
        out += _agent_moves(grid, a, moves.get(a.id, []), tick, start_ticks.get(a.id, 0))
    if out:
        return sorted(out)
    horizon = max((m[-1][3] for m in moves.values() if m), default=0)
    held: dict[tuple[int, Cell], int] = {}
    first_overlap: dict[tuple[int, int], int] = {}
    for a in agents:
        for t, cells in _occupancy(a, moves.get(a.id, []), start_ticks.get(a.id, 0), horizon):
            for c in cells:
                other = held.setdefault((t, c), a.id)
                if other != a.id:
                    pair = (min(other, a.id), max(other, a.id))
                    if pair not in first_overlap or t < first_overlap[pair]:
                        first_overlap[pair] = t
                        out.append(Violation(t, a.id, f"collides with agent {other} at {c}"))
    swaps: dict[tuple[int, Cell, Cell], int] = {}
    for a in agents:
        if a.size != 1:
            continue
        for t0, x0, y0, t1, x1, y1 in moves.get(a.id, []):
            if t1 - t0 == 1 and (x0, y0) != (x1, y1):
                swaps[(t0, (x0, y0), (x1, y1))] = a.id
    for (t0, u, v), aid in swaps.items():
        other = swaps.get((t0, v, u))
        if other is not None and other < aid:
            out.append(Violation(t0, aid, f"swaps with agent {other} between {u} and {v}"))
    for a in agents:
        want = (targets or {}).get(a.id)
        if not want:
            continue
        stops = [(start_ticks.get(a.id, 0), tuple(a.pos))] + [(m[3], (m[4], m[5]))
                                                                for m in moves.get(a.id, [])]
        i = 0
        for _, cell in stops:
            while i < len(want) and a.covers(cell, tuple(want[i])):
                i += 1
        if i < len(want):
            out.append(Violation(stops[-1][0], a.id, f"target {i} {tuple(want[i])} is not "
                                                     "reached in order"))
    return sorted(out)
