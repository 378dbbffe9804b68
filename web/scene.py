"""What the page draws once: the map (shelves as rectangles, stations, pickup faces), the
robots' footprints and the pieces' windows, from an instance."""
from __future__ import annotations

from gcbha.agents.pieces import GROUP_ID_BASE, HANDED_ID_BASE, handed_piece
from gcbha.scenarios.model import Instance, Task


def shelves(instance: Instance) -> list[list[int]]:
    """Blocked cells as [x, y, w, h] rectangles: runs along each row, merged down the rows
    while a run repeats (a warehouse's shelves become one rectangle each)."""
    blocked = instance.grid.blocked
    open_: dict[tuple[int, int], list[int]] = {}  # (x, w) -> the rectangle growing down
    out: list[list[int]] = []
    for y in range(blocked.shape[0]):
        row = blocked[y]
        runs, x = [], 0
        while x < len(row):
            if row[x]:
                x0 = x
                while x < len(row) and row[x]:
                    x += 1
                runs.append((x0, x - x0))
            else:
                x += 1
        grown = {}
        for run in runs:
            rect = open_.pop(run, None)
            if rect is None:
                rect = [run[0], y, run[1], 0]
                out.append(rect)
            rect[3] += 1
            grown[run] = rect
        open_ = grown
    return out


def scene(instance: Instance, pieces: dict[int, Task]) -> dict:
    """The still part of the page, as JSON."""
    lay = instance.layout
    return {"width": instance.grid.width, "height": instance.grid.height,
            "shelves": shelves(instance),
            "stations": [list(c) for c in lay.endpoint_cells()] if lay else [],
            "robots": [{"id": a.id, "size": a.size, "speed": a.speed, "capacity": a.capacity,
                        "start": list(a.pos)} for a in instance.agents],
            "pieces": [{"id": j, "order": t.root, "pickup": list(t.pickup),
                        "delivery": list(t.delivery), "t_start": t.t_start, "t_end": t.t_end,
                        "request": t.request} for j, t in sorted(pieces.items())]}


def item_pieces(item: int, pieces: dict[int, Task]) -> list[int]:
    """The pieces an auction item names that can be told from its id alone: a piece, a piece
    handed back, or the piece an Alg. 3 group is named after (its other members are not in
    the id)."""
    if item >= HANDED_ID_BASE:
        item = handed_piece(item)
    elif item >= GROUP_ID_BASE:
        item -= GROUP_ID_BASE
    return [item] if item in pieces else []


def item_label(item: int, pieces: dict[int, Task]) -> str:
    """How the page names an item: `piece P (order O)`, a group, or a hand-back."""
    if item >= HANDED_ID_BASE:
        return f"piece {handed_piece(item)} handed back (item {item})"
    if item >= GROUP_ID_BASE:
        return f"group led by piece {item - GROUP_ID_BASE}"
    t = pieces.get(item)
    return f"piece {item} (order {t.root})" if t is not None else f"item {item}"
