"""`gcbha.instance/1`: the JSON form of an `Instance`, its fingerprint, and its validation on load.

A file is checked completely before anything uses it, so that a bad file is refused with one line
`file: field: reason` (field paths like `tasks[3].pickup`) instead of failing deep inside an
allocator. Unknown fields are refused too: a misspelt key would otherwise be silently ignored.
Every optional field has its default, and every number its bound (`limits.LIMITS`).
docs/formats.md describes each field; in short::

    {"format": "gcbha.instance/1"?, "fingerprint": "64 hex digits"?, "generator": {...}?,
     "map": {"grid": ["..@.", ...], "width"?, "height"?, "layout": {Layout fields}?},
     "agents": [{"id", "pos": [x, y], "capacity"?, "cargo": [str]?, "speed"?, "size"?}],
     "tasks": [{"id", "pickup", "delivery", "t_start"?, "t_end", "request", "cargo"?, "value"?,
                "parent": int | null ?}],
     "params": {"lambda"?, "request_group"?, "capacity": bool ?}?}

Files made for an instance (allocation, plan, report) name it by `made_for` (`made_for()`,
`check_made_for()`).
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from .output import write_json
from .fields import Fields, kind, show
from .grid import Cell, GridMap
from .jsonio import InputFileError, canonical_json, read_json
from .limits import LIMITS
from .model import GENERAL, Agent, Instance, Params, Task, default_value
from .warehouse import Layout

KIND = "gcbha.instance"
VERSION = 1
FORMAT = f"{KIND}/{VERSION}"

_TOP_FIELDS = ("format", "fingerprint", "generator", "map", "agents", "tasks", "params")
_AGENT_FIELDS = ("id", "pos", "capacity", "cargo", "speed", "size")
_TASK_FIELDS = ("id", "pickup", "delivery", "t_start", "t_end", "request", "cargo", "value",
                "parent")
_PARAM_FIELDS = ("lambda", "request_group", "capacity")
_LAYOUT_FIELDS = tuple(f.name for f in fields(Layout))
AGENT = Agent(id=0, pos=(0, 0))  # the defaults of an agent's optional fields
PARAMS = Params()


class FormatError(InputFileError):
    """A file that is not a valid instance; `str()` is exactly one line `file: field: reason`."""


# --- writing --------------------------------------------------------------------------------
def instance_to_dict(instance: Instance) -> dict[str, Any]:
    """The file form, with its fingerprint (and its generator's arguments when generated)."""
    data = _contents(instance)
    head: dict[str, Any] = {"format": FORMAT, "fingerprint": _hash(data)}
    if instance.generator is not None:
        head["generator"] = instance.generator
    return {**head, **data}


def _contents(instance: Instance) -> dict[str, Any]:
    """What the instance is, with every number in one type (a fingerprint must not depend on
    whether a time was written 5 or 5.0)."""
    grid = instance.grid
    map_: dict[str, Any] = {"width": grid.width, "height": grid.height, "grid": grid.to_rows()}
    if instance.layout is not None:
        map_["layout"] = instance.layout.to_dict()
    return {
        "map": map_,
        "agents": [{"id": int(a.id), "pos": [int(a.pos[0]), int(a.pos[1])],
                    "capacity": float(a.capacity), "cargo": list(a.cargo),
                    "speed": int(a.speed), "size": int(a.size)}
                   for a in instance.agents],
        "tasks": [{"id": int(t.id), "pickup": [int(t.pickup[0]), int(t.pickup[1])],
                   "delivery": [int(t.delivery[0]), int(t.delivery[1])],
                   "t_start": float(t.t_start), "t_end": float(t.t_end),
                   "request": float(t.request), "cargo": t.cargo, "value": float(t.value),
                   "parent": None if t.parent is None else int(t.parent)}
                  for t in instance.tasks],
        "params": {"lambda": float(instance.params.lam),
                   "request_group": float(instance.params.request_group),
                   "capacity": bool(instance.params.capacity)},
    }


def _hash(contents: dict[str, Any]) -> str:
    return hashlib.sha256(canonical_json(contents).encode("ascii")).hexdigest()


def fingerprint(instance: Instance) -> str:
    """SHA-256 of the instance's canonical JSON (map, agents, tasks, params; not how it was
    made): every file made for an instance carries it, so a file is never read against
    another instance."""
    return _hash(_contents(instance))


def made_for(instance: Instance) -> dict[str, Any]:
    """The `made_for` field of a file made for `instance`: its fingerprint, and its
    generator's arguments when it was generated (enough to make it again)."""
    out: dict[str, Any] = {"fingerprint": fingerprint(instance)}
    if instance.generator is not None:
        out["generator"] = instance.generator
    return out


def check_made_for(doc: Any, instance: Instance | None, source: str,
                   instance_source: str = "the instance") -> None:
    """Refuse a document whose `made_for` names another instance than `instance` (one line:
    `ALLOC.json: made for instance 3f2a9c1b0d4e..., not INST.json (9c1b...)`), or is not a
    `made_for` at all (checked also without `instance`). A document without `made_for`
    (written by hand or by another tool) is not refused here."""
    if not isinstance(doc, dict) or "made_for" not in doc:
        return
    f = Fields(source)
    ref = f.obj(doc["made_for"], "made_for", required=("fingerprint",),
                optional=("generator",))
    want = ref["fingerprint"]
    if not isinstance(want, str) or not _is_fingerprint(want):
        raise f.fail("made_for.fingerprint", f"expected 64 hexadecimal digits, got {_show(want)}")
    if "generator" in ref:
        f.obj(ref["generator"], "made_for.generator")
    if instance is None:
        return
    have = fingerprint(instance)
    if want != have:
        how = describe_generator(ref.get("generator"))
        raise InputFileError(source, "", f"made for instance {want[:12]}...{how}, not "
                                         f"{instance_source} ({have[:12]}...)")


def describe_generator(generator: Any) -> str:
    """` (generated with --seed 1 --agents 50 --tasks 100)` from a generator record, so that a
    mismatch says how to make the instance the file wants; empty when there is no record."""
    if not isinstance(generator, dict):
        return ""
    parts = [f"--{k} {generator[k]}" for k in ("seed", "agents", "tasks")
             if isinstance(generator.get(k), (int, float)) and not isinstance(generator[k], bool)]
    return f" (generated with {' '.join(parts)})" if parts else ""


def _is_fingerprint(text: str) -> bool:
    return len(text) == 64 and all(c in "0123456789abcdef" for c in text)


def save_instance(instance: Instance, path: str | Path) -> None:
    """Write atomically (temp file + rename): a reader never sees half a file."""
    write_json(path, instance_to_dict(instance))


# --- reading --------------------------------------------------------------------------------
def load_instance(path: str | Path) -> Instance:
    source = str(path)
    try:
        data = read_json(path)
    except InputFileError as exc:
        raise FormatError(exc.source, exc.field, exc.reason) from None
    return instance_from_dict(data, source)


def piece_counts(tasks: list[Task], agents: list[Agent]) -> list[float]:
    """How many pieces each task decomposes into under Alg. 2 as `agents.tasks.decompose`
    splits it: one if the largest capacity holds it, else pieces of the smallest capacity.
    Floats, so that an absurd ratio (1e9 over 1e-300) counts as infinitely many, not an error."""
    if not agents:
        return [1.0] * len(tasks)
    big, small = max(a.capacity for a in agents), min(a.capacity for a in agents)
    out = []
    for t in tasks:
        ratio = t.request / small
        out.append(1.0 if t.request <= big else ratio if ratio >= 2**52 else
                   float(math.ceil(ratio)))
    return out


def instance_from_dict(data: Any, source: str = "<instance>") -> Instance:
    """Validate `data` completely and build the instance; raises `FormatError` on the first fault."""
    return _Reader(source).instance(data)


class _Reader(Fields):
    """The instance checks; one object per file so that errors carry its name."""

    def __init__(self, source: str) -> None:
        super().__init__(source, FormatError)

    def cell(self, value: Any, field: str, grid: GridMap, size: int = 1) -> Cell:
        pair = self.array(value, field)
        if len(pair) != 2:
            raise self.fail(field, f"expected [x, y], got {len(pair)} numbers")
        x, y = (self.integer(v, f"{field}[{i}]") for i, v in enumerate(pair))
        if not grid.in_bounds((x, y)):
            raise self.fail(field, f"({x}, {y}) is off the {grid.width}x{grid.height} map")
        if not grid.footprint_free((x, y), size):
            what = "cell" if size == 1 else f"{size}x{size} footprint"
            raise self.fail(field, f"the {what} at ({x}, {y}) is on a blocked cell")
        return x, y

    # the document
    def instance(self, data: Any) -> Instance:
        self.check_format(self.obj(data, "").get("format", FORMAT))
        doc = self.obj(data, "", required=("map", "agents", "tasks"), optional=_TOP_FIELDS)
        grid, layout = self.map(doc["map"])
        params = self.params(doc.get("params", {}))
        agents = self.agents(doc["agents"], grid)
        tasks = self.tasks(doc["tasks"], grid, params)
        if params.capacity:
            self.check_pieces(tasks, agents)
        generator = doc.get("generator")
        if generator is not None:
            self.obj(generator, "generator")
        if "fingerprint" in doc:  # for readers of the file; always recomputed, so a hand
            stated = doc["fingerprint"]  # edit needs no change here
            if not isinstance(stated, str) or not _is_fingerprint(stated):
                raise self.fail("fingerprint",
                                f"expected 64 hexadecimal digits, got {_show(stated)}")
        return Instance(grid=grid, agents=agents, tasks=tasks, params=params, layout=layout,
                        generator=generator)

    def check_pieces(self, tasks: list[Task], agents: list[Agent]) -> None:
        """Refuse work that decomposes (Alg. 2) into more pieces than the bound."""
        counts = piece_counts(tasks, agents)
        total = sum(counts)
        if total > LIMITS.max_pieces:
            i = max(range(len(counts)), key=counts.__getitem__)
            smallest = min(a.capacity for a in agents)
            raise self.fail("tasks", f"decompose into {total:.6g} pieces, more than "
                                     f"{LIMITS.max_pieces}; tasks[{i}] alone (request "
                                     f"{tasks[i].request:g}) into {counts[i]:.6g} pieces of "
                                     f"the smallest capacity {smallest:g}")

    def check_format(self, value: Any) -> None:
        if not isinstance(value, str):
            raise self.fail("format", f"expected a string, got {_show(value)}")
        kind, _, version = value.partition("/")
        if kind != KIND:
            raise self.fail("format", f"unknown format {value!r} (expected {FORMAT!r})")
        if version != str(VERSION):
            raise self.fail("format", f"unsupported version {version!r} of {KIND} "
                                      f"(this program reads version {VERSION})")

    def map(self, value: Any) -> tuple[GridMap, Layout | None]:
        m = self.obj(value, "map", required=("grid",), optional=("width", "height", "layout"))
        rows = self.array(m["grid"], "map.grid", maximum=LIMITS.max_side)
        if not rows:
            raise self.fail("map.grid", "no rows")
        first = rows[0] if isinstance(rows[0], str) else ""
        height = self.integer(m.get("height", len(rows)), "map.height", minimum=1,
                              maximum=LIMITS.max_side)
        width = self.integer(m.get("width", len(first)), "map.width", minimum=1,
                             maximum=LIMITS.max_side)
        if width * height > LIMITS.max_cells:
            raise self.fail("map", f"{width}x{height} is {width * height} cells, more than "
                                   f"{LIMITS.max_cells}")
        if len(rows) != height:
            raise self.fail("map.grid", f"{len(rows)} rows, but map.height is {height}")
        blocked = np.zeros((height, width), dtype=bool)
        for y, row in enumerate(rows):
            field = f"map.grid[{y}]"
            if not isinstance(row, str):
                raise self.fail(field, f"expected a string, got {_show(row)}")
            if len(row) != width:
                raise self.fail(field, f"{len(row)} cells, but map.width is {width}")
            bad = set(row) - {".", "@"}
            if bad:
                x = min(row.index(ch) for ch in bad)
                raise self.fail(field, f"column {x}: unknown cell {row[x]!r} "
                                       "(use '.' for free, '@' for blocked)")
            blocked[y] = np.frombuffer(row.encode(), dtype=np.uint8) == ord("@")
        grid = GridMap(blocked)
        layout = self.layout(m["layout"], grid) if "layout" in m else None
        return grid, layout

    def layout(self, value: Any, grid: GridMap) -> Layout:
        raw = self.obj(value, "map.layout", required=_LAYOUT_FIELDS)
        args = {k: self.integer(raw[k], f"map.layout.{k}", minimum=0, maximum=LIMITS.max_side)
                for k in _LAYOUT_FIELDS}
        if (args["width"], args["height"]) != (grid.width, grid.height):
            raise self.fail("map.layout", f"is {args['width']}x{args['height']}, "
                                          f"the map {grid.width}x{grid.height}")
        try:
            layout = Layout(**args)
        except ValueError as exc:
            raise self.fail("map.layout", str(exc).removeprefix("layout: ")) from None
        diff = np.argwhere(layout.blocked() != grid.blocked)
        if len(diff):
            y, x = (int(v) for v in diff[0])
            raise self.fail("map.layout", f"does not match map.grid at cell ({x}, {y})")
        return layout

    def agents(self, value: Any, grid: GridMap) -> list[Agent]:
        items = self.array(value, "agents", maximum=LIMITS.max_agents)
        if not items:
            raise self.fail("agents", "must list at least one agent")
        agents: list[Agent] = []
        seen: set[int] = set()
        for i, item in enumerate(items):
            f = f"agents[{i}]"
            a = self.obj(item, f, required=("id", "pos"), optional=_AGENT_FIELDS)
            agent_id = self.ident(a["id"], f"{f}.id")
            if agent_id in seen:
                raise self.fail(f"{f}.id", f"duplicate agent id {agent_id}")
            seen.add(agent_id)
            size = self.integer(a.get("size", AGENT.size), f"{f}.size", minimum=1,
                                maximum=LIMITS.max_size)
            speed = self.integer(a.get("speed", AGENT.speed), f"{f}.speed", minimum=1,
                                 maximum=LIMITS.max_speed)
            capacity = self.number(a.get("capacity", AGENT.capacity), f"{f}.capacity",
                                   positive=True, maximum=LIMITS.max_capacity)
            cargo = self.array(a.get("cargo", list(AGENT.cargo)), f"{f}.cargo",
                               maximum=LIMITS.max_cargo_types)
            if not cargo:
                raise self.fail(f"{f}.cargo", "must list at least one cargo type")
            cargo_t = tuple(self.text(c, f"{f}.cargo[{j}]") for j, c in enumerate(cargo))
            pos = self.cell(a["pos"], f"{f}.pos", grid, size)
            agents.append(Agent(id=agent_id, pos=pos, capacity=capacity, cargo=cargo_t,
                                speed=speed, size=size))
        if agents:
            fastest = max(a.speed for a in agents)
            for i, a in enumerate(agents):
                if fastest % a.speed:
                    raise self.fail(f"agents[{i}].speed",
                                    f"{a.speed} does not divide the fastest speed {fastest} "
                                    "(the planner needs whole ticks per cell)")
        return agents

    def tasks(self, value: Any, grid: GridMap, params: Params) -> list[Task]:
        items = self.array(value, "tasks", maximum=LIMITS.max_tasks)
        tasks: list[Task] = []
        seen: set[int] = set()
        for i, item in enumerate(items):
            f = f"tasks[{i}]"
            t = self.obj(item, f, required=("id", "pickup", "delivery", "t_end", "request"),
                         optional=_TASK_FIELDS)
            task_id = self.ident(t["id"], f"{f}.id")
            if task_id in seen:
                raise self.fail(f"{f}.id", f"duplicate task id {task_id}")
            seen.add(task_id)
            pickup = self.cell(t["pickup"], f"{f}.pickup", grid)
            delivery = self.cell(t["delivery"], f"{f}.delivery", grid)
            t_start = self.number(t.get("t_start", 0.0), f"{f}.t_start", minimum=0.0,
                                  maximum=LIMITS.max_time)
            t_end = self.number(t["t_end"], f"{f}.t_end", maximum=LIMITS.max_time)
            if t_end < t_start:
                raise self.fail(f"{f}.t_end", f"{t_end:g} is before t_start {t_start:g}")
            request = self.number(t["request"], f"{f}.request", positive=True,
                                  maximum=LIMITS.max_request)
            value_ = self.number(t.get("value", default_value(request, params.capacity)),
                                 f"{f}.value", minimum=0.0, maximum=LIMITS.max_value)
            cargo = self.text(t.get("cargo", GENERAL), f"{f}.cargo")
            parent = t.get("parent")
            parent = None if parent is None else self.ident(parent, f"{f}.parent")
            tasks.append(Task(id=task_id, pickup=pickup, delivery=delivery, t_start=t_start,
                              t_end=t_end, request=request, cargo=cargo, value=value_,
                              parent=parent))
        return tasks

    def params(self, value: Any) -> Params:
        p = self.obj(value, "params", optional=_PARAM_FIELDS)
        lam = self.number(p.get("lambda", PARAMS.lam), "params.lambda")
        if not 0 < lam <= 1:
            raise self.fail("params.lambda", f"must be in (0, 1], got {lam:g}")
        group = self.number(p.get("request_group", PARAMS.request_group),
                            "params.request_group", positive=True, maximum=LIMITS.max_request)
        capacity = self.boolean(p.get("capacity", PARAMS.capacity), "params.capacity")
        return Params(lam=lam, request_group=group, capacity=capacity)


_kind, _show = kind, show
