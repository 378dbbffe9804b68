"""JSON Schemas (draft 2020-12) of the gcbha.* file formats, built from the same bounds the
loaders apply (`limits.LIMITS`), so that the published schema and the program cannot drift.

`python -m gcbha.scenarios.schema DIR` writes them as DIR/<name>.schema.json; the repository
keeps them in scenarios/schema/ (a test checks they are current). A schema says the shape,
the types, the bounds and the defaults; what needs two fields at once (a position on a free
cell of this map, ids unique, speeds dividing the fastest, t_end not before t_start, pieces of
all tasks together) only the loaders check: docs/formats.md lists those.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from .output import write_text
from .limits import LIMITS
from .model import GENERAL, Agent, Params
from .warehouse import Layout

DIALECT = "https://json-schema.org/draft/2020-12/schema"
NAMES = ("instance", "allocation", "plan", "report")
_AGENT = Agent(id=0, pos=(0, 0))
_PARAMS = Params()

_ID = {"type": "integer", "minimum": 0, "maximum": LIMITS.max_id}
_TICK = {"type": "integer", "minimum": 0, "maximum": LIMITS.max_id}
_COORD = {"type": "integer", "minimum": 0, "maximum": LIMITS.max_side - 1}
_CELL = {"type": "array", "items": {"$ref": "#/$defs/coord"}, "minItems": 2, "maxItems": 2,
         "description": "[x, y]: x to the right, y down, from 0"}
_TIME = {"type": "number", "minimum": 0, "maximum": LIMITS.max_time}
_TEXT = {"type": "string", "minLength": 1, "maxLength": LIMITS.max_text}
_ANY_TEXT = {"type": "string", "maxLength": LIMITS.max_text}
_MADE_FOR = {
    "type": "object", "required": ["fingerprint"], "additionalProperties": False,
    "description": "the instance the file was made for: its fingerprint (SHA-256 of its "
                   "canonical JSON) and, when generated, the generator's arguments",
    "properties": {"fingerprint": {"$ref": "#/$defs/fingerprint"},
                   "generator": {"type": "object"}},
}
_FINGERPRINT = {"type": "string", "pattern": "^[0-9a-f]{64}$"}
_COMMON_DEFS = {"id": _ID, "tick": _TICK, "coord": _COORD, "cell": _CELL, "time": _TIME,
                "text": _TEXT, "made_for": _MADE_FOR, "fingerprint": _FINGERPRINT}


def _doc(name: str, description: str, body: dict[str, Any],
         defs: dict[str, Any] | None = None) -> dict[str, Any]:
    return {"$schema": DIALECT, "$id": f"gcbha.{name}/1", "title": f"gcbha.{name}/1",
            "description": description, **body, "$defs": {**_COMMON_DEFS, **(defs or {})}}


def instance_schema() -> dict[str, Any]:
    positive = {"type": "number", "exclusiveMinimum": 0}
    agent = {
        "type": "object", "required": ["id", "pos"], "additionalProperties": False,
        "properties": {
            "id": {"$ref": "#/$defs/id"},
            "pos": {"$ref": "#/$defs/cell", "description": "top-left cell of its footprint"},
            "capacity": {**positive, "maximum": LIMITS.max_capacity,
                         "default": _AGENT.capacity},
            "cargo": {"type": "array", "items": {"$ref": "#/$defs/text"}, "minItems": 1,
                      "maxItems": LIMITS.max_cargo_types, "default": list(_AGENT.cargo)},
            "speed": {"type": "integer", "minimum": 1, "maximum": LIMITS.max_speed,
                      "default": _AGENT.speed, "description": "cells per time unit"},
            "size": {"type": "integer", "minimum": 1, "maximum": LIMITS.max_size,
                     "default": _AGENT.size, "description": "side of its square footprint"},
        },
    }
    task = {
        "type": "object", "additionalProperties": False,
        "required": ["id", "pickup", "delivery", "t_end", "request"],
        "properties": {
            "id": {"$ref": "#/$defs/id"},
            "pickup": {"$ref": "#/$defs/cell"},
            "delivery": {"$ref": "#/$defs/cell"},
            "t_start": {"$ref": "#/$defs/time", "default": 0},
            "t_end": {"$ref": "#/$defs/time"},
            "request": {**positive, "maximum": LIMITS.max_request},
            "cargo": {"$ref": "#/$defs/text", "default": GENERAL},
            "value": {"type": "number", "minimum": 0, "maximum": LIMITS.max_value,
                      "description": "default: 10 x request, or 100 when params.capacity is "
                                     "false (Table III)"},
            "parent": {"oneOf": [{"$ref": "#/$defs/id"}, {"type": "null"}], "default": None,
                       "description": "the order a piece belongs to; null: a whole order"},
        },
    }
    layout = {"type": "object", "additionalProperties": False,
              "required": list(Layout.__dataclass_fields__),
              "properties": {k: {"type": "integer", "minimum": 0, "maximum": LIMITS.max_side}
                             for k in Layout.__dataclass_fields__},
              "description": "the shelf geometry of a warehouse map (Eq. 8 needs it)"}
    side = {"type": "integer", "minimum": 1, "maximum": LIMITS.max_side}
    body = {
        "type": "object", "required": ["map", "agents", "tasks"], "additionalProperties": False,
        "properties": {
            "format": {"const": "gcbha.instance/1", "default": "gcbha.instance/1"},
            "fingerprint": {"$ref": "#/$defs/fingerprint",
                            "description": "for readers; always recomputed from the contents"},
            "generator": {"type": "object",
                          "description": "how a generated instance was made (seed, arguments)"},
            "map": {"type": "object", "required": ["grid"], "additionalProperties": False,
                    "properties": {
                        "width": {**side, "description": "default: the rows' length"},
                        "height": {**side, "description": "default: the number of rows"},
                        "grid": {"type": "array", "minItems": 1, "maxItems": LIMITS.max_side,
                                 "items": {"type": "string", "pattern": "^[.@]+$",
                                           "maxLength": LIMITS.max_side},
                                 "description": "rows top to bottom: '.' free, '@' blocked"},
                        "layout": layout}},
            "agents": {"type": "array", "minItems": 1, "maxItems": LIMITS.max_agents,
                       "items": {"$ref": "#/$defs/agent"}},
            "tasks": {"type": "array", "maxItems": LIMITS.max_tasks,
                      "items": {"$ref": "#/$defs/task"}},
            "params": {"type": "object", "additionalProperties": False, "default": {},
                       "properties": {
                           "lambda": {"type": "number", "exclusiveMinimum": 0, "maximum": 1,
                                      "default": _PARAMS.lam},
                           "request_group": {**positive, "maximum": LIMITS.max_request,
                                             "default": _PARAMS.request_group},
                           "capacity": {"type": "boolean", "default": _PARAMS.capacity}}},
        },
    }
    return _doc("instance", "A warehouse, its robots and its pickup-and-delivery tasks.", body,
                {"agent": agent, "task": task})


def allocation_schema() -> dict[str, Any]:
    piece_id = {"type": "integer", "minimum": 0, "maximum": LIMITS.max_piece_id,
                "description": "an order's id, or the id the program gave one of its pieces"}
    stop = {"type": "object", "required": ["task", "kind", "pos", "eta"],
            "properties": {"task": {"$ref": "#/$defs/piece_id"},
                           "kind": {"enum": ["pickup", "delivery"]},
                           "pos": {"$ref": "#/$defs/cell"},
                           "eta": {"$ref": "#/$defs/time"}}}
    piece = {"type": "object", "required": ["id"],
             "properties": {"id": {"$ref": "#/$defs/piece_id"},
                            "parent": {"$ref": "#/$defs/id", "description": "default: id"},
                            "request": {"type": "number", "exclusiveMinimum": 0,
                                        "maximum": LIMITS.max_request,
                                        "description": "default: its order's request"}}}
    agent = {"type": "object", "required": ["id"],
             "properties": {"id": {"$ref": "#/$defs/id"},
                            "tasks": {"type": "array", "items": {"$ref": "#/$defs/piece"},
                                      "maxItems": LIMITS.max_pieces,
                                      "description": "default: the orders its route visits"},
                            "route": {"type": "array", "items": {"$ref": "#/$defs/stop"},
                                      "maxItems": 2 * LIMITS.max_pieces, "default": []},
                            "predicted_length": {"type": "number"},
                            "score": {"type": "number"}}}
    body = {"type": "object", "required": ["format", "agents"],
            "properties": {
                "format": {"const": "gcbha.allocation/1"},
                "made_for": {"$ref": "#/$defs/made_for"},
                "algorithm": {"$ref": "#/$defs/text"},
                "estimator": {"$ref": "#/$defs/text"},
                "agents": {"type": "array", "items": {"$ref": "#/$defs/agent"},
                           "maxItems": LIMITS.max_agents},
                "unassigned": {"type": "array", "maxItems": LIMITS.max_pieces, "default": [],
                               "items": {"type": "object", "required": ["task"],
                                         "properties": {"task": {"$ref": "#/$defs/id"},
                                                        "reason": _ANY_TEXT}}},
                "stats": {"type": "object", "default": {}}}}
    return _doc("allocation", "Which robot serves which tasks, in which order, with ETAs "
                              "(fields not listed are kept and ignored).", body,
                {"agent": agent, "piece": piece, "stop": stop, "piece_id": piece_id})


def _plan_agent(closed: bool) -> dict[str, Any]:
    """A plan's agent; `closed` is gcbha.plan/1's, the open one a report's executed moves
    (which may also give `start`, `size`, `speed`, and ticks as whole numbers like 12.0)."""
    tick = {"$ref": "#/$defs/tick"} if closed else {"type": "number", "minimum": 0}
    move = {"type": "array", "items": tick, "minItems": 6, "maxItems": 6,
            "description": "[t_depart, x0, y0, t_arrive, x1, y1] in ticks and anchors"}
    out: dict[str, Any] = {
        "type": "object", "required": ["id", "moves"],
        "properties": {"id": {"$ref": "#/$defs/id"},
                       "moves": {"type": "array", "items": move},
                       "arrivals": {"type": "array", "items": {"$ref": "#/$defs/tick"},
                                    "default": []},
                       "cost": {"$ref": "#/$defs/tick", "default": 0}}}
    if closed:
        out["additionalProperties"] = False
    return out


def plan_schema() -> dict[str, Any]:
    counter = {"type": "integer", "minimum": 0, "default": 0}
    body = {"type": "object", "required": ["format", "tick", "agents"],
            "additionalProperties": False,
            "properties": {
                "format": {"const": "gcbha.plan/1"},
                "made_for": {"$ref": "#/$defs/made_for"},
                "tick": {"type": "number", "exclusiveMinimum": 0, "maximum": LIMITS.max_time,
                         "description": "time units per tick"},
                "solver": _ANY_TEXT, "requested": _ANY_TEXT, "status": _ANY_TEXT,
                "cost": {"type": "integer", "minimum": 0},
                "lower_bound": {"oneOf": [{"type": "integer", "minimum": 0}, {"type": "null"}]},
                "fallback": {"oneOf": [_ANY_TEXT, {"type": "null"}]},
                "stats": {"type": "object",
                          "properties": {"nodes": counter, "generated": counter,
                                         "replans": counter,
                                         "runtime_s": {"type": "number", "minimum": 0}}},
                "agents": {"type": "array", "items": {"$ref": "#/$defs/agent"},
                           "maxItems": LIMITS.max_agents}}}
    return _doc("plan", "Collision-free moves for every robot, in ticks.", body,
                {"agent": _plan_agent(closed=True)})


def report_schema() -> dict[str, Any]:
    outcome = {"type": "array", "items": {"type": "object", "required": ["task"],
                                          "properties": {"task": {"$ref": "#/$defs/id"}}}}
    body = {"type": "object", "required": ["format", "allocation", "plan"],
            "properties": {
                "format": {"const": "gcbha.report/1"},
                "made_for": {"$ref": "#/$defs/made_for"},
                "instance": {"type": "object",
                             "description": "the whole gcbha.instance/1 the run was made on"},
                "algorithm": _ANY_TEXT, "scenario": _ANY_TEXT,
                "allocation": {"type": "object", "required": ["format", "agents"],
                               "properties": {"format": {"const": "gcbha.allocation/1"}}},
                "plan": {"type": "object", "required": ["format", "tick", "agents"],
                         "properties": {"format": {"const": "gcbha.plan/1"},
                                        "tick": {"type": "number", "exclusiveMinimum": 0},
                                        "agents": {"type": "array",
                                                   "items": {"$ref": "#/$defs/agent"}}}},
                "execution": {"type": "object",
                              "properties": {"delivered": outcome, "missed": outcome,
                                             "open": outcome}},
                "stats": {"type": "object"}}}
    return _doc("report", "What one run did: its allocation, the moves executed, what was "
                          "delivered and missed and why (fields not listed are kept).", body,
                {"agent": _plan_agent(closed=False)})


def schemas() -> dict[str, dict[str, Any]]:
    return {"instance": instance_schema(), "allocation": allocation_schema(),
            "plan": plan_schema(), "report": report_schema()}


def schema_text(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=1) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0] if args else Path(__file__).with_name("schema"))
    out.mkdir(parents=True, exist_ok=True)
    for name, schema in schemas().items():
        write_text(out / f"{name}.schema.json", schema_text(schema))
    return 0


if __name__ == "__main__":
    sys.exit(main())
