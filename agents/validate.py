"""Allocation validator: checks a `gcbha.allocation/1` document against its instance.

It recomputes what the file claims (ETAs, Eq. 9 scores) with the estimator the file names, so
a wrong number is caught, not trusted.
"""
from __future__ import annotations

import math
from collections import defaultdict

from gcbha.planner.distance import make_estimator
from gcbha.scenarios.model import Instance, Task

from .allocation import piece_of, route_value
from .tasks import RoutePoint, route_times

TOL = 1e-6


def check_allocation(instance: Instance, doc: dict) -> list[str]:
    """Every violation found, as one-line messages; an empty list means valid."""
    problems: list[str] = []
    try:
        d = make_estimator(doc["estimator"], instance.grid, instance.layout)
    except (KeyError, ValueError) as exc:
        return [f"estimator: {exc}"]
    originals = {t.id: t for t in instance.tasks}
    seen: dict[int, int] = {}
    per_parent: dict[int, float] = defaultdict(float)
    agents = {a.id: a for a in instance.agents}
    capacity = instance.params.capacity
    total = 0.0
    for entry in doc.get("agents", []):
        aid = entry.get("id")
        agent = agents.get(aid)
        if agent is None:
            problems.append(f"agents[{aid}]: no such agent in the instance")
            continue
        pieces: dict[int, Task] = {}
        for t in entry.get("tasks", []):
            parent = originals.get(t["parent"])
            if parent is None:
                problems.append(f"agent {aid}: task {t['id']}: unknown parent {t['parent']}")
                continue
            if t["id"] in seen:
                problems.append(f"task {t['id']}: assigned to agents {seen[t['id']]} and {aid}")
            seen[t["id"]] = aid
            per_parent[t["parent"]] += t["request"]
            pieces[t["id"]] = piece_of(parent, t["id"], t["request"])
            if not agent.carries(parent.cargo):
                problems.append(f"agent {aid}: task {t['id']}: cargo {parent.cargo!r} "
                                "not carried")
        route = entry.get("route", [])
        points = []
        for n, p in enumerate(route):
            task = pieces.get(p["task"])
            if task is None:
                problems.append(f"agent {aid}: route[{n}]: task {p['task']} not in its tasks")
                continue
            want = task.pickup if p["kind"] == "pickup" else task.delivery
            if tuple(p["pos"]) != want:
                problems.append(f"agent {aid}: route[{n}]: {p['kind']} of task {task.id} "
                                f"at {p['pos']}, expected {list(want)}")
            points.append((task, p["kind"]))
        kinds: dict[int, list[str]] = defaultdict(list)
        for task, kind in points:
            kinds[task.id].append(kind)
        for tid in pieces:
            if kinds.get(tid) != ["pickup", "delivery"]:
                problems.append(f"agent {aid}: task {tid}: route visits {kinds.get(tid, [])}, "
                                "expected one pickup then one delivery")
        if problems:
            continue
        a = agent if capacity else type(agent)(agent.id, agent.pos, math.inf, agent.cargo,
                                                 agent.speed, agent.size)
        times = route_times(points, a, agent.pos, 0.0, d)
        if times is None:
            problems.append(f"agent {aid}: route breaks a time window or the capacity")
            continue
        for n, (p, t) in enumerate(zip(route, times)):
            if abs(p["eta"] - t) > 1e-3:
                problems.append(f"agent {aid}: route[{n}]: eta {p['eta']}, recomputed {t:.3f}")
        rp = [RoutePoint(task, kind, task.pickup if kind == "pickup" else task.delivery, t)
              for (task, kind), t in zip(points, times)]
        score = route_value(rp, instance.params.lam)
        total += score
        if abs(score - entry.get("score", math.nan)) > 1e-6 * max(1.0, abs(score)):
            problems.append(f"agent {aid}: score {entry.get('score')}, recomputed {score:.6f}")
    for parent, req in per_parent.items():
        if req > originals[parent].request + TOL:
            problems.append(f"task {parent}: pieces request {req}, more than "
                            f"{originals[parent].request}")
    unassigned = {u["task"] for u in doc.get("unassigned", [])}
    for t in instance.tasks:
        got = per_parent.get(t.id, 0.0)
        if got < t.request - TOL and t.id not in unassigned:
            problems.append(f"task {t.id}: only {got} of {t.request} assigned and not "
                            "reported unassigned")
    return problems
