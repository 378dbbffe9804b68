"""`gcbha.allocation/1`, the document an allocator writes and the planner reads: checked on
load. It holds each agent's route (stops with their task, kind, position and ETA) and the
pieces it carries; the allocation as objects, and its writing, are `agents.allocation`'s.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from .fields import Fields
from .formats import check_made_for
from .jsonio import read_json
from .limits import LIMITS
from .model import Instance

FORMAT = "gcbha.allocation/1"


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
    keep windows, capacities and their stated ETAs is `agents/validate.py`'s job."""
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
