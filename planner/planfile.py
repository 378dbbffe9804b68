"""`gcbha.plan/1`: the JSON form of a `Plan`, checked completely on load.

    {"format": "gcbha.plan/1",
     "made_for": {"fingerprint": "...", "generator": {...}},  # the instance it plans
     "tick": 0.5,                                       # time units per tick
     "solver": "dsfc-hcbs", "requested": "dsfc-hcbs", "status": "optimal",
     "cost": 123, "lower_bound": 123,                   # sum of costs, in ticks
     "fallback": null,                                  # why the requested solver was not used
     "stats": {"nodes", "generated", "replans", "runtime_s", ...},
     "agents": [{"id": 0, "cost": 17, "arrivals": [9, 17],
                 "moves": [[t_depart, x0, y0, t_arrive, x1, y1], ...]}]}

A wait is a move to the same cell; positions are footprint anchors (top-left cells). Only
`format`, `tick` and `agents[i].id`/`moves` are required; docs/formats.md has every field.
"""
from __future__ import annotations

from pathlib import Path as FsPath
from typing import Any

from gcbha.scenarios.output import write_json
from gcbha.scenarios.formats import check_made_for, made_for
from gcbha.scenarios.jsonio import InputFileError, read_json
from gcbha.scenarios.limits import LIMITS
from gcbha.scenarios.model import Instance
from gcbha.scenarios.fields import Fields

from .plan import AgentPlan, Plan

FORMAT = "gcbha.plan/1"
_TOP = ("format", "made_for", "tick", "solver", "requested", "status", "cost", "lower_bound",
        "fallback", "stats", "agents")
_AGENT = ("id", "cost", "arrivals", "moves")
_COUNTERS = ("nodes", "generated", "replans")


class PlanFormatError(InputFileError):
    """A plan file that cannot be used; the message is one line: `file: field: reason`."""


def plan_to_dict(plan: Plan, instance: Instance | None = None) -> dict[str, Any]:
    """The file form; with `instance`, it names the instance it was planned on."""
    head: dict[str, Any] = {"format": FORMAT}
    if instance is not None:
        head["made_for"] = made_for(instance)
    return {
        **head,
        "tick": plan.tick,
        "solver": plan.solver,
        "requested": plan.requested,
        "status": plan.status,
        "cost": plan.soc,
        "lower_bound": plan.lower_bound,
        "fallback": plan.fallback,
        "stats": {"nodes": plan.nodes, "generated": plan.generated, "replans": plan.replans,
                  "runtime_s": round(plan.runtime_s, 6), **plan.stats},
        "agents": [{"id": a.id, "cost": a.cost, "arrivals": list(a.arrivals),
                    "moves": [list(m) for m in a.moves]} for a in plan.agents],
    }


def write_plan(path: str | FsPath, plan: Plan, instance: Instance | None = None) -> None:
    write_json(path, plan_to_dict(plan, instance))


def plan_from_dict(data: Any, src: str = "<plan>", instance: Instance | None = None,
                   instance_source: str = "the instance") -> Plan:
    """Check `data` completely and build the plan. With `instance`, a plan made for another
    instance, or naming an agent the instance does not have, is refused too."""
    f = Fields(src, PlanFormatError)
    doc = f.obj(f.tagged(data, FORMAT), "", required=("format", "tick", "agents"), optional=_TOP)
    try:
        check_made_for(doc, instance, src, instance_source)
    except InputFileError as exc:
        raise PlanFormatError(exc.source, exc.field, exc.reason) from None
    tick = f.number(doc["tick"], "tick", positive=True, maximum=LIMITS.max_time)
    known = None if instance is None else {a.id for a in instance.agents}
    out = []
    seen: set[int] = set()
    for i, a in enumerate(f.array(doc["agents"], "agents", maximum=LIMITS.max_agents)):
        at = f"agents[{i}]"
        entry = f.obj(a, at, required=("id", "moves"), optional=_AGENT)
        aid = f.ident(entry["id"], f"{at}.id")
        if aid in seen:
            raise f.fail(f"{at}.id", f"agent {aid} appears twice")
        if known is not None and aid not in known:
            raise f.fail(f"{at}.id", f"agent {aid} is not an agent of {instance_source}")
        seen.add(aid)
        moves = []
        for j, m in enumerate(f.array(entry["moves"], f"{at}.moves")):
            where = f"{at}.moves[{j}]"
            row = f.array(m, where)
            if len(row) != 6:
                raise f.fail(where, "expected [t_depart, x0, y0, t_arrive, x1, y1], got "
                                    f"{len(row)} numbers")
            move = tuple(f.integer(v, f"{where}[{k}]", minimum=0, maximum=LIMITS.max_id)
                         for k, v in enumerate(row))
            if move[3] < move[0]:
                raise f.fail(where, f"arrives at tick {move[3]}, before it departs at {move[0]}")
            moves.append(move)
        arrivals = [f.integer(v, f"{at}.arrivals[{k}]", minimum=0, maximum=LIMITS.max_id)
                    for k, v in enumerate(f.array(entry.get("arrivals", []), f"{at}.arrivals"))]
        cost = f.integer(entry.get("cost", 0), f"{at}.cost", minimum=0, maximum=LIMITS.max_id)
        out.append(AgentPlan(aid, moves, arrivals, cost))
    stats = f.obj(doc.get("stats", {}), "stats", open_=True)
    counters = {k: f.integer(stats.get(k, 0), f"stats.{k}", minimum=0) for k in _COUNTERS}
    runtime = f.number(stats.get("runtime_s", 0.0), "stats.runtime_s", minimum=0.0)
    lb = doc.get("lower_bound")
    solver = f.text(doc.get("solver", ""), "solver", empty=True)
    fallback = doc.get("fallback")
    return Plan(agents=out, tick=tick, solver=solver,
                requested=f.text(doc.get("requested", solver), "requested", empty=True),
                status=f.text(doc.get("status", ""), "status", empty=True),
                soc=f.integer(doc.get("cost", sum(a.cost for a in out)), "cost", minimum=0),
                lower_bound=None if lb is None else f.integer(lb, "lower_bound", minimum=0),
                nodes=counters["nodes"], generated=counters["generated"],
                replans=counters["replans"], runtime_s=runtime,
                fallback=None if fallback is None else f.text(fallback, "fallback", empty=True),
                stats={k: v for k, v in stats.items() if k not in (*_COUNTERS, "runtime_s")})


def read_plan(path: str | FsPath, instance: Instance | None = None,
              instance_source: str = "the instance") -> Plan:
    """Read and check a plan file (see `plan_from_dict` for what `instance` adds)."""
    try:
        data = read_json(path)
    except InputFileError as exc:
        raise PlanFormatError(exc.source, exc.field, exc.reason) from None
    return plan_from_dict(data, str(path), instance, instance_source)
