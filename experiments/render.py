"""Pictures of one run: the route map (Figs. 4-5), the schedule (Figs. 6-7), an animation.

- `routes`: the warehouse and each agent's route from its start through its targets in order,
  drawn along the planned path when the file holds a plan (a report, or a plan with its
  allocation) and along a shortest path of the agent's footprint otherwise, never straight
  through shelves; each target labelled with its ETA where the label fits without covering
  another; starts, pickups and deliveries have their own marks;
- `gantt`: per agent a bar per task from pickup to delivery, its deadline `t_end` marked; with
  an execution (report) the executed times are drawn and late or undelivered tasks flagged;
- `animation`: the agents moving along their planned moves (`animate.py`).

PNG, PDF or SVG by the output's suffix. No titles: captions belong to the text that shows
the picture; legends say what every mark means.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from gcbha.scenarios.grid import Cell, GridMap

from . import animate
from .mapfig import DELIVERY, PICKUP, Progress, colours, map_figure
from .plots import FORMATS, pyplot, save_figure
from .runview import RunView

KINDS = ("routes", "gantt", "animation")
ANIMATIONS = (".gif", ".html")


def output_kind(kind: str | None, path: str | Path) -> str:
    """The picture to draw into `path` (`kind`, or what the suffix implies); ValueError when
    the suffix cannot hold it."""
    path = Path(path)
    suffix = path.suffix.lower()
    kind = kind or ("animation" if suffix in ANIMATIONS else "routes")
    if kind not in KINDS:
        raise ValueError(f"--kind: unknown {kind!r}; choose one of {', '.join(KINDS)}")
    if kind == "animation" and suffix not in ANIMATIONS:
        raise ValueError(f"-o: an animation is a .gif or a self-contained .html page, "
                         f"not {path.name}")
    if kind != "animation" and suffix.lstrip(".") not in FORMATS:
        raise ValueError(f"-o: {kind} is drawn as "
                         + ", ".join(f".{f}" for f in FORMATS) + f"; got {path.name}")
    return kind


def render(view: RunView, kind: str | None, path: str | Path,
           progress: Progress | None = None) -> Path:
    """Draw `kind` into `path`: routes and gantt as .png/.pdf/.svg, the animation as .gif or
    a self-contained .html page. `progress(done, total)` is told how far a long render is."""
    path = Path(path)
    kind = output_kind(kind, path)
    if kind == "animation":
        if path.suffix.lower() == ".html":
            return animate.animation_html(view, path)
        return animate.animation_gif(view, path, progress=progress)
    return routes(view, path) if kind == "routes" else gantt(view, path)


# --- Figs. 4-5 -------------------------------------------------------------------------------
def routes(view: RunView, path: Path) -> Path:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    inst = view.instance
    agents = inst.agents
    fig, ax = map_figure(view, width=9.0, legend_share=0.24)
    cols = colours(len(agents))
    label_spots: list[tuple[float, float, str, object]] = []
    marks: list[tuple[float, float]] = []
    starts: list[tuple[float, float, str, object]] = []
    planned = bool(view.moves)
    for k, (a, c) in enumerate(zip(agents, cols)):
        stops = view.stops.get(a.id, [])
        ax.add_patch(Rectangle((a.pos[0] - 0.5, a.pos[1] - 0.5), a.size, a.size, facecolor=c,
                               edgecolor="black", lw=1.0, zorder=5))
        centre = (a.pos[0] + (a.size - 1) / 2, a.pos[1] + (a.size - 1) / 2)
        starts.append((*centre, f"A{a.id}", _darker(c)))
        marks.append(centre)
        if not stops:
            continue
        anchors = (path_of_moves(a.pos, view.moves.get(a.id, [])) if planned
                   else path_through(inst.grid, a.size, a.pos, [s.pos for s in stops]))
        shift = ((k % 5) - 2) * 0.12  # routes sharing an aisle stay apart
        xy = np.array(anchors, dtype=float) + (a.size - 1) / 2 + shift
        # tab20 pairs a colour with a pale one: the pale ones get dashes
        dashes = len(agents) > 10 and len(agents) <= 20 and k % 2 == 1
        ax.plot(xy[:, 0], xy[:, 1], "--" if dashes else "-", color=c, lw=1.3, alpha=0.9,
                zorder=3, solid_joinstyle="round", label=f"A{a.id}")
        for s in stops:
            ax.plot(*s.pos, PICKUP if s.kind == "pickup" else DELIVERY, ms=6, color=c, zorder=6,
                    mec="black", mew=0.5)
            marks.append(s.pos)
            if s.eta is not None:
                label_spots.append((s.pos[0], s.pos[1], f"{s.eta:.0f}", _darker(c)))
    placed = place_labels(fig, ax, starts, marks, fontsize=7, weight="bold")
    placed += place_labels(fig, ax, label_spots, marks, fontsize=6)
    shown = placed - len(starts)
    handles = [Patch(facecolor="white", edgecolor="black", label="start (footprint)"),
               Line2D([], [], ls="none", marker=PICKUP, color="grey", mec="black",
                      label="pickup"),
               Line2D([], [], ls="none", marker=DELIVERY, color="grey", mec="black",
                      label="delivery"),
               Line2D([], [], ls="none", label="number: ETA (time units)"),
               Line2D([], [], color="grey", label="planned path" if planned
                      else "shortest path (no plan)")]
    if shown < len(label_spots):
        handles.append(Line2D([], [], ls="none",
                              label=f"({len(label_spots) - shown} ETAs left out for room)"))
    if len(agents) <= 20:
        handles += ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1),
              borderaxespad=0, frameon=False)
    return save_figure(fig, path)


def _darker(colour, by: float = 0.7):
    """The colour of a label: its agent's, darkened so that pale ones stay legible."""
    return tuple(v * by for v in colour[:3])


