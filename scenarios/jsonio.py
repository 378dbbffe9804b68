"""One JSON reader for every input file, and the canonical JSON that fingerprints hash.

Every file the program reads goes through `read_json`, so that each refusal is the same one
line `file: field: reason` whatever the file: not a regular file, larger than `MAX_BYTES`, not
UTF-8, not JSON, nested deeper than `MAX_DEPTH`, a NaN or infinite number (JSON has neither;
Python's parser would accept `NaN` and turn `1e400` into infinity), an integer of more than
`MAX_INT_DIGITS` digits, or an object with a key given twice (the parser keeps the last one
silently).
"""
from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path
from typing import Any

MAX_BYTES = 64 * 1024 * 1024
MAX_DEPTH = 64
MAX_INT_DIGITS = 100


class InputFileError(ValueError):
    """An input file that cannot be used; `str()` is exactly one line `file: field: reason`
    (`file: reason` when the fault is the whole file)."""

    def __init__(self, source: str, field: str, reason: str) -> None:
        self.source, self.field = str(source), field
        self.reason = " ".join(str(reason).split())
        head = f"{self.source}: {self.field}" if self.field else self.source
        super().__init__(f"{head}: {self.reason}")


class _Bad:
    """Put by the parser's hooks where a value is refused, so that the walk after parsing can
    name the field it stood in."""

    def __init__(self, reason: str) -> None:
        self.reason = reason


def read_json(path: str | Path, *, max_bytes: int = MAX_BYTES,
              max_depth: int = MAX_DEPTH) -> Any:
    """The parsed contents of `path`, or `InputFileError` naming the file."""
    return parse_json(read_text(path, max_bytes=max_bytes), str(path), max_depth=max_depth)


def read_text(path: str | Path, *, max_bytes: int = MAX_BYTES) -> str:
    """The UTF-8 text of a regular file of at most `max_bytes`, or `InputFileError`. Opened
    without blocking and checked with `fstat` first, so a FIFO or a device is refused rather
    than read forever."""
    source = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise InputFileError(source, "file", f"cannot read: {exc.strerror or exc}") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise InputFileError(source, "file", "is a directory, not a file")
        if not stat.S_ISREG(info.st_mode):
            raise InputFileError(source, "file", "is not a regular file")
        if info.st_size > max_bytes:
            raise InputFileError(source, "file", f"{info.st_size} bytes, more than the "
                                                 f"{max_bytes} this program reads")
        with os.fdopen(fd, "rb", closefd=False) as f:
            raw = f.read(max_bytes + 1)
    except OSError as exc:
        raise InputFileError(source, "file", f"cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(raw) > max_bytes:
        raise InputFileError(source, "file", f"more than the {max_bytes} bytes this program reads")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputFileError(source, "file", f"not UTF-8 text (byte {exc.start}: "
                                             f"0x{raw[exc.start]:02x}); a binary file?") from None


def parse_json(text: str, source: str, *, max_depth: int = MAX_DEPTH) -> Any:
    """`text` parsed under the rules of the module docstring."""
    try:
        data = json.loads(text, parse_constant=_no_constant, parse_float=_finite_float,
                          parse_int=_bounded_int, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise InputFileError(source, f"line {exc.lineno} column {exc.colno}",
                             f"invalid JSON: {exc.msg}") from None
    except RecursionError:
        raise InputFileError(source, "file", f"JSON nested more than {max_depth} levels") \
            from None
    _walk(data, source, max_depth)
    return data


def _walk(data: Any, source: str, max_depth: int) -> None:
    """Refuse the first refused value (naming its field) and nesting beyond `max_depth`;
    iterative, so any depth is safe to walk."""
    stack: list[tuple[Any, str, int]] = [(data, "", 0)]
    while stack:
        value, path, level = stack.pop()
        if isinstance(value, _Bad):
            raise InputFileError(source, path or "(top level)", value.reason)
        if isinstance(value, dict):
            items = [(f"{path}.{k}" if path else str(k), v) for k, v in value.items()]
        elif isinstance(value, list):
            items = [(f"{path}[{i}]", v) for i, v in enumerate(value)]
        else:
            continue
        if level + 1 > max_depth:
            raise InputFileError(source, "file", f"JSON nested more than {max_depth} levels")
        stack.extend((v, p, level + 1) for p, v in reversed(items))


def canonical_json(data: Any) -> str:
    """Sorted keys, no whitespace, ASCII only, and a whole number written as an integer
    (`5.0` as `5`; other numbers in Python's shortest form): equal documents give equal text,
    whichever tool wrote their numbers."""
    return json.dumps(_whole(data), sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False)


def _whole(value: Any) -> Any:
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
        return int(value)
    if isinstance(value, dict):
        return {k: _whole(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_whole(v) for v in value]
    return value


def _no_constant(name: str) -> Any:
    return _Bad(f"{name} is not a JSON number (use a finite number)")


def _finite_float(text: str) -> Any:
    value = float(text)
    return value if math.isfinite(value) else _Bad(f"number {text[:20]} is too large")


def _bounded_int(text: str) -> Any:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        return _Bad(f"an integer of {len(text)} digits (at most {MAX_INT_DIGITS})")
    return int(text)


def _unique_keys(pairs: list[tuple[str, Any]]) -> Any:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            return _Bad(f"key {json.dumps(key)[:40]} appears twice in one object")
        out[key] = value
    return out
