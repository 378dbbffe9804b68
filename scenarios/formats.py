"""`gcbha.instance/1`: the JSON form of an `Instance`, and its validation on load.

A file is checked completely before anything uses it, so that a bad file is refused with one line
`file: field: reason` (field paths like `tasks[3].pickup`) instead of failing deep inside an
allocator. Unknown fields are refused too: a misspelt key would otherwise be silently ignored.

Layout of a file::

    {"format": "gcbha.instance/1",
     "map": {"width": W, "height": H, "grid": ["..@.", ...], "layout": {Layout fields}?},
     "agents": [{"id", "pos": [x, y], "capacity", "cargo": [str], "speed", "size"}],
     "tasks": [{"id", "pickup", "delivery", "t_start", "t_end", "request", "cargo", "value",
                "parent": int | null}],
     "params": {"lambda", "request_group", "capacity": bool}}
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from .files import write_json_atomic
from .jsonio import InputFileError, canonical_json, read_json
from .grid import Cell, GridMap
from .model import Agent, Instance, Params, Task
from .warehouse import Layout

KIND = "gcbha.instance"
VERSION = 1
FORMAT = f"{KIND}/{VERSION}"

_AGENT_FIELDS = ("id", "pos", "capacity", "cargo", "speed", "size")
_TASK_FIELDS = ("id", "pickup", "delivery", "t_start", "t_end", "request", "cargo", "value",
                "parent")
_PARAM_FIELDS = ("lambda", "request_group", "capacity")
_LAYOUT_FIELDS = tuple(f.name for f in fields(Layout))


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


def check_made_for(doc: Any, instance: Instance, source: str, instance_source: str) -> None:
    """Refuse a document whose `made_for` names another instance than `instance` (one line:
    `ALLOC.json: made for instance 3f2a9c1b0d4e..., not INST.json (9c1b...)`). A document
    without `made_for` (written by hand or by another tool) is not refused here."""
    if not isinstance(doc, dict) or "made_for" not in doc:
        return
    ref = doc["made_for"]
    if not isinstance(ref, dict):
        raise InputFileError(source, "made_for", f"expected an object, got {_kind(ref)}")
    want = ref.get("fingerprint")
    if not isinstance(want, str) or not _is_fingerprint(want):
        raise InputFileError(source, "made_for.fingerprint",
                             f"expected 64 hexadecimal digits, got {_show(want)}")
    have = fingerprint(instance)
    if want != have:
        how = describe_generator(ref.get("generator"))
        raise InputFileError(source, "", f"made for instance {want[:12]}...{how}, not "
                                         f"{instance_source} ({have[:12]}...)")


def describe_generator(generator: Any) -> str:
    """` (gcbha instance --seed 1 --agents 50 --tasks 100)` when a generator record says so."""
    if not isinstance(generator, dict):
        return ""
    parts = [f"--{k} {generator[k]}" for k in ("seed", "agents", "tasks")
             if isinstance(generator.get(k), (int, float)) and not isinstance(generator[k], bool)]
    return f" (generated with {' '.join(parts)})" if parts else ""


def _is_fingerprint(text: str) -> bool:
    return len(text) == 64 and all(c in "0123456789abcdef" for c in text)


def save_instance(instance: Instance, path: str | Path) -> None:
    """Write atomically (temp file + rename): a reader never sees half a file."""
    write_json_atomic(path, instance_to_dict(instance))


# --- reading --------------------------------------------------------------------------------
def load_instance(path: str | Path) -> Instance:
    source = str(path)
    try:
        data = read_json(path)
    except InputFileError as exc:
        raise FormatError(exc.source, exc.field, exc.reason) from None
    return instance_from_dict(data, source)


def instance_from_dict(data: Any, source: str = "<instance>") -> Instance:
    """Validate `data` completely and build the instance; raises `FormatError` on the first fault."""
    return _Reader(source).instance(data)


class _Reader:
    """Type checks that name the field path; one object per file so that errors carry its name."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, reason: str) -> FormatError:
        return FormatError(self.source, field, reason)

    # primitive checks
    def obj(self, value: Any, field: str, keys: tuple[str, ...],
            optional: tuple[str, ...] = ()) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(field, f"expected an object, got {_kind(value)}")
        for key in keys:
            if key not in value:
                raise self.fail(_join(field, key), "missing")
        for key in value:
            if key not in keys and key not in optional:
                raise self.fail(_join(field, str(key)), "unknown field")
        return value

    def array(self, value: Any, field: str) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(field, f"expected a list, got {_kind(value)}")
        return value

    def integer(self, value: Any, field: str, minimum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"expected an integer, got {_show(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(field, f"must be at least {minimum}, got {value}")
        return value

    def number(self, value: Any, field: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, f"expected a number, got {_show(value)}")
        if not math.isfinite(value):
            raise self.fail(field, f"must be a finite number, got {value}")
        return float(value)

    def string(self, value: Any, field: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(field, f"expected a non-empty string, got {_show(value)}")
        return value

    def boolean(self, value: Any, field: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(field, f"expected true or false, got {_show(value)}")
        return value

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
        if not isinstance(data, dict):
            raise self.fail("(top level)", f"expected an object, got {_kind(data)}")
        self.check_format(data.get("format"))
        doc = self.obj(data, "", ("format", "map", "agents", "tasks", "params"),
                       optional=("fingerprint", "generator"))
        grid, layout = self.map(doc["map"])
        agents = self.agents(doc["agents"], grid)
        tasks = self.tasks(doc["tasks"], grid)
        params = self.params(doc["params"])
        generator = doc.get("generator")
        if generator is not None and not isinstance(generator, dict):
            raise self.fail("generator", f"expected an object, got {_kind(generator)}")
        instance = Instance(grid=grid, agents=agents, tasks=tasks, params=params, layout=layout,
                            generator=generator)
        if "fingerprint" in doc:  # for readers of the file; always recomputed, so a hand
            stated = doc["fingerprint"]  # edit needs no change here
            if not isinstance(stated, str) or not _is_fingerprint(stated):
                raise self.fail("fingerprint",
                                f"expected 64 hexadecimal digits, got {_show(stated)}")
        return instance

    def check_format(self, value: Any) -> None:
        if value is None:
            raise self.fail("format", f"missing (expected {FORMAT!r})")
        if not isinstance(value, str):
            raise self.fail("format", f"expected a string, got {_show(value)}")
        kind, _, version = value.partition("/")
        if kind != KIND:
            raise self.fail("format", f"unknown format {value!r} (expected {FORMAT!r})")
        if version != str(VERSION):
            raise self.fail("format", f"unsupported version {version!r} of {KIND} "
                                      f"(this program reads version {VERSION})")

    def map(self, value: Any) -> tuple[GridMap, Layout | None]:
        m = self.obj(value, "map", ("width", "height", "grid"), optional=("layout",))
        width = self.integer(m["width"], "map.width", minimum=1)
        height = self.integer(m["height"], "map.height", minimum=1)
        rows = self.array(m["grid"], "map.grid")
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
        raw = self.obj(value, "map.layout", _LAYOUT_FIELDS)
        args = {k: self.integer(raw[k], f"map.layout.{k}") for k in _LAYOUT_FIELDS}
        try:
            layout = Layout(**args)
        except ValueError as exc:
            raise self.fail("map.layout", str(exc).removeprefix("layout: ")) from None
        if (layout.width, layout.height) != (grid.width, grid.height):
            raise self.fail("map.layout", f"is {layout.width}x{layout.height}, "
                                          f"the map {grid.width}x{grid.height}")
        diff = np.argwhere(layout.blocked() != grid.blocked)
        if len(diff):
            y, x = (int(v) for v in diff[0])
            raise self.fail("map.layout", f"does not match map.grid at cell ({x}, {y})")
        return layout

    def agents(self, value: Any, grid: GridMap) -> list[Agent]:
        items = self.array(value, "agents")
        agents: list[Agent] = []
        seen: set[int] = set()
        for i, item in enumerate(items):
            f = f"agents[{i}]"
            a = self.obj(item, f, _AGENT_FIELDS)
            agent_id = self.integer(a["id"], f"{f}.id")
            if agent_id in seen:
                raise self.fail(f"{f}.id", f"duplicate agent id {agent_id}")
            seen.add(agent_id)
            size = self.integer(a["size"], f"{f}.size", minimum=1)
            speed = self.integer(a["speed"], f"{f}.speed", minimum=1)
            capacity = self.number(a["capacity"], f"{f}.capacity")
            if capacity < 0:
                raise self.fail(f"{f}.capacity", f"must not be negative, got {capacity:g}")
            cargo = self.array(a["cargo"], f"{f}.cargo")
            if not cargo:
                raise self.fail(f"{f}.cargo", "must list at least one cargo type")
            cargo_t = tuple(self.string(c, f"{f}.cargo[{j}]") for j, c in enumerate(cargo))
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

    def tasks(self, value: Any, grid: GridMap) -> list[Task]:
        items = self.array(value, "tasks")
        tasks: list[Task] = []
        seen: set[int] = set()
        for i, item in enumerate(items):
            f = f"tasks[{i}]"
            t = self.obj(item, f, _TASK_FIELDS)
            task_id = self.integer(t["id"], f"{f}.id")
            if task_id in seen:
                raise self.fail(f"{f}.id", f"duplicate task id {task_id}")
            seen.add(task_id)
            pickup = self.cell(t["pickup"], f"{f}.pickup", grid)
            delivery = self.cell(t["delivery"], f"{f}.delivery", grid)
            t_start = self.number(t["t_start"], f"{f}.t_start")
            if t_start < 0:
                raise self.fail(f"{f}.t_start", f"must not be negative, got {t_start:g}")
            t_end = self.number(t["t_end"], f"{f}.t_end")
            if t_end < t_start:
                raise self.fail(f"{f}.t_end", f"{t_end:g} is before t_start {t_start:g}")
            request = self.number(t["request"], f"{f}.request")
            if request <= 0:
                raise self.fail(f"{f}.request", f"must be positive, got {request:g}")
            value_ = self.number(t["value"], f"{f}.value")
            if value_ < 0:
                raise self.fail(f"{f}.value", f"must not be negative, got {value_:g}")
            cargo = self.string(t["cargo"], f"{f}.cargo")
            parent = None if t["parent"] is None else self.integer(t["parent"], f"{f}.parent")
            tasks.append(Task(id=task_id, pickup=pickup, delivery=delivery, t_start=t_start,
                              t_end=t_end, request=request, cargo=cargo, value=value_,
                              parent=parent))
        return tasks

    def params(self, value: Any) -> Params:
        p = self.obj(value, "params", _PARAM_FIELDS)
        lam = self.number(p["lambda"], "params.lambda")
        if not 0 < lam <= 1:
            raise self.fail("params.lambda", f"must be in (0, 1], got {lam:g}")
        group = self.number(p["request_group"], "params.request_group")
        if group <= 0:
            raise self.fail("params.request_group", f"must be positive, got {group:g}")
        capacity = self.boolean(p["capacity"], "params.capacity")
        return Params(lam=lam, request_group=group, capacity=capacity)


def _join(field: str, key: str) -> str:
    return f"{field}.{key}" if field else key


def _kind(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(value), "a number")


def _show(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."
