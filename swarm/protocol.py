"""The swarm's protocol: every message type of a swarm, with its topic, its sender, who
receives it and what a receiver demands of it before it counts (docs/protocol.md is its
prose). The bodies are declared by their owners (the robots' in agents/protocol.py, the
processes' in swarm/summary.py); this module joins them into `PROTOCOL`, the one table
every sender and decoder of a swarm is made with."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from types import MappingProxyType

from gcbha.agents import protocol as robot
from gcbha.transport.messages import Body, Decoder, Sender

from . import summary


class Origin(Enum):
    """Who may send a message type: the value is what its `src` must be (`robot`: a robot's
    id, an int)."""

    LAUNCHER = robot.LAUNCHER
    PLANNER = robot.PLANNER
    ROBOT = "robot"  # a robot, or the robot process speaking for it


@dataclass(frozen=True)
class MessageType:
    """One message type of the swarm: its body, topic (under `gcbha/<swarm>/`), sender,
    receivers, and the rule a receiver holds it to before it counts."""

    name: str
    body: type[Body]
    topic: str
    sender: Origin
    receivers: str
    counts_if: str


MESSAGES: tuple[MessageType, ...] = (
    MessageType("tasks", robot.Tasks, "tasks", Origin.LAUNCHER, "robots",
                "src is the launcher"),
    MessageType("state", robot.State, "state", Origin.ROBOT,
                "robots, the launcher's observer",
                "src is a robot of this fleet other than the receiver; the stamps fit the "
                "fleet"),
    MessageType("delivery", robot.Delivery, "delivery", Origin.ROBOT,
                "robots, the launcher's observer",
                "src is the body's agent (a robot speaks for itself)"),
    MessageType("plan_request", robot.PlanRequest, "plan", Origin.ROBOT, "the planner service",
                "src is the body's agent, a robot of the fleet; (inc, seq) newer than its "
                "last request"),
    MessageType("plan_reply", robot.PlanReply, "plan", Origin.PLANNER, "the robot that asked",
                "src is the planner"),
    MessageType("plan_ack", robot.PlanAck, "plan_ack", Origin.ROBOT,
                "the planner service, the launcher's collector",
                "src is the body's agent; the planner confirms only the latest request's t0"),
    MessageType("replan", robot.Replan, "replan", Origin.PLANNER, "robots",
                "src is the planner"),
    MessageType("start", summary.Start, "start", Origin.LAUNCHER,
                "robot and planner processes",
                "src is the launcher; fresh (sent within the start skew of the clock)"),
    MessageType("stop", summary.Stop, "stop", Origin.LAUNCHER, "robot and planner processes",
                "src is the launcher"),
    MessageType("summary", summary.Summary, "summary", Origin.ROBOT,
                "the launcher's collector",
                "src is the body's agent; a final summary is the last kept for that "
                "incarnation"),
)

PROTOCOL: Mapping[str, type[Body]] = MappingProxyType({m.name: m.body for m in MESSAGES})
"""Every message type of a swarm -> its body: the robots' and the processes'."""


def make_sender(swarm: str, src: int | str, inc: int, key: str | bytes | None, run: str | None
                ) -> Sender:
    """A sender of this swarm's messages."""
    return Sender(swarm, src, inc, key, run or "", protocol=PROTOCOL)


def make_decoder(swarm: str, key: str | bytes | None, run: str | None) -> Decoder:
    """A decoder of this swarm's messages (of run `run`; None: of any run until told)."""
    return Decoder(swarm, key=key, run=run, protocol=PROTOCOL)
