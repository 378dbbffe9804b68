"""One schema for the swarm's options: a dataclass field declared with `option(...)` carries
its flag, type, help and the commands that take it, and one declared with `nested(...)`
holds a dataclass whose fields carry theirs (a process's configuration holds the swarm's
options). From it come a parser's flags (`add_flags`), the field values a parsed command
line gives (`from_args`), and the arguments that give a child process the same values
(`to_argv`, the inverse of `from_args`), in the order the fields are declared."""
from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Any


class Role(StrEnum):
    """Which command takes a flag: the launcher (`gcbha swarm`), or a swarm process
    (`gcbha agent`, `gcbha planner`: what the launcher passes its children)."""

    LAUNCHER = "launcher"
    PROCESS = "process"


BOTH = frozenset(Role)
_UNSET = object()


@dataclass(frozen=True)
class Flag:
    """A field's flag: its name, how its text is read (`type`, or one of `choices`), what
    it says, and for which roles; `flag_default` when the flag's default is not the field's."""

    name: str
    help: str
    type: Callable[[str], Any] | None = None
    choices: tuple[str, ...] | None = None
    metavar: str | None = None
    roles: frozenset[Role] = BOTH
    flag_default: Any = _UNSET
    process_help: str | None = None  # the process's help, when it is not the launcher's
    # given to child processes (False: a secret, passed by environment, or an input the
    # launcher passes in another form)
    passed: bool = True
    required: bool = False
    repeat: bool = False  # a tuple, one flag per value (`--flag=value`), None when not given
    negative: bool = False  # a switch that turns a field True by default off


    def help_for(self, role: Role) -> str:
        return self.process_help if role is Role.PROCESS and self.process_help else self.help


def option(default: Any, flag: str, help: str, **kw: Any) -> Any:
    """A dataclass field with its flag (`Flag`'s fields as keywords)."""
    return dataclasses.field(default=default, metadata={"flag": Flag(flag, help, **kw)})


def nested(cls: type) -> Any:
    """A dataclass field holding a `cls` (its default: `cls()`) whose fields' flags are
    this dataclass's too, in the field's place."""
    return dataclasses.field(default_factory=cls, metadata={"nested": cls})


def _fields(cls: type, role: Role) -> Iterator[tuple[dataclasses.Field, Flag | type]]:
    """The fields of dataclass `cls` with a flag for `role` or a nested schema, in order."""
    for f in dataclasses.fields(cls):
        flag = f.metadata.get("flag")
        if flag is not None and role in flag.roles:
            yield f, flag
        elif "nested" in f.metadata:
            yield f, f.metadata["nested"]


def flags_of(cls: type, role: Role) -> Iterator[tuple[dataclasses.Field, Flag]]:
    """The fields of dataclass `cls` that have a flag for `role`, in declaration order."""
    for f, flag in _fields(cls, role):
        if isinstance(flag, Flag):
            yield f, flag


def add_flags(parser: argparse.ArgumentParser, cls: type, role: Role) -> None:
    """Declare the flags of `cls` that `role` takes (a bool field is a switch), and those of
    its nested schemas in their place."""
    for f, flag in _fields(cls, role):
        if not isinstance(flag, Flag):
            add_flags(parser, flag, role)
            continue
        default = f.default if flag.flag_default is _UNSET else flag.flag_default
        kw: dict[str, Any] = {"dest": f.name, "help": flag.help_for(role)}
        if isinstance(default, bool):
            action = "store_false" if flag.negative else "store_true"
            parser.add_argument(flag.name, action=action, **kw)
            continue
        for key in ("type", "choices", "metavar"):
            if getattr(flag, key) is not None:
                kw[key] = getattr(flag, key)
        if flag.required:
            kw["required"] = True
        else:
            kw["default"] = default
        parser.add_argument(flag.name, action="append" if flag.repeat else None, **kw)


def from_args(cls: type, args: argparse.Namespace, role: Role) -> dict[str, Any]:
    """The values of `cls`'s fields that `role`'s flags gave (keywords for `cls`; a nested
    schema's are `from_args` of its class)."""
    values = {f.name: getattr(args, f.name) for f, _ in flags_of(cls, role)}
    for f, flag in flags_of(cls, role):
        if flag.repeat and values[f.name] is not None:
            values[f.name] = tuple(values[f.name])
    return values


def to_argv(obj: Any, role: Role = Role.PROCESS) -> list[str]:
    """The flags that give a `role` command the field values of `obj` (and of its nested
    schemas, in their place): a value that is None or a switch at its default is left out,
    a float keeps every digit, a repeated flag is written `--flag=value` per value."""
    argv: list[str] = []
    for f, flag in _fields(type(obj), role):
        value = getattr(obj, f.name)
        if not isinstance(flag, Flag):
            argv += to_argv(value, role)
            continue
        if flag.negative and isinstance(value, bool):
            value = not value
        if not flag.passed or value is None or value is False:
            continue
        if flag.repeat:
            argv += [f"{flag.name}={v}" for v in value]
        elif value is True:
            argv.append(flag.name)
        elif isinstance(value, Enum):
            argv += [flag.name, str(value.value)]
        elif isinstance(value, float):
            argv += [flag.name, repr(value)]
        else:
            argv += [flag.name, str(value)]
    return argv
