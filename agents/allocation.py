"""The result every allocator returns, and its `gcbha.allocation/1` file form."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcbha.planner.distance import Estimator
from gcbha.scenarios.fields import Fields
from gcbha.scenarios.output import write_json
from gcbha.scenarios.formats import check_made_for, made_for
from gcbha.scenarios.jsonio import read_json
from gcbha.scenarios.limits import LIMITS
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from .score import eq9
from .tasks import RoutePoint, route_times

FORMAT = "gcbha.allocation/1"


@dataclass
class AgentRoute:
    """One agent's share: its real tasks (pieces carry `parent`) and the ordered route."""

    id: int
    tasks: list[Task] = field(default_factory=list)
    route: list[RoutePoint] = field(default_factory=list)
    predicted_length: float = 0.0
    score: float = 0.0


@dataclass
class Allocation:
    algorithm: str
    estimator: str
    agents: list[AgentRoute]
    unassigned: list[tuple[int, str]] = field(default_factory=list)  # (parent id, reason)
    stats: dict = field(default_factory=dict)

    @property
    def total_score(self) -> float:
        return sum(a.score for a in self.agents)

    def route_of(self, agent_id: int) -> AgentRoute:
        return next(a for a in self.agents if a.id == agent_id)

    def to_dict(self) -> dict:
        return {
            "format": FORMAT,
            "algorithm": self.algorithm,
            "estimator": self.estimator,
            "agents": [{
                "id": a.id,
                "tasks": [{"id": t.id, "parent": t.root, "request": t.request} for t in a.tasks],
                "route": [{"task": p.task.id, "kind": p.kind, "pos": list(p.pos),
                           "eta": round(p.eta, 6)} for p in a.route],
                "predicted_length": a.predicted_length,
                "score": a.score,
            } for a in self.agents],
            "unassigned": [{"task": t, "reason": r} for t, r in self.unassigned],
            "stats": {**self.stats, "total_score": self.total_score},
        }

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())


def route_length(start: Cell, route: list[RoutePoint], agent: Agent, d: Estimator) -> float:
    total, pos = 0.0, start
    for p in route:
        total += d(pos, p.pos, agent.size)
        pos = p.pos
    return total


def route_value(route: list[RoutePoint], lam: float) -> float:
    """Σ Eq. 9 over the tasks of a route, with pickup and delivery times taken from its ETAs."""
    pick = {p.task.id: p.eta for p in route if p.kind == "pickup"}
    return sum(eq9(p.task, pick[p.task.id], p.eta, lam) for p in route if p.kind == "delivery")


def finish_route(agent: Agent, route: list[RoutePoint], instance: Instance,
                 d: Estimator) -> AgentRoute:
    """Fill in the figures of an agent's route from the route itself."""
    tasks = [p.task for p in route if p.kind == "pickup"]
    return AgentRoute(agent.id, tasks, route, route_length(agent.pos, route, agent, d),
                      route_value(route, instance.params.lam))


def retime(agent: Agent, points: list[tuple[Task, str]], d: Estimator,
           capacity: bool = True) -> list[RoutePoint] | None:
    """ETAs of a fixed visiting order from the agent's start at time 0 (None if infeasible)."""
    a = agent if capacity else Agent(agent.id, agent.pos, math.inf, agent.cargo, agent.speed,
                                     agent.size)
    times = route_times(points, a, agent.pos, 0.0, d)
    if times is None:
        return None
    return [RoutePoint(t, k, t.pickup if k == "pickup" else t.delivery, eta)
            for (t, k), eta in zip(points, times)]


def piece_of(parent: Task, piece_id: int, request: float) -> Task:
    """A file's task entry as a Task: the order itself, or a piece of it (value pro rata)."""
    if piece_id == parent.id:
        return parent
    return Task(piece_id, parent.pickup, parent.delivery, parent.t_start, parent.t_end, request,
                parent.cargo, parent.value * request / parent.request, parent.id)


def allocation_from_dict(instance: Instance, doc: dict) -> Allocation:
    """A checked `gcbha.allocation/1` document (see `validate.check_allocation`) as an
    Allocation, its ETAs and scores as the file states them."""
    orders = {t.id: t for t in instance.tasks}
    agents = []
    for entry in doc["agents"]:
        pieces = {t["id"]: piece_of(orders[t["parent"]], t["id"], t["request"])
                  for t in entry["tasks"]}
        route = [RoutePoint(pieces[p["task"]], p["kind"], tuple(p["pos"]), float(p["eta"]))
                 for p in entry["route"]]
        agents.append(AgentRoute(entry["id"], list(pieces.values()), route,
                                 float(entry.get("predicted_length", 0.0)),
                                 float(entry.get("score", 0.0))))
    return Allocation(doc.get("algorithm", "?"), doc.get("estimator", "exact"), agents,
                      [(u["task"], u["reason"]) for u in doc.get("unassigned", [])],
                      dict(doc.get("stats", {})))


# --- the file -> document checks (gcbha.allocation/1) ---------------------------------------
def save_allocation(allocation: Allocation, path: str | Path, instance: Instance) -> None:
    """Write the file with `made_for` naming `instance`, so it is never read against another."""
    doc = allocation.to_dict()
    write_json(path, {"format": doc.pop("format"), "made_for": made_for(instance), **doc})


def load_allocation_dict(path: str | Path, instance: Instance | None = None,
                         instance_source: str = "the instance") -> dict:
    """The file as a checked document with its defaults filled in (see
    `allocation_doc_from_dict`); raises `InputFileError` with one line naming file and field."""
    return allocation_doc_from_dict(read_json(path), str(path), instance, instance_source)


