"""The result every allocator returns, and its `gcbha.allocation/1` file form."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from gcbha.planner.distance import Estimator
from gcbha.scenarios.output import write_json
from gcbha.scenarios.allocfile import (  # noqa: F401 (the file form, read here too)
    FORMAT, allocation_doc_from_dict, load_allocation_dict)
from gcbha.scenarios.formats import made_for
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from .score import eq9
from .tasks import RoutePoint, route_times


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


# --- the file (gcbha.allocation/1; its document checks: scenarios/allocfile.py) -------------
def save_allocation(allocation: Allocation, path: str | Path, instance: Instance) -> None:
    """Write the file with `made_for` naming `instance`, so it is never read against another."""
    doc = allocation.to_dict()
    write_json(path, {"format": doc.pop("format"), "made_for": made_for(instance), **doc})
