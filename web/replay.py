"""A finished run as the page sees it, sans-IO: read from a `gcbha.report/1` file, it gives
the snapshot at any time of the run (the page's time slider), by the same rules as the live
view (`states`)."""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

from gcbha.scenarios.formats import instance_from_dict
from gcbha.scenarios.jsonio import InputFileError, read_json
from gcbha.scenarios.model import Instance, Task
from gcbha.swarm.report import FORMAT
from gcbha.swarm.run import real_tasks

from .scene import item_label, scene
from .states import PieceFacts, PieceState, piece_state, robot_state
from .tracks import Track


class ReportError(ValueError):
    """A file that is not a report the page can show; `str()` is one line naming it."""


@dataclass(frozen=True)
class Delivered:
    robot: int
    t: float
    pickup: float | None


class ReplayModel:
    """The page's state of a finished run at any time."""

    def __init__(self, report: dict, source: str = "report") -> None:
        self.source = source
        try:
            self._read(report)
        except InputFileError as exc:
            raise ReportError(str(exc)) from None
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            raise ReportError(f"{source}: {self._at}: not a {FORMAT} report "
                              f"({type(exc).__name__}: {exc})") from None

    def _read(self, data: Any) -> None:
        self._at = "format"
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise ReportError(f"{self.source}: format: expected {FORMAT}, got {got!r}")
        self._at = "instance"
        self.instance: Instance = instance_from_dict(data["instance"], f"{self.source}: instance")
        self.pieces: dict[int, Task] = {t.id: t for t in real_tasks(self.instance)}
        self.scene = scene(self.instance, self.pieces)
        self._at = "plan"
        plan = data["plan"]
        self.tick = _finite(plan["tick"], positive=True)
        ids = {a.id for a in self.instance.agents}
        moves: dict[int, list[tuple]] = {a.id: [] for a in self.instance.agents}
        for entry in plan["agents"]:
            rid = int(entry["id"])
            if rid not in ids:
                raise ValueError(f"robot {rid} is not in the instance")
            ms = [tuple(_finite(v) for v in m) for m in entry["moves"]]
            if any(len(m) != 6 for m in ms):
                raise ValueError(f"robot {rid}: a move is not (t0, x0, y0, t1, x1, y1)")
            moves[rid] = sorted(ms)
        self.tracks = {a.id: Track(moves[a.id], self.tick, a.pos) for a in self.instance.agents}
        self._at = "execution"
        ex = data["execution"]
        self.delivered = {int(d["piece"]): Delivered(int(d["agent"]), _finite(d["t"]),
                                                     None if d.get("pickup") is None
                                                     else _finite(d["pickup"]))
                          for d in ex["delivered"]}
        self.missed = {int(m["piece"]): str(m["reason"]) for m in ex["missed"]}
        self._at = "allocation"
        self.holder: dict[int, int] = {}
        self.routes: dict[int, list[int]] = {}
        for a in data["allocation"]["agents"]:
            self.routes[int(a["id"])] = [int(t["id"]) for t in a["tasks"]]
            for j in self.routes[int(a["id"])]:
                self.holder[j] = int(a["id"])
        self._at = "orders"
        self.released = {int(k): _finite(v) for k, v in data["orders"]["released"].items()}
        self._at = "final_views"
        self.views = {int(v["agent"]): {int(j): int(w) for j, w in v["winners"].items()}
                      for v in data["final_views"]}
        self._at = "faults"
        self.downs: dict[int, list[tuple[float, bool]]] = {}  # robot -> (t, alive after)
        for f in data["faults"]:
            if f.get("event") in ("crash", "died", "exited", "restart") and "robot" in f:
                self.downs.setdefault(int(f["robot"]), []).append(
                    (_finite(f["t"]), f["event"] == "restart"))
        self._at = "stats"
        stats = data["stats"]
        self.end = _finite(stats["end_time"])
        c = stats.get("consensus_at")
        self.consensus_at = None if c is None else _finite(c)
        self.sent = int(stats.get("sent", 0))
        self.algorithm = str(data.get("algorithm", ""))

    # --- at a time --------------------------------------------------------------------
    def alive(self, rid: int, t: float) -> bool:
        up = True
        for at, after in sorted(self.downs.get(rid, [])):
            if at <= t:
                up = after
        return up

    def robot_rows(self, t: float) -> dict[int, list]:
        out = {}
        carriers = {d.robot for d in self.delivered.values()
                    if d.pickup is not None and d.pickup <= t < d.t}
        for a in self.instance.agents:
            track = self.tracks[a.id]
            x, y, moving = track.position(t)
            span = track.span()
            executing = span is not None and span[0] <= t < span[1]
            state = robot_state(self.alive(a.id, t), a.id in carriers, executing, moving)
            out[a.id] = [round(x, 2), round(y, 2), state.value, 0, track.index(t)]
        return out

    def piece_rows(self, t: float) -> dict[int, list]:
        dead = {a.id for a in self.instance.agents if not self.alive(a.id, t)}
        settled = self.consensus_at if self.consensus_at is not None else 0.0
        out = {}
        for j, task in self.pieces.items():
            rel = self.released.get(task.root, 0.0)
            d = self.delivered.get(j)
            holder = self.holder.get(j) if t >= settled else None
            facts = PieceFacts(rel if rel <= t + 1e-9 else None, holder, holder is not None,
                               d.robot if d and d.pickup is not None and d.pickup <= t < d.t
                               else None, (d.robot, d.t) if d and d.t <= t else None,
                               self.missed.get(j))
            state, why = piece_state(task, t, facts, dead)
            out[j] = [state.value, why]
        return out

    def paths(self) -> dict[int, list]:
        """id -> [0, cells]: each robot's path over the whole run (sent once)."""
        return {rid: [0, track.cells] for rid, track in self.tracks.items()}

    def series(self) -> list[list]:
        """(t, on time so far, messages: not recorded in a report)."""
        times = sorted(d.t for j, d in self.delivered.items()
                       if d.t <= self.pieces[j].t_end + 1e-9)
        return [[0.0, 0, None]] + [[round(at, 2), n + 1, None] for n, at in enumerate(times)] \
            + [[round(self.end, 2), len(times), None]]

    def snapshot(self, t: float) -> dict:
        t = min(max(0.0, t), self.end)
        robots, pieces = self.robot_rows(t), self.piece_rows(t)
        states = Counter(s for s, _ in pieces.values())
        counts = {"t": round(t, 2), "robots": sum(r[2] != "dead" for r in robots.values()),
                  "executing": sum(r[2] in ("committed", "carrying", "waiting")
                                   for r in robots.values()),
                  "tasks": len(self.pieces),
                  "committed": sum(1 for j in self.holder if t >= (self.consensus_at or 0.0)),
                  "delivered": states[PieceState.ON_TIME.value] + states[PieceState.LATE.value],
                  "on_time": states[PieceState.ON_TIME.value],
                  "late": states[PieceState.LATE.value],
                  "missed": states[PieceState.MISSED.value], "sent": self.sent, "lost": None,
                  "consensus_at": self.consensus_at, "over": t >= self.end}
        return {"kind": "snapshot", "robots": robots, "pieces": pieces, "counts": counts,
                "series": self.series()}

    def detail(self, rid: int, t: float) -> dict | None:
        if rid not in self.tracks:
            return None
        view = sorted(self.views.get(rid, {}).items())
        route = self.routes.get(rid, [])
        return {"kind": "robot", "id": rid, "status": "report", "alive": self.alive(rid, t),
                "bundle": [item_label(j, self.pieces) for j in route],
                "final": [item_label(j, self.pieces) for j in route],
                "carrying": [item_label(j, self.pieces) for j, d in self.delivered.items()
                             if d.robot == rid and d.pickup is not None and d.pickup <= t < d.t],
                "winners": [[item_label(j, self.pieces), w] for j, w in view[:400]],
                "winners_total": len(view), "dropped": None, "heard": None,
                "messages": [[None, "-", "a report does not record messages"]]}


def _finite(v: Any, positive: bool = False) -> float:
    x = float(v)
    if not math.isfinite(x) or (positive and x <= 0):
        raise ValueError(f"{v!r} is not a finite{' positive' if positive else ''} number")
    return x


def load_report(path: str) -> ReplayModel:
    """Read and check a report file (`ReportError`, one line, when it is not one)."""
    try:
        data = read_json(path)
    except InputFileError as exc:
        raise ReportError(str(exc)) from None
    return ReplayModel(data, str(path))
