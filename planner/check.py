"""Input checks every solver runs before searching: one place, one-line messages naming agents.

Why here and not in each solver: a shared start or a shared final goal makes a one-shot instance
unsolvable (agents stay at their goals), yet a search only finds that out by exhausting its
budget, and a fallback may even return colliding paths. Checking the instance first turns those
into an immediate, precise error.

The checks work on `AgentSpec`s (flat anchors), so the API, the CLI and direct `cbs.solve` /
`prioritized` callers share them.
"""
from __future__ import annotations

from .world import AgentSpec, World


def _cell(world: World, c: int) -> tuple[int, int]:
    return world.xy(c)


def input_errors(world: World, specs: list[AgentSpec], stays: bool = True,
                 limit: int = 1) -> list[str]:
    """Problems with the instance, at most `limit` (each one line).

    `stays`: agents stay at their last target forever (one-shot MAPF), so two final targets
    that no pair of footprints can cover without overlap make the instance unsolvable."""
    out: list[str] = []
    seen: dict[int, int] = {}
    for s in specs:
        if s.id in seen:
            out.append(f"agents {seen[s.id]} and {s.id}: duplicate agent id {s.id}")
        else:
            seen[s.id] = s.id
        if len(out) >= limit:
            return out
    W, H, NC = world.W, world.H, world.NC
    held: dict[int, int] = {}  # cell -> index of the agent whose start footprint holds it
    for k, s in enumerate(specs):
        if not 0 <= s.start < NC:
            out.append(f"agent {s.id}: start is off the {W}x{H} map")
        elif not world.fits(s.size)[s.start]:
            what = "in a wall" if s.size == 1 else f"where its {s.size}x{s.size} footprint " \
                                                   "does not fit"
            out.append(f"agent {s.id}: start {_cell(world, s.start)} is {what}")
        else:
            for c in world.footprints(s.size)[s.start]:
                j = held.get(c)
                if j is not None:
                    out.append(f"agents {specs[j].id} and {s.id}: starts overlap at "
                               f"{_cell(world, c)}")
                    break
                held[c] = k
        if len(out) >= limit:
            return out
        for i, g in enumerate(s.goals):
            if not 0 <= g < NC:
                out.append(f"agent {s.id}: target {i} is off the {W}x{H} map")
            elif not world.anchors_over((g,), s.size):
                what = "a wall" if s.size == 1 else \
                    f"a cell no {s.size}x{s.size} footprint can cover"
                out.append(f"agent {s.id}: target {i} {_cell(world, g)} is {what}")
            if len(out) >= limit:
                return out
    if stays:
        out += _goal_clashes(world, specs, limit - len(out))
    return out[:limit]


def _goal_clashes(world: World, specs: list[AgentSpec], limit: int) -> list[str]:
    """Pairs whose final targets cannot both be held: every footprint of one covering its goal
    overlaps every footprint of the other covering its own."""
    out: list[str] = []
    W = world.W
    finals = [(k, s.goals[-1]) for k, s in enumerate(specs) if s.goals]
    if not finals:
        return out
    reach = max(s.size for s in specs)  # goals further apart than this never clash
    bucket: dict[tuple[int, int], list[int]] = {}
    for k, g in finals:
        bucket.setdefault((g % W // reach, g // W // reach), []).append(k)
    for k, g in finals:
        bx, by = g % W // reach, g // W // reach
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for j in bucket.get((bx + dx, by + dy), ()):
                    if j <= k:
                        continue
                    if _clash(world, specs[k], specs[j]):
                        a, b = specs[k], specs[j]
                        if a.goals[-1] == b.goals[-1]:
                            out.append(f"agents {a.id} and {b.id}: share the goal "
                                       f"{_cell(world, a.goals[-1])} (agents stay at their goals)")
                        else:
                            out.append(f"agents {a.id} and {b.id}: goals "
                                       f"{_cell(world, a.goals[-1])} and "
                                       f"{_cell(world, b.goals[-1])} cannot both be held by "
                                       "their footprints (agents stay at their goals)")
                        if len(out) >= limit:
                            return out
    return out


def _clash(world: World, a: AgentSpec, b: AgentSpec) -> bool:
    ga, gb = a.goals[-1], b.goals[-1]
    if a.size == 1 and b.size == 1:
        return ga == gb
    fa, fb = world.footprints(a.size), world.footprints(b.size)
    for x in world.anchors_over((ga,), a.size):
        cells = set(fa[x])
        for y in world.anchors_over((gb,), b.size):
            if cells.isdisjoint(fb[y]):
                return False
    return True


def check_input(world: World, specs: list[AgentSpec], stays: bool = True) -> None:
    """Raise ValueError with the first problem found (one line)."""
    errs = input_errors(world, specs, stays)
    if errs:
        raise ValueError(errs[0])


def path_moves(world: World, path) -> list[tuple[int, int, int, int, int, int]]:
    """A `Path` as plan-file moves `(t0, x0, y0, t1, x1, y1)` (anchors in cells)."""
    out = []
    for t0, u, t1, v in path.moves():
        (x0, y0), (x1, y1) = world.xy(u), world.xy(v)
        out.append((t0, x0, y0, t1, x1, y1))
    return out


def plan_violation(world: World, specs: list[AgentSpec], paths) -> str | None:
    """The first thing the independent validator rejects in these paths, or None.

    Solvers call this before they call a plan feasible, so a search bug shows up as a failed
    search, never as colliding paths handed to robots."""
    from math import lcm

    from gcbha.scenarios.model import Agent

    from .validate import validate
    tpu = lcm(*(s.period for s in specs)) if specs else 1
    agents = [Agent(s.id, world.xy(s.start), speed=tpu // s.period, size=s.size) for s in specs]
    moves = {s.id: path_moves(world, p) for s, p in zip(specs, paths)}
    targets = {s.id: [world.xy(g) for g in s.goals] for s in specs}
    v = validate(world.grid, agents, moves, 1.0 / tpu, targets,
                 {s.id: s.start_t for s in specs})
    return str(v[0]) if v else None