def allocation_doc_from_dict(data: Any, source: str = "<allocation>",
                             instance: Instance | None = None,
                             instance_source: str = "the instance") -> dict:
    """Every known field type-checked and bounded (ids, positions, finite ETAs); fields the
    program does not know are kept and ignored. Defaults: a task's `parent` is itself, its
    `request` its order's; `tasks`, `route`, `unassigned` and `stats` empty.

    With `instance`: a file made for another instance, an agent or order the instance does not
    have, and a route stop of a task the agent does not hold are refused. Whether the routes
    keep windows, capacities and their stated ETAs is the validator's (`validate.py`) job."""
    f = Fields(source)
    doc = f.obj(f.tagged(data, FORMAT), "", required=("format", "agents"), open_=True)
    check_made_for(doc, instance, source, instance_source)
    for key in ("algorithm", "estimator"):
        if key in doc:
            f.text(doc[key], key)
    agents = {a.id: a for a in instance.agents} if instance is not None else None
    orders = {t.id: t for t in instance.tasks} if instance is not None else None
    out_agents, seen = [], set()
    for i, entry in enumerate(f.array(doc["agents"], "agents", maximum=LIMITS.max_agents)):
        at = f"agents[{i}]"
        a = f.obj(entry, at, required=("id",), open_=True)
        aid = f.ident(a["id"], f"{at}.id")
        if aid in seen:
            raise f.fail(f"{at}.id", f"agent {aid} appears twice")
        seen.add(aid)
        if agents is not None and aid not in agents:
            raise f.fail(f"{at}.id", f"agent {aid} is not an agent of {instance_source}")
        route = []
        for j, p in enumerate(f.array(a.get("route", []), f"{at}.route",
                                      maximum=2 * LIMITS.max_pieces)):
            rt = f"{at}.route[{j}]"
            p = f.obj(p, rt, required=("task", "kind", "pos", "eta"), open_=True)
            task = f.integer(p["task"], f"{rt}.task", minimum=0, maximum=LIMITS.max_piece_id)
            if p["kind"] not in ("pickup", "delivery"):
                raise f.fail(f"{rt}.kind", f"expected \"pickup\" or \"delivery\", "
                                           f"got {f.show(p['kind'])}")
            pos = f.array(p["pos"], f"{rt}.pos")
            if len(pos) != 2:
                raise f.fail(f"{rt}.pos", f"expected [x, y], got {len(pos)} numbers")
            xy = [f.integer(v, f"{rt}.pos[{k}]", minimum=0, maximum=LIMITS.max_side - 1)
                  for k, v in enumerate(pos)]
            if instance is not None and not instance.grid.in_bounds((xy[0], xy[1])):
                raise f.fail(f"{rt}.pos", f"({xy[0]}, {xy[1]}) is off the "
                                          f"{instance.grid.width}x{instance.grid.height} map")
            eta = f.number(p["eta"], f"{rt}.eta", minimum=0.0, maximum=LIMITS.max_time)
            route.append({**p, "task": task, "pos": xy, "eta": eta})
        tasks = []
        listed = a.get("tasks")
        if listed is None and orders is not None:  # default: the orders its route visits
            listed = [{"id": t} for t in dict.fromkeys(p["task"] for p in route)]
        for j, t in enumerate(f.array(listed or [], f"{at}.tasks", maximum=LIMITS.max_pieces)):
            tt = f"{at}.tasks[{j}]"
            t = f.obj(t, tt, required=("id",), open_=True)
            tid = f.integer(t["id"], f"{tt}.id", minimum=0, maximum=LIMITS.max_piece_id)
            parent = f.ident(t.get("parent", tid), f"{tt}.parent" if "parent" in t else
                             f"{tt}.id (its own order: no parent given)")
            if orders is not None and parent not in orders:
                field = "parent" if "parent" in t else "id"
                raise f.fail(f"{tt}.{field}", f"task {parent} is not a task of {instance_source}")
            if "request" in t:
                request = f.number(t["request"], f"{tt}.request", positive=True,
                                   maximum=LIMITS.max_request)
            elif orders is not None:
                request = orders[parent].request
            else:
                raise f.fail(f"{tt}.request", "missing")
            tasks.append({**t, "id": tid, "parent": parent, "request": request})
        held = {t["id"] for t in tasks}
        for j, p in enumerate(route):
            if p["task"] not in held and listed is not None:
                raise f.fail(f"{at}.route[{j}].task",
                             f"task {p['task']} is not among agent {aid}'s tasks")
        clean = {**a, "id": aid, "tasks": tasks, "route": route}
        for key in ("predicted_length", "score"):
            if key in a:
                clean[key] = f.number(a[key], f"{at}.{key}")
        out_agents.append(clean)
    unassigned = []
    for j, u in enumerate(f.array(doc.get("unassigned", []), "unassigned",
                                  maximum=LIMITS.max_pieces)):
        u = f.obj(u, f"unassigned[{j}]", required=("task",), open_=True)
        tid = f.ident(u["task"], f"unassigned[{j}].task")
        if orders is not None and tid not in orders:
            raise f.fail(f"unassigned[{j}].task", f"task {tid} is not a task of {instance_source}")
        reason = f.text(u.get("reason", "not stated"), f"unassigned[{j}].reason", empty=True)
        unassigned.append({**u, "task": tid, "reason": reason})
    stats = f.obj(doc.get("stats", {}), "stats", open_=True)
    return {**doc, "agents": out_agents, "unassigned": unassigned, "stats": stats}
