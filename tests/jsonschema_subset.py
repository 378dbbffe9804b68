"""A validator for the part of JSON Schema (draft 2020-12) the gcbha schemas use.

Any keyword outside that part is an error, so a schema cannot silently say more than this
checks. Returns the faults as `path: reason` lines (empty: valid).
"""
from __future__ import annotations

import re
from typing import Any

ANNOTATIONS = {"$schema", "$id", "$defs", "title", "description", "default"}
CHECKS = {"$ref", "type", "const", "enum", "pattern", "minLength", "maxLength", "minimum",
          "maximum", "exclusiveMinimum", "minItems", "maxItems", "items", "properties",
          "required", "additionalProperties", "oneOf"}
TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
}


def keywords(schema: Any) -> set[str]:
    """Every keyword used anywhere in `schema`."""
    out: set[str] = set()
    if isinstance(schema, dict):
        out |= set(schema)
        for key, sub in schema.items():
            if key in ("properties", "$defs"):
                for s in sub.values():
                    out |= keywords(s)
            elif key in ("items", "additionalProperties"):
                out |= keywords(sub)
            elif key == "oneOf":
                for s in sub:
                    out |= keywords(s)
    return out


def validate(doc: Any, schema: dict[str, Any], root: dict[str, Any] | None = None,
             path: str = "") -> list[str]:
    root = schema if root is None else root
    unknown = set(schema) - ANNOTATIONS - CHECKS
    if unknown:
        raise ValueError(f"unsupported keywords {sorted(unknown)}")
    where = path or "(top level)"
    if "$ref" in schema:
        name = schema["$ref"].removeprefix("#/$defs/")
        faults = validate(doc, root["$defs"][name], root, path)
        rest = {k: v for k, v in schema.items() if k != "$ref"}
        return faults + (validate(doc, rest, root, path) if set(rest) & CHECKS else [])
    if "type" in schema:
        types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        if not any(TYPES[t](doc) for t in types):
            return [f"{where}: expected {'/'.join(types)}"]
    if "const" in schema and doc != schema["const"]:
        return [f"{where}: expected {schema['const']!r}"]
    if "enum" in schema and doc not in schema["enum"]:
        return [f"{where}: expected one of {schema['enum']}"]
    if "oneOf" in schema:
        matches = sum(not validate(doc, s, root, path) for s in schema["oneOf"])
        if matches != 1:
            return [f"{where}: matches {matches} of oneOf"]
    faults: list[str] = []
    if isinstance(doc, str):
        if "pattern" in schema and not re.search(schema["pattern"], doc):
            faults.append(f"{where}: does not match {schema['pattern']}")
        if len(doc) < schema.get("minLength", 0) or len(doc) > schema.get("maxLength", len(doc)):
            faults.append(f"{where}: length {len(doc)} out of range")
    if TYPES["number"](doc):
        if "minimum" in schema and doc < schema["minimum"]:
            faults.append(f"{where}: below {schema['minimum']}")
        if "maximum" in schema and doc > schema["maximum"]:
            faults.append(f"{where}: above {schema['maximum']}")
        if "exclusiveMinimum" in schema and doc <= schema["exclusiveMinimum"]:
            faults.append(f"{where}: not above {schema['exclusiveMinimum']}")
    if isinstance(doc, list):
        if len(doc) < schema.get("minItems", 0) or len(doc) > schema.get("maxItems", len(doc)):
            faults.append(f"{where}: {len(doc)} items out of range")
        if "items" in schema:
            for i, item in enumerate(doc):
                faults += validate(item, schema["items"], root, f"{path}[{i}]")
    if isinstance(doc, dict):
        props = schema.get("properties", {})
        for key in schema.get("required", []):
            if key not in doc:
                faults.append(f"{where}: {key} missing")
        for key, value in doc.items():
            sub = f"{path}.{key}" if path else key
            if key in props:
                faults += validate(value, props[key], root, sub)
            elif schema.get("additionalProperties", True) is False:
                faults.append(f"{sub}: unknown field")
    return faults
