"""The planner service: the asyncio shell that answers robots' `plan_request`s on `plan`.

The planning is `LegPlanner` (legs.py), the same sans-IO core lifelong planning uses: every
robot's planned path stays reserved and its end cell held until it asks again; a request says
where the robot stands and since when, and that is what gets reserved before its next leg is
planned (a robot that stopped early, or never got an earlier reply, is not left reserved on a
path it does not follow). The shell adds what only a transport needs: decoding, replies, and
dropping a robot's stale requests (one older than a request of it already served, e.g. a
delayed duplicate or a request it gave up on and re-sent), which would otherwise release the
path the robot is following.
"""
from __future__ import annotations

from .legs import Leg, LegPlanner

__all__ = ["Leg", "LegPlanner", "PlannerService"]


class PlannerService:
    """Answers `plan_request` messages on the `plan` topic of a transport."""

    def __init__(self, planner: LegPlanner, transport, sender, decoder) -> None:
        self.planner = planner
        self.transport = transport
        self.sender = sender
        self.decoder = decoder
        self.stale = 0
        self._latest: dict[int, tuple[int, int]] = {}  # robot -> (incarnation, seq) served
        self._sub = transport.serve("plan", self._handle)

    def _reply(self, agent: int, leg: Leg, t: float) -> bytes:
        body = {"agent": agent, "ok": leg.ok, "moves": [list(m) for m in leg.moves],
                "tick": leg.tick, "solver": "lifelong-astar", "reason": leg.reason}
        return self.sender.encode("plan_reply", body, t)

    async def _handle(self, payload: bytes) -> bytes:
        msg = self.decoder.decode(payload)
        if msg is None or msg.type != "plan_request":
            return self._reply(-1, Leg(False, reason="not a valid plan_request"), 0.0)
        b = msg.body
        agent, t0 = int(b["agent"]), float(b["t0"])
        order = (msg.inc, msg.seq)
        if order <= self._latest.get(agent, (-1, -1)):
            self.stale += 1
            return self._reply(agent, Leg(False, reason="stale request"), t0)
        self._latest[agent] = order
        leg = self.planner.request(agent, int(b["size"]), int(b["speed"]),
                                   (int(b["start"][0]), int(b["start"][1])), t0,
                                   [(int(x), int(y)) for x, y in b["targets"]],
                                   float(b.get("hold_until", 0.0)))
        return self._reply(agent, leg, t0)

    async def close(self) -> None:
        self._sub.cancel()
