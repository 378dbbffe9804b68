"""One JSON reader for every input file, and the canonical JSON that fingerprints hash.

Every JSON file the program reads goes through `read_json` (other text files through
`read_text`), so that each refusal is the same one line `file: field: reason` whatever the file:
not a regular file, larger than `MAX_BYTES`, not UTF-8, not JSON, nested deeper than
`MAX_DEPTH`, a NaN or infinite number (JSON has neither; Python's parser would accept `NaN` and
turn `1e400` into infinity), an integer of more than `MAX_INT_DIGITS` digits, or an object with
a key given twice (the parser keeps the last one silently). The checks cost a regular
expression and a numpy pass over the text; the document is walked only when a number may be
out of range.
"""
from __future__ import annotations

import json
import math
import os
import re
import stat
from pathlib import Path
from typing import Any

import numpy as np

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
    """A refused value and why; `value` is what stands in the document (the marker itself,
    put there by a parser hook, or the parsed number), so that its field can be named."""

    def __init__(self, reason: str, value: Any = None) -> None:
        self.reason = reason
        self.value = self if value is None else value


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
    refused: list[_Bad] = []  # filled by the hooks; the document is walked only if needed

    def bad(reason: str) -> _Bad:
        refused.append(_Bad(reason))
        return refused[-1]

    def unique(pairs: list[tuple[str, Any]]) -> Any:
        out = dict(pairs)
        if len(out) == len(pairs):
            return out
        seen: set[str] = set()
        dup = next(k for k, _ in pairs if k in seen or seen.add(k))
        return bad(f"key {json.dumps(dup)[:40]} appears twice in one object")

    try:
        data = json.loads(text, object_pairs_hook=unique, parse_constant=lambda name: bad(
            f"{name} is not a JSON number (use a finite number)"))
    except json.JSONDecodeError as exc:
        raise InputFileError(source, f"line {exc.lineno} column {exc.colno}",
                             f"invalid JSON: {exc.msg}") from None
    except RecursionError:
        raise InputFileError(source, "file", f"JSON nested more than {max_depth} levels") \
            from None
    except ValueError:  # Python's own bound on an integer's digits
        raise InputFileError(source, "file", f"an integer of more than {MAX_INT_DIGITS} "
                                             "digits") from None
    bare = _STRING.sub('""', text)  # the text without the contents of its strings
    if _depth(bare) > max_depth:
        raise InputFileError(source, "file", f"JSON nested more than {max_depth} levels")
    if not refused and _SUSPECT.search(bare):  # only then can a number be out of range
        refused.extend(_out_of_range(data))
    if refused:
        raise InputFileError(source, _find(data, refused[0].value), refused[0].reason)
    return data


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
# a literal that may not fit: 3-digit exponents (1e400) or more than MAX_INT_DIGITS digits
_SUSPECT = re.compile(r"[eE][+-]?\d{3}|\d{%d}" % (MAX_INT_DIGITS + 1))
_OPEN = np.frombuffer(b"[{", dtype=np.uint8)
_CLOSE = np.frombuffer(b"]}", dtype=np.uint8)


def _depth(bare: str) -> int:
    """Levels of lists and objects in JSON text whose strings are emptied."""
    raw = np.frombuffer(bare.encode("utf-8"), dtype=np.uint8)
    step = np.isin(raw, _OPEN).astype(np.int32) - np.isin(raw, _CLOSE).astype(np.int32)
    return int(np.cumsum(step).max(initial=0))


def _out_of_range(data: Any) -> list[_Bad]:
    """The first number that JSON may hold but this program does not: infinite once parsed
    (1e400) or an integer of more than MAX_INT_DIGITS digits."""
    stack = [data]
    while stack:
        value = stack.pop()
        if isinstance(value, dict):
            stack.extend(value.values())
        elif isinstance(value, list):
            stack.extend(value)
        elif isinstance(value, float) and not math.isfinite(value):
            return [_Bad("a number too large for a float", value)]
        elif isinstance(value, int) and len(str(abs(value))) > MAX_INT_DIGITS:
            return [_Bad(f"an integer of more than {MAX_INT_DIGITS} digits", value)]
    return []


def _find(data: Any, target: Any) -> str:
    """The field path of the value `target` is (iterative: any depth is safe)."""
    stack: list[tuple[Any, tuple]] = [(data, ())]
    while stack:
        value, path = stack.pop()
        if value is target:
            return _spell(path)
        if isinstance(value, dict):
            stack.extend((v, (*path, k)) for k, v in reversed(value.items()))
        elif isinstance(value, list):
            stack.extend((v, (*path, i)) for i, v in reversed(list(enumerate(value))))
    return "(top level)"


def _spell(path: tuple) -> str:
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else (f".{key}" if out else str(key))
    return out or "(top level)"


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
