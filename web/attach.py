"""The web view of a `gcbha swarm` run (`--web`): its source, its server and, on the
in-process virtual clock, the pace the page sets."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

from gcbha.scenarios.model import Instance
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.run import real_tasks
from gcbha.transport.clock import Pace

from .groups import group_members
from .live import LiveModel
from .server import WebServer, web_token
from .sources import LiveSource

DEFAULT_SPEED = 10.0  # time units per wall second the virtual clock starts at
LINGER_S = 0.5  # wall seconds the last frame has to reach the browsers after the run


@dataclass
class LiveView:
    source: LiveSource
    server: WebServer
    pace: Pace | None  # the virtual clock's (None: the run is on the wall clock)

    def close(self) -> str | None:
        """Tell the browsers the run is over, then stop; a line to say if frames were
        dropped or refused (None otherwise)."""
        self.source.end()
        time.sleep(LINGER_S)
        self.server.stop()
        s = self.server.stats
        if not (s.dropped or s.refused):
            return None
        refused = ", ".join(f"{n} {why}" for why, n in sorted(s.refused.items()))
        return (f"web view: {s.frames} frames sent, {s.dropped} dropped (slow browsers)"
                + (f"; refused: {refused}" if refused else ""))


def live_view(instance: Instance, options: SwarmOptions, address: tuple[str, int],
              virtual: bool, speed: float | None = None) -> LiveView:
    """Start serving the run's page (`WebError` when it cannot listen). `speed` (time units
    per wall second, inf: unpaced) applies on the virtual clock only; a swarm key asks for
    a token in the URL."""
    pace = None
    if virtual:
        rate = DEFAULT_SPEED if speed is None else speed
        pace = Pace(None if math.isinf(rate) else rate)
    pieces = {t.id: t for t in real_tasks(instance)}
    model = LiveModel(instance, pieces, options.online, group_members(instance, options))
    source = LiveSource(model, pace)
    token = web_token(options.swarm_key) if options.swarm_key else None
    server = WebServer(source, address[0], address[1], token)
    server.start()
    return LiveView(source, server, pace)