def path_of_moves(start: Cell, moves) -> list[Cell]:
    """The anchors a plan's moves visit, in order (waits left out)."""
    out = [tuple(start)]
    for _, x0, y0, _, x1, y1 in sorted(moves):
        for cell in ((x0, y0), (x1, y1)):
            if cell != out[-1]:
                out.append(cell)
    return out


def path_through(grid: GridMap, size: int, start: Cell, targets: list[Cell]) -> list[Cell]:
    """A shortest path of a size×size footprint from `start` through every target in order
    (each reached when the footprint covers it); a target it cannot reach is skipped."""
    out = [tuple(start)]
    for target in targets:
        dist = grid.distances_from([out[-1]], size)
        ends = [(target[0] - dx, target[1] - dy) for dx in range(size) for dy in range(size)]
        ends = [e for e in ends if grid.in_bounds(e) and np.isfinite(dist[e[1], e[0]])]
        if not ends:
            continue
        here = min(ends, key=lambda e: dist[e[1], e[0]])
        back = [here]
        while dist[here[1], here[0]] > 0:
            here = next(n for n in grid.neighbours(here, size)
                        if dist[n[1], n[0]] == dist[here[1], here[0]] - 1)
            back.append(here)
        out += back[-2::-1]
    return out


def place_labels(fig, ax, items, avoid, fontsize: float, **style) -> int:
    """Put each label (x, y, text, colour) next to its point where it overlaps no label placed
    before, no mark in `avoid` and stays inside the axes; a label with no such place is left
    out. Returns how many were placed. The figure's layout must be final."""
    import matplotlib.patheffects as pe

    renderer = fig.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    half = fontsize * fig.dpi / 72 * 0.45
    taken = [_box(ax.transData.transform(p), half) for p in avoid]
    candidates = ((4, 3, "left", "bottom"), (4, -3, "left", "top"), (-4, 3, "right", "bottom"),
                  (-4, -3, "right", "top"), (0, 6, "center", "bottom"), (0, -6, "center", "top"),
                  (9, 0, "left", "center"), (-9, 0, "right", "center"))
    placed = 0
    for x, y, text, colour in items:
        for dx, dy, ha, va in candidates:
            t = ax.annotate(text, (x, y), xytext=(dx, dy), textcoords="offset points", ha=ha,
                            va=va, fontsize=fontsize, color=colour, zorder=7, **style,
                            path_effects=[pe.withStroke(linewidth=2, foreground="white")])
            box = t.get_window_extent(renderer)
            inside = (box.x0 >= frame.x0 and box.x1 <= frame.x1 and box.y0 >= frame.y0
                      and box.y1 <= frame.y1)
            if inside and not any(box.overlaps(o) for o in taken):
                taken.append(box)
                placed += 1
                break
            t.remove()
    return placed


def _box(xy, half: float):
    from matplotlib.transforms import Bbox

    return Bbox([[xy[0] - half, xy[1] - half], [xy[0] + half, xy[1] + half]])


