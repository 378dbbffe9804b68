"""`gcbha.report/1`: what a swarm run did, assembled from what each robot executed and what
the observer saw on the bus. Both fleets fill `RunFacts` (swarm/run.py)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcbha.planner.distance import Estimator, path_lengths
from gcbha.scenarios.formats import instance_to_dict, made_for
from gcbha.scenarios.model import Agent, Instance, Task

from gcbha.agents.allocators.reasons import unassigned_reasons
from gcbha.agents.executed import EventKind
from gcbha.agents.reach import Reach
from gcbha.agents.score import eq9

from gcbha.scenarios.sight import Sight
from gcbha.transport.radio import Radio
from gcbha.transport.radio import Reach as TransportReach

from .evidence import Track, judge

FORMAT = "gcbha.report/1"
# (what is said of a piece no robot committed to that some robot could have served alone)
NOT_WON = "not won: an eligible robot could serve it, but no auction gave it a place"


@dataclass
class RobotRecord:
    """One robot over the run: what each of its incarnations executed (moves, pickups and
    deliveries, committed routes: `agents.executed.Executed`), and its final view if alive."""

    agent: Agent
    alive: bool
    executed: list  # list[Executed], oldest incarnation first
    views: dict[int, int] | None = None


@dataclass
class RunFacts:
    records: list[RobotRecord]
    deliveries: dict[int, list[tuple[int, float]]]  # piece -> [(robot, time)] as observed
    pieces: dict[int, Task]
    estimator: Estimator
    end: float
    wall_s: float
    consensus_at: float | None = None
    faults: list[dict] = field(default_factory=list)
    transport: dict = field(default_factory=dict)  # message counters
    dropped: dict = field(default_factory=dict)  # malformed messages by reason
    rejected: dict = field(default_factory=dict)  # what the observer did not believe, by reason
    released: dict = field(default_factory=dict)  # order -> when it was first announced
    online: bool = False  # orders announced at their release times (swarm/arrivals.py)
    loop_lag: dict | None = None  # how late the robots' loops woke (swarm/lag.py)
    believes_dead: dict[int, list[int]] = field(default_factory=dict)  # per robot, at the end
    interrupted: str | None = None  # the signal that stopped the run early (SIGINT, SIGTERM)
    radio: str = "full"  # who heard whom (transport/radio.py)


def build_report(instance: Instance, facts: RunFacts, algorithm: str, scenario_name: str) -> dict:
    """The report; a delivery counts only when the robot's executed moves support it
    (`evidence`), and every claim or message the observer did not believe is counted by
    reason under `rejected`."""
    est, pieces, end = facts.estimator, facts.pieces, facts.end
    records = {r.agent.id: r for r in facts.records}
    actors = {rid: r.executed for rid, r in records.items()}
    routes, moves, predicted, actual = [], [], 0.0, 0
    holder: dict[int, int] = {}
    handed_by: dict[int, int] = {}  # piece -> the robot that handed it back
    kept = {}  # robot -> its route (what it committed, less what it gave back)
    for rid, acts in sorted(actors.items()):
        handed = {e.task for a in acts for e in a.of_kind(EventKind.HANDED_BACK)}
        handed_by.update({j: rid for j in handed})
        gave = handed | {e.task for a in acts for e in a.of_kind(EventKind.YIELDED)}
        kept[rid] = [p for a in acts for p in a.committed if p.task.id not in gave]
    legs = [(pos, p.pos, records[rid].agent.size) for rid, route in kept.items()
            for pos, p in zip([records[rid].agent.pos] + [q.pos for q in route], route)]
    lengths = iter(path_lengths(est, legs))
    for rid, acts in sorted(actors.items()):
        agent = records[rid].agent
        route = kept[rid]
        for p in route:
            holder[p.task.id] = rid
        length = 0.0
        for _ in route:
            length += next(lengths)
        predicted += length
        ms = [list(m) for a in acts for m in a.moves]
        actual += sum(1 for m in ms if (m[1], m[2]) != (m[4], m[5]))
        routes.append({"id": rid, "tasks": [{"id": p.task.id, "parent": p.task.root,
                                             "request": p.task.request}
                                            for p in route if p.kind == "pickup"],
                       "route": [{"task": p.task.id, "kind": p.kind, "pos": list(p.pos),
                                  "eta": round(p.eta, 3)} for p in route],
                       "predicted_length": length})
        moves.append({"id": rid, "size": agent.size, "speed": agent.speed, "moves": ms,
                      "start": list(agent.pos)})
    tick = next((a.tick for acts in actors.values() for a in acts if a.moves),
                1.0 / instance.max_speed)
    claims: dict[int, set[tuple[int, float]]] = {}  # piece -> (robot, time) claimed
    for j, got in facts.deliveries.items():
        claims.setdefault(j, set()).update(got)
    for rid, acts in actors.items():
        for e in (e for a in acts for e in a.of_kind(EventKind.DELIVERY)):
            claims.setdefault(e.task, set()).add((rid, float(e.t)))
    roster = {a.id: a for a in instance.agents}
    tracks = {rid: Track.of(roster[rid], roster[rid].pos, [m for a in acts for m in a.moves],
                            tick)
              for rid, acts in actors.items() if rid in roster}
    accepted, rejected = judge(claims, tracks, pieces, end)
    rejected.update(facts.rejected)
    picked: dict[tuple[int, int], list[float]] = {}  # (robot, piece) -> its pickup times
    for rid, acts in actors.items():
        for e in (e for a in acts for e in a.of_kind(EventKind.PICKUP)):
            picked.setdefault((rid, e.task), []).append(float(e.t))
    delivered, missed, open_ = [], [], []
    duplicates = []
    dead = {rid for rid, r in records.items() if not r.alive}
    never = [t for j, t in sorted(pieces.items())
             if not accepted.get(j) and t.t_end < end and holder.get(j) is None]
    why = dict(unassigned_reasons(instance, never, [], instance.params.capacity,
                                  reach=Reach(instance.grid), not_won=NOT_WON)) if never else {}
    for j, t in sorted(pieces.items()):
        got = accepted.get(j)
        if got:
            first = min(got, key=lambda e: e[1])
            pickup = max((p for p in picked.get((first[0], j), []) if p <= first[1] + 1e-9),
                         default=None)
            delivered.append({"task": t.root, "piece": j, "agent": first[0], "t": first[1],
                              "late": first[1] > t.t_end + 1e-9, "pickup": pickup})
            if len({a for a, _ in got}) > 1:
                duplicates.append({"task": t.root, "piece": j,
                                   "deliveries": [{"agent": a, "t": tt} for a, tt in got]})
        elif t.t_end < end:
            who = holder.get(j)
            abandoned = any(e.task == j for a in actors.get(who, [])
                            for e in a.of_kind(EventKind.ABANDONED))
            reason = ("its robot died before delivering" if who in dead else
                      "the planner found its robot no path to it before the deadline"
                      if abandoned else
                      "committed but not delivered before the deadline" if who is not None else
                      f"handed back by robot {handed_by[j]} (it would have been late); "
                      "nobody took it in time" if j in handed_by else why[t.root])
            missed.append({"task": t.root, "piece": j, "reason": reason})
        else:
            open_.append({"task": t.root, "piece": j,
                          "reason": f"the run was stopped by {facts.interrupted} before it was "
                                    "delivered" if facts.interrupted else
                                    "the run ended before it was delivered"})
    views = [{"agent": rid, "winners": {str(j): w for j, w in r.views.items()}}
             for rid, r in sorted(records.items()) if r.alive and r.views is not None]
    conflicts = count_conflicts(instance, moves, tick, end)
    score = 0.0
    for rid, acts in actors.items():
        events = [e for a in acts for e in a.events]
        picks = {e.task: e.t for e in events if e.kind == EventKind.PICKUP}
        for e in events:
            t = pieces.get(e.task)
            if e.kind == EventKind.DELIVERY and t is not None and e.t <= t.t_end \
                    and (rid, float(e.t)) in accepted.get(e.task, []):
                score += eq9(t, picks.get(e.task, e.t), e.t, instance.params.lam)
    return {
        "format": FORMAT,
        "made_for": made_for(instance),
        "instance": instance_to_dict(instance),
        "algorithm": algorithm,
        "scenario": scenario_name,
        "allocation": {"format": "gcbha.allocation/1", "algorithm": algorithm,
                       "estimator": est.name, "agents": routes, "unassigned": [],
                       "stats": {}},
        "plan": {"format": "gcbha.plan/1", "tick": tick, "agents": moves},
        "execution": {"delivered": delivered, "missed": missed, "open": open_,
                      "predicted_length": predicted, "actual_length": actual},
        "orders": {"mode": "online" if facts.online else "batch",
                   "released": {str(k): v for k, v in sorted(facts.released.items())}},
        "final_views": views,
        "radio": facts.radio,
        # the live robots that heard each other at the end, over any number of hops: Table
        # I can make only those agree
        "final_components": final_components(instance, facts.radio, moves,
                                             [v["agent"] for v in views]),
        # a run a signal stopped: what it delivered until then, the rest open
        "interrupted": facts.interrupted,
        "faults": facts.faults,
        "deaths": [f["error"] for f in facts.faults if f["event"] in ("died", "exited")],
        "cut_off": cut_off([v["agent"] for v in views], facts.believes_dead),
        "rejected": dict(rejected),
        "duplicates": duplicates,
        "stats": {"wall_s": facts.wall_s, "end_time": end,
                  "consensus_at": facts.consensus_at, **facts.transport,
                  "dropped": dict(facts.dropped), "conflicts": conflicts,
                  "total_score": score,
                  **({"loop_lag": facts.loop_lag} if facts.loop_lag else {})},
    }


def final_components(instance: Instance, radio: str, moves: list[dict], live: list[int]
                     ) -> list[list[int]]:
    """The live robots in groups that hear each other over hops where they stand at the end
    (with a radio that reaches everyone: one group)."""
    r = Radio.parse(radio)
    if r.full or not live:
        return [sorted(live)] if live else []
    where = {e["id"]: (e["moves"][-1][4:6] if e["moves"] else e["start"]) for e in moves}
    ids = sorted(live)
    xy = np.array([where[rid] for rid in ids], dtype=float)
    reach = TransportReach(r, None if r.shelves is None else Sight(instance.grid))
    return [[ids[n] for n in group] for group in reach.components(xy)]


def cut_off(live: list[int], believes_dead: dict[int, list[int]]) -> list[int]:
    """Live robots that every other live robot still believed dead at the end, by its latest
    state seen on the bus: the run ended with them cut off from the rest (a partition, or a
    lossy link stalled, for longer than dead-after), and their views cannot agree."""
    return [r for r in live
            if (others := [a for a in live if a != r and a in believes_dead])
            and all(r in believes_dead[a] for a in others)]


def count_conflicts(instance: Instance | None, moves: list[dict], tick: float,
                    end: float | None = None) -> int:
    """Pairs of robots whose footprints overlap at some tick of the moves they executed (a
    moving robot holds both footprints between its boundary ticks; between two moves it holds
    where it stands). With the run's `end` (time units), a robot also stands where its last
    move left it until then, or on its `start` if it never moved: a robot that died is an
    obstacle there for the rest of the run. A cell's tick is charged against the first robot
    (in the order of `moves`) that holds it: each other robot holding it makes a pair with
    that one. The holds are laid out as arrays (tick, x, y, entry) and grouped by a sort."""
    spans: list[tuple[int, int, int, int, int]] = []  # (since, until, x, y, entry): held
    sizes, rids = [], []
    for n, entry in enumerate(moves):
        sizes.append(entry["size"])
        rids.append(entry["id"])
        last = None  # where and since when it stands between two moves (a gap is a wait)
        for t0, x0, y0, t1, x1, y1 in entry["moves"]:
            t0, t1 = int(t0), int(t1)
            if last is not None:
                spans.append((last[0], t0, last[1], last[2], n))
            last = (t1, x1, y1)
            spans.append((t0, t1, x0, y0, n))
            spans.append((t0 + 1, t1, x1, y1, n))
        if entry["moves"]:
            _, _, _, t1, x1, y1 = entry["moves"][-1]
            last = (int(t1), x1, y1)
        elif "start" in entry:
            last = (0, *entry["start"])
        if last is not None:
            stop = last[0] + 1 if end is None else max(last[0] + 1, math.ceil(end / tick))
            spans.append((last[0], stop, last[1], last[2], n))
    if not spans:
        return 0
    a = np.array(spans, dtype=np.int64)
    a = a[a[:, 1] > a[:, 0]]
    length = a[:, 1] - a[:, 0]
    rows = np.repeat(np.arange(len(a)), length)
    t = a[rows, 0] + np.arange(len(rows)) - np.repeat(np.cumsum(length) - length, length)
    x, y, ent = a[rows, 2], a[rows, 3], a[rows, 4]
    k = np.asarray(sizes, dtype=np.int64)[ent]
    ts, xs, ys, es = [], [], [], []
    for dx in range(int(k.max(initial=1))):  # every cell of each footprint
        for dy in range(int(k.max(initial=1))):
            on = (dx < k) & (dy < k)
            ts.append(t[on])
            xs.append(x[on] + dx)
            ys.append(y[on] + dy)
            es.append(ent[on])
    t, x, y, ent = (np.concatenate(v) for v in (ts, xs, ys, es))
    order = np.lexsort((ent, y, x, t))  # by cell and tick, the first entry first
    t, x, y, ent = t[order], x[order], y[order], ent[order]
    new = np.ones(len(t), dtype=bool)
    new[1:] = (t[1:] != t[:-1]) | (x[1:] != x[:-1]) | (y[1:] != y[:-1])
    first = ent[new][np.cumsum(new) - 1]
    rid = np.asarray(rids, dtype=np.int64)
    r0, r1 = rid[first], rid[ent]
    clash = r0 != r1
    pairs = np.unique(np.stack([np.minimum(r0, r1)[clash], np.maximum(r0, r1)[clash]]), axis=1)
    return int(pairs.shape[1])
