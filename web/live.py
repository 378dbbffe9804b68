"""The live run as the page sees it, sans-IO: fed the messages the swarm's observer accepts
(states, deliveries, the paths robots take up) and its watch periods, it gives a whole
snapshot (for a browser that just connected) or a frame of what changed since the last one.
Time is the swarm's, taken from what it is told (the latest message or watch period); a
frame also carries the wall time it is made at, which the page is told of by its caller."""
from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections import Counter, deque

import numpy as np
from dataclasses import dataclass, field

from gcbha.agents.member import EXECUTING
from gcbha.agents.protocol import BID_ROW, State, bid_winners
from gcbha.scenarios.model import Instance, Task
from gcbha.transport.messages import Body, Message

from .links import Drops
from .scene import item_label, item_pieces, scene
from .states import PieceFacts, PieceState, piece_state, robot_state
from .tracks import Track

LAST_MESSAGES = 8  # a robot's last messages shown in its details
SERIES_EVERY = 1.0  # time units between two points of the plots
MAX_POINTS = 4000  # points of each plot kept
MAX_VIEW = 400  # rows of a robot's view of the winners shown


@dataclass
class Claims:
    """What one state of a robot says of itself."""

    mine: list[int]  # items it names itself the winner of
    final: list[int]  # of those, the ones it committed to


@dataclass
class RobotSeen:
    """What the bus told of one robot. Its latest state is kept as it came and read when
    the page draws (states come far more often than frames), its whole view of the winners
    only when someone asks for the robot's details."""

    rid: int
    start: tuple[int, int]
    state: State | None = None  # its latest state's body
    last: deque = field(default_factory=lambda: deque(maxlen=LAST_MESSAGES))  # (t, type, body)
    moves: list = field(default_factory=list)  # the path it took up last (plan_ack)
    tick: float = 1.0
    version: int = 0  # paths taken up so far (the page asks for a path by it)
    heard: int = 0  # its messages the observer accepted
    _track: Track | None = None
    _claims: tuple[dict | None, Claims] | None = None

    @property
    def track(self) -> Track:
        """Its path, indexed when first looked at (not on the run's side, as it comes)."""
        if self._track is None:
            self._track = Track(self.moves, self.tick, self.start)
        return self._track

    def took_up(self, moves: list, tick: float) -> None:
        self.moves, self.tick, self._track = moves, tick, None
        self.version += 1

    @property
    def status(self) -> str:
        return self.state.status if self.state is not None else "bidding"

    @property
    def carrying(self) -> list[int]:
        return list(self.state.carrying) if self.state is not None else []

    def claims(self) -> Claims:
        """Its latest state's claims, read once per state (and of its parts, the bids and
        the finals, only those that differ from the state read before: a state lists every
        final the robot knows of, and most states repeat the finals of the one before)."""
        if self._claims is None or self._claims[0] is not self.state:
            b, before = self.state, self._claims[0] if self._claims is not None else None
            if b is None:
                got = Claims([], [])
            else:
                old = self._claims[1] if before is not None else None
                if old is not None and b.bids == before.bids:
                    mine = old.mine
                else:
                    rows = np.frombuffer(b.bids, dtype=BID_ROW)
                    mine = rows["task"][rows["winner"] == self.rid].tolist()
                if old is not None and b.committed == before.committed:
                    final = old.final
                else:
                    final = [j for j, w in b.committed if w == self.rid]
                got = Claims(mine, final)
            self._claims = (b, got)
        return self._claims[1]


