"""What the server streams: the running swarm (`LiveSource`, the run's `Watch`: fed on the
run's loop, read by the server's thread, under one lock) or a finished report
(`ReplaySource`: each browser at its own time)."""
from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass
from typing import Any

from gcbha.transport.clock import Pace
from gcbha.transport.messages import Message

from .commands import BadFrame, Command, Pause, Seek, Select, Speed
from .links import robot_drops
from .live import LiveModel
from .replay import ReplayModel


@dataclass
class Session:
    """One browser: the time it looks at (a report) and the robot it follows."""

    t: float = 0.0


class LiveSource:
    """A running swarm. `pace` is the in-process virtual clock's (None on the wall clock:
    nobody can change its pace). The run's wall time counts from the first message or watch
    period it hears of."""

    live = True

    def __init__(self, model: LiveModel, pace: Pace | None = None) -> None:
        self.model = model
        self.pace = pace
        self._speed = pace.rate if pace is not None else None  # the rate a pause resumes at
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wall0: float | None = None  # (time.monotonic) when the run was first heard of

    # --- the run's side (`swarm.run.Watch`) ------------------------------------------
    def on_message(self, msg: Message) -> None:
        if self._wall0 is None:
            self._wall0 = time.monotonic()
        with self._lock:
            self.model.on_message(msg)

    def on_tick(self, now: float, line: dict, live: set[int],
                consensus_at: float | None, fleet: Any = None) -> None:
        """A watch period; `fleet` (read here, on the run's loop) tells what its links
        dropped."""
        if self._loop is None:
            self._loop = asyncio.get_running_loop()
        if self._wall0 is None:
            self._wall0 = time.monotonic()
        drops = robot_drops(fleet) if fleet is not None else None
        with self._lock:
            self.model.on_tick(now, line, live, consensus_at)
            if drops is not None:
                self.model.on_drops(drops)

    def end(self) -> None:
        with self._lock:
            self.model.end()

    # --- the server's side -----------------------------------------------------------
    def hello(self) -> dict:
        return {"kind": "hello", "mode": "live", "scene": self.model.scene,
                "clock": self._clock()}

    def _clock(self) -> dict:
        if self.pace is None:
            return {"virtual": False}
        return {"virtual": True, "speed": self._speed, "paused": self.pace.rate == 0}

    def snapshot(self, session: Session) -> dict:
        with self._lock:
            return self.model.snapshot()

    def frame(self) -> dict | None:
        wall = 0.0 if self._wall0 is None else time.monotonic() - self._wall0
        with self._lock:
            return self.model.frame(wall)

    def command(self, cmd: Command, session: Session) -> dict | None:
        if isinstance(cmd, Select):
            with self._lock:
                return self.model.detail(cmd.robot)
        if isinstance(cmd, Seek):
            raise BadFrame("seek: only for a finished run")
        if self.pace is None:
            raise BadFrame("pace: the run is on the wall clock")
        if isinstance(cmd, Speed):
            self._speed = cmd.rate
            if self.pace.rate != 0:
                self.pace.set(cmd.rate)
        elif isinstance(cmd, Pause):
            self.pace.set(0.0 if cmd.paused else self._speed)
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(lambda: None)  # (a paused loop looks again now)
            except RuntimeError:
                pass  # (the run's loop closed meanwhile)
        return {"kind": "clock", "clock": self._clock()}


class ReplaySource:
    """A finished run: every browser scrubs its own timeline."""

    live = False

    def __init__(self, model: ReplayModel) -> None:
        self.model = model

    def hello(self) -> dict:
        return {"kind": "hello", "mode": "report", "scene": self.model.scene,
                "paths": self.model.paths(), "end": self.model.end, "clock": {"virtual": False}, "source": self.model.source}

    def snapshot(self, session: Session) -> dict:
        return self.model.snapshot(session.t)

    def frame(self) -> dict | None:
        return None

    def command(self, cmd: Command, session: Session) -> dict | None:
        if isinstance(cmd, Seek):
            session.t = min(max(0.0, cmd.t), self.model.end)
            return self.model.snapshot(session.t)
        if isinstance(cmd, Select):
            return self.model.detail(cmd.robot, session.t)
        raise BadFrame("pace: a finished run has no clock to set")
