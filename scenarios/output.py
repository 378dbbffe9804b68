"""The one way a command writes a file (`-o`, `--report`, figures, animations, instances,
plans, tables): checked before any work, written whole or not at all, never in the place of
something that is not a file.

- `check_output(path)` refuses, in one line naming the path, a folder, a missing or
  unwritable folder, or a path through something that is not a folder (`gcbha.flags`
  calls it when the command line is parsed).
- A regular file or a new path is written atomically: to a temporary file beside it, then
  renamed over it (readers see the old file or the whole new one; a file's permissions are
  kept; a symbolic link keeps pointing at the file it names, which is replaced).
- Anything else that exists (a character device such as /dev/null, a named pipe, a socket)
  is written in place and never replaced by a regular file; a named pipe nobody reads is
  refused at once rather than waited on. `-` is standard output, written in place.
- On any failure (a full disk, a permission, an interrupt) no temporary file is left
  behind, and the error is an `OutputError`: one line `path: cannot write: reason`.
"""
from __future__ import annotations

import errno
import json
import os
import secrets
import stat
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

STDOUT = "-"


class OutputError(OSError):
    """An output that cannot be written; `str()` is one line naming the path."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path, self.reason = str(path), " ".join(str(reason).split())
        super().__init__(f"{self.path}: cannot write: {self.reason}")

    def __str__(self) -> str:
        return f"{self.path}: cannot write: {self.reason}"


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _stat(path: Path, shown: str | Path) -> os.stat_result | None:
    try:
        return os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:  # a path through a file (ENOTDIR), a loop of links, ...
        raise OutputError(shown, _reason(exc)) from None


def _folder_writable(folder: Path, shown: str | Path) -> None:
    info = _stat(folder, shown)
    if info is None:
        raise OutputError(shown, f"no such folder {folder}")
    if not stat.S_ISDIR(info.st_mode):
        raise OutputError(shown, f"{folder} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(shown, f"the folder {folder} is not writable")


def _target(path: str | Path) -> tuple[Path, os.stat_result | None]:
    """The file `path` names (links followed) and what is there now; a folder is refused."""
    target = Path(os.path.realpath(path))
    info = _stat(target, path)
    if info is not None and stat.S_ISDIR(info.st_mode):
        raise OutputError(path, "is a folder, not a file")
    return target, info


def check_output(path: str | Path) -> None:
    """Refuse at once what `write_*` could not write (see the module docstring)."""
    if str(path) == STDOUT:
        return
    target, info = _target(path)
    if info is not None and not stat.S_ISREG(info.st_mode):
        if not os.access(target, os.W_OK):
            raise OutputError(path, "not writable")
        return  # written in place
    _folder_writable(target.parent, path)


def check_output_dir(path: str | Path) -> None:
    """Refuse a folder that could not be made or written into: an existing one must be a
    writable folder; a missing one needs its nearest existing ancestor to be."""
    target = Path(os.path.realpath(path))
    while True:
        info = _stat(target, path)
        if info is not None:
            if not stat.S_ISDIR(info.st_mode):
                raise OutputError(path, f"{target} is not a folder")
            if not os.access(target, os.W_OK | os.X_OK):
                raise OutputError(path, f"the folder {target} is not writable")
            return
        target = target.parent


@contextmanager
def writing(path: str | Path) -> Iterator[IO[bytes]]:
    """A binary file to write `path` through (see the module docstring); what is written
    becomes `path` when the block ends without an exception."""
    if str(path) == STDOUT:
        try:
            yield sys.stdout.buffer
            sys.stdout.buffer.flush()
        except OSError as exc:
            raise OutputError("standard output", _reason(exc)) from None
        return
    target, info = _target(path)
    if info is not None and not stat.S_ISREG(info.st_mode):
        with _in_place(target, path) as f:
            yield f
        return
    tmp = target.with_name(f".{target.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    mode = stat.S_IMODE(info.st_mode) if info is not None else 0o666
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    except OSError as exc:
        raise OutputError(path, _reason(exc)) from None
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        if info is not None:
            os.chmod(tmp, mode)  # (the umask applied at creation)
        os.replace(tmp, target)
    except OSError as exc:
        raise OutputError(path, _reason(exc)) from None
    finally:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass  # renamed: the usual end


@contextmanager
def _in_place(target: Path, shown: str | Path) -> Iterator[IO[bytes]]:
    """A device, a named pipe or a socket, opened for writing as it is (no O_CREAT, no
    rename). Opened without blocking, so that a pipe with no reader fails at once."""
    try:
        fd = os.open(target, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise OutputError(shown, "a named pipe nobody reads" if exc.errno == errno.ENXIO
                          else _reason(exc)) from None
    os.set_blocking(fd, True)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
    except OSError as exc:
        raise OutputError(shown, _reason(exc)) from None


def write_bytes(path: str | Path, data: bytes) -> None:
    with writing(path) as f:
        f.write(data)


def write_text(path: str | Path, text: str) -> None:
    write_bytes(path, text.encode())


def write_json(path: str | Path, data: Any) -> None:
    write_text(path, json.dumps(data, indent=1) + "\n")
