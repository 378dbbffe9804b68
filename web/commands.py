"""What a browser may send over the WebSocket, sans-IO: a text frame is parsed into one
command or refused with a reason (the server drops and counts it). Nothing here can change
a run other than the pace of the in-process virtual clock."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

MAX_FRAME = 1024  # bytes of one frame from a browser
MIN_SPEED, MAX_SPEED = 0.1, 10_000.0  # time units per wall second


class BadFrame(ValueError):
    """A frame that is not a command; `str()` is the reason it is counted under."""


@dataclass(frozen=True)
class Select:
    """Send this robot's details."""

    robot: int


@dataclass(frozen=True)
class Speed:
    """Run the virtual clock at `rate` time units per wall second (None: as fast as it can)."""

    rate: float | None


@dataclass(frozen=True)
class Pause:
    paused: bool


@dataclass(frozen=True)
class Seek:
    """Show a finished run at time `t`."""

    t: float


Command = Select | Speed | Pause | Seek


def parse(text: str) -> Command:
    if len(text.encode()) > MAX_FRAME:
        raise BadFrame("frame too long")
    try:
        data = json.loads(text)
    except ValueError:
        raise BadFrame("not JSON") from None
    if not isinstance(data, dict) or len(data) != 1:
        raise BadFrame("not an object of one command")
    (key, value), = data.items()
    if key == "robot":
        if type(value) is not int or value < 0:
            raise BadFrame("robot: not a robot id")
        return Select(value)
    if key == "speed":
        if value == "max":
            return Speed(None)
        if type(value) not in (int, float) or not math.isfinite(value) \
                or not MIN_SPEED <= value <= MAX_SPEED:
            raise BadFrame(f"speed: not in [{MIN_SPEED:g}, {MAX_SPEED:g}] or max")
        return Speed(float(value))
    if key == "pause":
        if type(value) is not bool:
            raise BadFrame("pause: not true or false")
        return Pause(value)
    if key == "seek":
        if type(value) not in (int, float) or not math.isfinite(value):
            raise BadFrame("seek: not a finite time")
        return Seek(float(value))
    raise BadFrame("unknown command")
