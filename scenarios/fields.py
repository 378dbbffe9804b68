"""Typed field checks that name the file and the field path, shared by every file reader.

Each reader makes one `Fields` per file; every check either returns the value in its Python
type or raises the reader's error class with one line `file: field: reason`.
"""
from __future__ import annotations

import json
import math
from typing import Any

from .jsonio import InputFileError
from .limits import LIMITS


class Fields:
    def __init__(self, source: str, error: type[InputFileError] = InputFileError) -> None:
        self.source, self.error = source, error

    def fail(self, field: str, reason: str) -> InputFileError:
        return self.error(self.source, field, reason)

    def obj(self, value: Any, field: str, required: tuple[str, ...] = (),
            optional: tuple[str, ...] = (), open_: bool = False) -> dict[str, Any]:
        """An object with every `required` key and (unless `open_`) no key outside `required`
        and `optional`: a misspelt key would otherwise be silently ignored."""
        if not isinstance(value, dict):
            raise self.fail(field or "(top level)", f"expected an object, got {kind(value)}")
        if not required and not optional:
            return value
        for key in required:
            if key not in value:
                raise self.fail(join(field, key), "missing")
        if not open_:
            for key in value:
                if key not in required and key not in optional:
                    raise self.fail(join(field, str(key)), "unknown field")
        return value

    def tagged(self, value: Any, tag: str) -> dict[str, Any]:
        """A document's top level: an object whose `format` is `tag` (checked first: a file of
        another kind is told so, not that it lacks this kind's fields)."""
        doc = self.obj(value, "")
        if "format" not in doc:
            raise self.fail("format", f"missing (expected {tag!r})")
        if doc["format"] != tag:
            raise self.fail("format", f"expected {tag!r}, got {show(doc['format'])}")
        return doc

    def array(self, value: Any, field: str, maximum: int | None = None) -> list[Any]:
        if not isinstance(value, list):
            raise self.fail(field, f"expected a list, got {kind(value)}")
        if maximum is not None and len(value) > maximum:
            raise self.fail(field, f"{len(value)} entries, more than {maximum}")
        return value

    def integer(self, value: Any, field: str, minimum: int | None = None,
                maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(field, f"expected an integer, got {show(value)}")
        if minimum is not None and value < minimum:
            raise self.fail(field, f"must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise self.fail(field, f"must be at most {maximum}, got {show(value)}")
        return value

    def ident(self, value: Any, field: str) -> int:
        """An id: an integer in 0..LIMITS.max_id (ids travel as 32-bit integers)."""
        return self.integer(value, field, minimum=0, maximum=LIMITS.max_id)

    def number(self, value: Any, field: str, minimum: float | None = None,
               maximum: float | None = None, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, f"expected a number, got {show(value)}")
        if not math.isfinite(value):
            raise self.fail(field, f"must be a finite number, got {value}")
        if positive and value <= 0:
            raise self.fail(field, f"must be positive, got {value:g}")
        if minimum is not None and value < minimum:
            what = "must not be negative" if minimum == 0 else f"must be at least {minimum:g}"
            raise self.fail(field, f"{what}, got {value:g}")
        if maximum is not None and value > maximum:
            raise self.fail(field, f"must be at most {maximum:g}, got {value:g}")
        return float(value)

    def text(self, value: Any, field: str, empty: bool = False) -> str:
        if not isinstance(value, str) or (not value and not empty):
            what = "a string" if empty else "a non-empty string"
            raise self.fail(field, f"expected {what}, got {show(value)}")
        if len(value) > LIMITS.max_text:
            raise self.fail(field, f"{len(value)} characters, more than {LIMITS.max_text}")
        return value

    def boolean(self, value: Any, field: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(field, f"expected true or false, got {show(value)}")
        return value

    @staticmethod
    def show(value: Any) -> str:
        return show(value)


def join(field: str, key: str) -> str:
    return f"{field}.{key}" if field else key


def kind(value: Any) -> str:
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(value), "a number")


def show(value: Any) -> str:
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