class LiveModel:
    """The page's state of a running swarm."""

    def __init__(self, instance: Instance, pieces: dict[int, Task], online: bool,
                 groups: dict[int, tuple[int, ...]] | None = None) -> None:
        self.pieces = pieces
        self.online = online
        self.groups = groups or {}  # Alg. 3 group id -> its pieces (`groups.group_members`)
        self.scene = scene(instance, pieces)
        self.robots = {a.id: RobotSeen(a.id, a.pos) for a in instance.agents}
        self.live: set[int] = set(self.robots)
        self.deliveries: dict[int, tuple[int, float]] = {}
        self.now = 0.0
        self.line: dict = {}
        self.consensus_at: float | None = None
        self.series: deque = deque(maxlen=MAX_POINTS)  # (t, on time, messages sent)
        self.over = False
        self.heard = 0  # messages the observer accepted
        self.drops: dict[int, Drops] = {}  # robot -> messages to it the links dropped
        self._drops_sent: dict[int, Drops] = {}
        self._inputs = 0  # inputs so far (messages, watch periods, drops, the end)
        self._framed = -1  # `_inputs` at the latest frame
        self.wall = 0.0  # wall seconds of the run at the latest frame
        self._robots_sent: dict[int, list] = {}
        self._pieces_sent: dict[int, list] = {}
        self._series_sent = -math.inf
        self._counts_sent: dict = {}
        self._paths_sent: dict[int, int] = {}  # robot -> the version of its path last sent
        self._piece_cache: dict[int, tuple[tuple, list]] = {}  # piece -> (its facts, its row)
        self._rows_of: tuple | None = None  # the facts of the latest piece rows, and them
        self._ends = sorted(t.t_end for t in pieces.values())  # (deadlines passed, by bisection)
        self._starts = sorted(t.t_start for t in pieces.values())

    # --- inputs -----------------------------------------------------------------------
    def on_message(self, msg: Message) -> None:
        r = self.robots.get(msg.src)
        if r is None:
            return
        t = float(msg.sent_at)
        self.now = max(self.now, t)
        self._inputs += 1
        self.heard += 1
        r.heard += 1
        b = msg.body
        if msg.type == "state":
            r.state = b
        elif msg.type == "delivery":
            if b.task in self.pieces:
                self.deliveries.setdefault(b.task, (msg.src, float(b.t)))
        elif msg.type == "plan_ack":
            r.took_up(b.moves, float(b.tick))
        else:
            return
        r.last.append((t, msg.type, b))

    def on_tick(self, now: float, line: dict, live: set[int],
                consensus_at: float | None) -> None:
        self.now = max(self.now, now)
        self._inputs += 1
        self.line, self.live, self.consensus_at = dict(line), set(live), consensus_at
        if not self.series or now - self.series[-1][0] >= SERIES_EVERY:
            self.series.append((round(now, 2), self.on_time(), int(line.get("sent", 0))))

    def on_drops(self, drops: dict[int, Drops]) -> None:
        """What the links dropped so far, per robot (`links.robot_drops`)."""
        self.drops = drops
        self._inputs += 1

    def end(self) -> None:
        self.over = True
        self._inputs += 1

    # --- what the page draws ----------------------------------------------------------
    def on_time(self) -> int:
        return sum(1 for j, (_, at) in self.deliveries.items() if at <= self.pieces[j].t_end
                   + 1e-9)

    def robot_rows(self) -> dict[int, list]:
        """id -> [x, y, state, path version, where in that path it is]."""
        out = {}
        for rid, r in self.robots.items():
            track = r.track
            x, y, moving = track.position(self.now)
            state = robot_state(rid in self.live, bool(r.carrying), r.status == EXECUTING,
                                moving)
            out[rid] = [round(x, 2), round(y, 2), state.value, r.version,
                        track.index(self.now)]
        return out

    def paths(self, versions: dict[int, int] | None = None) -> dict[int, list]:
        """id -> [version, cells] of each robot's path (with `versions`: of the robots whose
        path is not that version; a path is sent once, and each frame says where on it the
        robot is)."""
        return {rid: [r.version, r.track.cells] for rid, r in self.robots.items()
                if versions is None or versions.get(rid) != r.version}

    def piece_rows(self) -> dict[int, list]:
        """id -> [state, reason]. A piece is won by the live robot that names itself its
        winner (of two that do while bids still move, the lower id), committed when that
        robot committed to it."""
        finals: dict[int, int] = {}
        claims: dict[int, int] = {}
        carriers: dict[int, int] = {}
        for rid in sorted(self.live & self.robots.keys(), reverse=True):
            r = self.robots[rid]
            said = r.claims()
            for item in said.mine:
                for j in self.item_pieces(item):
                    claims[j] = rid
            for item in said.final:
                for j in self.item_pieces(item):
                    finals[j] = rid
            for j in r.carrying:
                carriers[j] = rid
        dead = set(self.robots) - self.live
        facts_of = (finals, claims, carriers, len(self.deliveries), dead,
                    bisect_left(self._ends, self.now),
                    bisect_right(self._starts, self.now + 1e-9) if self.online else 0)
        if self._rows_of is not None and self._rows_of[0] == facts_of:
            return self._rows_of[1]  # (no piece can have changed)
        out = {}
        for j, t in self.pieces.items():
            released = not self.online or t.t_start <= self.now + 1e-9
            winner = finals.get(j, claims.get(j))
            key = (released, winner, j in finals, carriers.get(j), self.deliveries.get(j),
                   t.t_end < self.now, winner in dead)
            known = self._piece_cache.get(j)
            if known is None or known[0] != key:  # (a row is worded once per change)
                facts = PieceFacts(0.0 if not self.online else t.t_start if released
                                   else None, winner, j in finals, carriers.get(j),
                                   self.deliveries.get(j))
                state, why = piece_state(t, self.now, facts, dead)
                known = self._piece_cache[j] = (key, [state.value, why])
            out[j] = known[1]
        self._rows_of = (facts_of, out)
        return out

    def item_pieces(self, item: int) -> tuple[int, ...] | list[int]:
        """The pieces an auction item stands for: every member of an Alg. 3 group."""
        members = self.groups.get(item)
        return members if members is not None else item_pieces(item, self.pieces)

    def counts(self, pieces: dict[int, list]) -> dict:
        states = Counter(s for s, _ in pieces.values())
        line = self.line
        return {"t": round(self.now, 2), "robots": len(self.live),
                "executing": line.get("executing", 0), "tasks": len(self.pieces),
                "committed": line.get("committed", 0), "delivered": len(self.deliveries),
                "on_time": states[PieceState.ON_TIME.value], "late": states[PieceState.LATE.value],
                "missed": states[PieceState.MISSED.value], "sent": line.get("sent", 0),
                "lost": line.get("lost", 0), "heard": self.heard,
                "consensus_at": self.consensus_at, "over": self.over}

    def snapshot(self) -> dict:
        """Everything, for a browser that just connected (or fell behind)."""
        robots, pieces = self.robot_rows(), self.piece_rows()
        return {"kind": "snapshot", "wall": round(self.wall, 2), "robots": robots,
                "pieces": pieces, "paths": self.paths(), "counts": self.counts(pieces),
                "series": [list(p) for p in self.series], "links": self.links()}

    def links(self, sent: dict[int, Drops] | None = None) -> dict[int, list[int]]:
        """robot -> [lost, partitioned, out of range] of the messages to it the links dropped
        (with `sent`: of the robots whose counts are not those)."""
        return {rid: list(d) for rid, d in self.drops.items()
                if sent is None or sent.get(rid) != d}

    def frame(self, wall: float) -> dict:
        """What changed since the last frame, made at `wall` (seconds of the run's wall
        time). A frame goes out on every beat of the server's clock even when nothing drawn
        changed: on the virtual clock the swarm's time stands still while its robots
        compute, and the page shows by the wall time and the messages heard that the run
        goes on and how fast its clock runs. With no input since the last frame nothing
        drawn can have changed, and nothing is looked at again."""
        self.wall = max(self.wall, wall)
        if self._inputs == self._framed:
            return {"kind": "delta", "wall": round(self.wall, 2)}
        self._framed = self._inputs
        robots, pieces = self.robot_rows(), self.piece_rows()
        counts = self.counts(pieces)
        out: dict = {"kind": "delta", "wall": round(self.wall, 2)}
        moved = {k: v for k, v in robots.items() if self._robots_sent.get(k) != v}
        changed = {k: v for k, v in pieces.items() if self._pieces_sent.get(k) != v}
        points = [list(p) for p in self.series if p[0] > self._series_sent]
        if moved:
            out["robots"] = moved
        paths = self.paths(self._paths_sent)
        if paths:
            out["paths"] = paths
            self._paths_sent.update({rid: v for rid, (v, _) in paths.items()})
        if changed:
            out["pieces"] = changed
        links = self.links(self._drops_sent)
        if links:
            out["links"] = links
            self._drops_sent.update({rid: self.drops[rid] for rid in links})
        if points:
            out["series"] = points
            self._series_sent = points[-1][0]
        if counts != self._counts_sent:
            out["counts"] = counts
        self._robots_sent.update(moved)
        self._pieces_sent.update(changed)
        self._counts_sent = counts
        return out

    def detail(self, rid: int) -> dict | None:
        """A robot's bundle (the items its latest state names it the winner of), the finals
        it holds, what it carries, the messages to it the links dropped, how many of its
        messages were heard, its view of the winners and its last messages."""
        r = self.robots.get(rid)
        if r is None:
            return None
        view = sorted(bid_winners(r.state).items()) if r.state is not None else []
        said = r.claims()
        return {"kind": "robot", "id": rid, "status": r.status, "alive": rid in self.live,
                "bundle": [item_label(j, self.pieces) for j in sorted(said.mine)],
                "final": [item_label(j, self.pieces) for j in sorted(said.final)],
                "carrying": [item_label(j, self.pieces) for j in r.carrying],
                "dropped": list(self.drops.get(rid, (0, 0, 0))), "heard": r.heard,
                "winners": [[item_label(j, self.pieces), w] for j, w in view[:MAX_VIEW]],
                "winners_total": len(view),
                "messages": [[round(t, 2), kind, _said(rid, kind, b)] for t, kind, b in r.last]}


def _said(rid: int, kind: str, b: Body) -> str:
    """One line of what a robot's message said."""
    if kind == "state":
        rows = np.frombuffer(b.bids, dtype=BID_ROW)
        final = sum(1 for _, w in b.committed if w == rid)
        return (f"{b.status}, names itself winner of {int((rows['winner'] == rid).sum())}, "
                f"committed to {final}")
    if kind == "delivery":
        return f"delivered piece {b.task} at t={float(b.t):.1f}"
    return f"took up a path of {len(b.moves)} moves"