# --- Figs. 6-7 -------------------------------------------------------------------------------
def gantt(view: RunView, path: Path) -> Path:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    plt = pyplot()
    agents = view.instance.agents
    height_in = max(2.5, 0.32 * len(agents) + 0.8)
    fig, ax = plt.subplots(figsize=(10, height_in + 0.6))
    cols = colours(len(agents))
    executed = any(s.actual is not None for ss in view.stops.values() for s in ss)
    never = False
    ids = []  # (task id label, its bar)
    for row, (a, c) in enumerate(zip(agents, cols)):
        spans = _intervals(view.stops.get(a.id, []), executed)
        lane, lanes = _lanes(spans)
        height = 0.7 / lanes
        for task, (up, down) in spans.items():
            stop = next(s for s in view.stops[a.id] if s.task == task)
            window = view.window(stop.parent)
            late = executed and (task in view.missed or (
                down is not None and window is not None and down > window[1] + 1e-9))
            y = row - 0.35 + height * (lane[task] + 0.5)
            if up is not None and down is not None:
                bar = ax.barh(y, down - up, left=up, height=height * 0.9, color=c, alpha=0.85,
                              edgecolor="red" if late else "black", lw=1.4 if late else 0.4,
                              hatch="////" if late else None)
                ids.append((ax.text((up + down) / 2, y, str(task), ha="center", va="center",
                                    fontsize=6 if lanes < 3 else 4.5), bar.patches[0]))
            elif up is not None:  # picked up, never delivered
                ax.plot(up, y, ">", color="red", ms=6)
                never = True
            if window is not None:
                ax.plot([window[1]] * 2, [y - height / 2, y + height / 2], color="red", lw=1.2)
                ax.plot(window[0], y - height / 2, "^", color="green", ms=3)
    ax.set_yticks(range(len(agents)), [f"A{a.id} (v{a.speed}, {a.size}x{a.size})"
                                       for a in agents], fontsize=7)
    ax.set_ylim(len(agents) - 0.5, -0.5)
    ax.set_xlim(left=0)
    ax.set_xlabel("time (time units)")
    ax.grid(axis="x", alpha=0.3)
    what = "executed" if executed else "planned (ETA)"
    handles = [Patch(facecolor="lightgrey", edgecolor="black", lw=0.4,
                     label=f"pickup to delivery, {what}; colour: agent"),
               Line2D([], [], ls="none", marker="|", ms=9, mew=1.5, color="red",
                      label="deadline t_end"),
               Line2D([], [], ls="none", marker="^", ms=4, color="green",
                      label="earliest pickup t_start")]
    if executed:
        handles.append(Patch(facecolor="lightgrey", edgecolor="red", hatch="////", lw=1.4,
                             label="late or missed"))
        if never:
            handles.append(Line2D([], [], ls="none", marker=">", color="red",
                                  label="picked up, never delivered"))
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=7,
               frameon=False)
    legend_in = 0.12 + 0.2 * -(-len(handles) // 5)
    fig.tight_layout(rect=(0, legend_in / fig.get_figheight(), 1, 1))
    renderer = fig.canvas.get_renderer()
    for text, bar in ids:  # a task id wider or taller than its bar is left out
        box, room = text.get_window_extent(renderer), bar.get_window_extent(renderer)
        if box.width > room.width - 2 or box.height > room.height:
            text.remove()
    return save_figure(fig, path)


def _lanes(spans: dict[int, tuple[float | None, float | None]]) -> tuple[dict[int, int], int]:
    """Sub-rows so that tasks carried at the same time (a bundle) do not hide each other."""
    ends: list[float] = []
    lane = {}
    for task, (up, down) in sorted(spans.items(), key=lambda kv: (kv[1][0] is None,
                                                                  kv[1][0] or 0.0)):
        lo = up if up is not None else 0.0
        hi = down if down is not None else lo
        for i, end in enumerate(ends):
            if end <= lo:
                lane[task], ends[i] = i, hi
                break
        else:
            lane[task] = len(ends)
            ends.append(hi)
    return lane, max(len(ends), 1)


def _intervals(stops, executed: bool) -> dict[int, tuple[float | None, float | None]]:
    out: dict[int, list[float | None]] = {}
    for s in stops:
        t = s.actual if executed else s.eta
        out.setdefault(s.task, [None, None])[0 if s.kind == "pickup" else 1] = t
    return {k: (v[0], v[1]) for k, v in out.items()}
