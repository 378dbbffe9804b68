"""MovingAI MAPF benchmark scenarios (.scen) and the mapf-visualizer plan text, read and written.

`.scen` (Sturtevant's format, as the MAPF benchmark of Stern et al. ships it): a `version 1`
line, then one agent per line, tab separated:
`bucket  map_file  width  height  start_x  start_y  goal_x  goal_y  optimal_length`
(x = column, y = row from the top left; `optimal_length` is the 8-connected distance, kept but
never used as a check). An instance of k agents is the first k lines.

The visualizer text (Kei18/mapf-visualizer) is one line per time step, every agent's position
in agent order, each followed by a comma: `0:(5,16),(21,29),`.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .jsonio import InputFileError, read_text
from .output import write_text

Cell = tuple[int, int]
Move = tuple[int, int, int, int, int, int]


class ScenFormatError(ValueError):
    """A bad .scen file; the message is one line naming the file and line."""


@dataclass(frozen=True)
class ScenAgent:
    start: Cell
    goal: Cell
    bucket: int = 0
    map_file: str = ""
    width: int = 0
    height: int = 0
    optimal_length: float = 0.0


def read_scen(path: str | Path, agents: int | None = None) -> list[ScenAgent]:
    """The first `agents` agents of a scenario (all when None)."""
    path = Path(path)
    try:
        lines = read_text(path).splitlines()
    except InputFileError as exc:
        raise ScenFormatError(f"{path}: {exc.reason}") from None
    if not lines or not lines[0].strip().lower().startswith("version"):
        raise ScenFormatError(f"{path}: line 1: expected 'version 1'")
    out: list[ScenAgent] = []
    for i, line in enumerate(lines[1:], start=2):
        if agents is not None and len(out) >= agents:
            break
        if not line.strip():
            continue
        f = line.split("\t")
        if len(f) < 9:
            f = line.split()
        if len(f) < 9:
            raise ScenFormatError(f"{path}: line {i}: expected 9 fields (bucket map width "
                                  f"height start_x start_y goal_x goal_y length), got {len(f)}")
        try:
            bucket, w, h, sx, sy, gx, gy = (int(f[k]) for k in (0, 2, 3, 4, 5, 6, 7))
            length = float(f[8])
        except ValueError:
            raise ScenFormatError(f"{path}: line {i}: expected integers and a length") from None
        out.append(ScenAgent((sx, sy), (gx, gy), bucket, f[1], w, h, length))
    if agents is not None and len(out) < agents:
        raise ScenFormatError(f"{path}: {agents} agents asked for, the file has {len(out)}")
    return out


def scen_text(rows: list[ScenAgent]) -> str:
    lines = ["version 1"]
    for r in rows:
        lines.append("\t".join([str(r.bucket), r.map_file, str(r.width), str(r.height),
                                str(r.start[0]), str(r.start[1]), str(r.goal[0]),
                                str(r.goal[1]), f"{r.optimal_length:.8f}"]))
    return "\n".join(lines) + "\n"


def write_scen(path: str | Path, rows: list[ScenAgent]) -> None:
    write_text(path, scen_text(rows))


def positions(moves: list[Move], start: Cell, horizon: int) -> list[Cell]:
    """Where an agent is at every tick 0..horizon (it stays where its moves end)."""
    out: list[Cell] = []
    here = start
    for t0, x0, y0, t1, x1, y1 in moves:
        while len(out) <= t0:
            out.append(here)
        for t in range(t0 + 1, t1):
            out.append((x0, y0))  # a slow move shows at its origin until it arrives
        here = (x1, y1)
        if len(out) <= t1:
            out.append(here)
    while len(out) <= horizon:
        out.append(here)
    return out[:horizon + 1]


def visualizer_text(starts: list[Cell], moves: list[list[Move]]) -> str:
    horizon = max((m[-1][3] for m in moves if m), default=0)
    cols = [positions(m, s, horizon) for s, m in zip(starts, moves)]
    return "".join(f"{t}:" + "".join(f"({c[t][0]},{c[t][1]})," for c in cols) + "\n"
                   for t in range(horizon + 1))


def write_visualizer(path: str | Path, starts: list[Cell], moves: list[list[Move]]) -> None:
    write_text(path, visualizer_text(starts, moves))
