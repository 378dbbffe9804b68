"""A robot put together: its `SwarmMember` and the `RobotActor` that drives it (the drive and
the plan client are the actor's), from what the robots of one fleet share. The in-process
fleet and a robot process assemble their robots here alike."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gcbha.agents.member import SwarmMember
from gcbha.agents.reach import Reach
from gcbha.agents.swarm_config import SwarmConfig
from gcbha.planner.distance import Estimator, Exact
from gcbha.scenarios.model import Agent, Instance
from gcbha.scenarios.sight import Sight
from gcbha.transport.base import Transport
from gcbha.transport.faults import FaultModel
from gcbha.transport.messages import Decoder, Sender

from .actor import RobotActor
from .options import SwarmOptions
from .run import parking
from .protocol import make_sender


@dataclass
class FleetParts:
    """What every robot of a fleet (or of one process of a Zenoh fleet) shares: the
    estimator and its memo, the swarm's config, the exact travel bound, the homes, one
    Alg. 3 grouping per announcement batch, one labelling per footprint, and the link
    faults with the map's line of sight for a radio that shelves shadow."""

    instance: Instance
    options: SwarmOptions
    decoder: Decoder
    estimator: Estimator
    config: SwarmConfig
    travel: Exact
    homes: dict[int, tuple[int, int]]
    groupings: dict = field(default_factory=dict)
    reach: Reach | None = None
    link: FaultModel = field(default_factory=FaultModel)
    sight: Sight | None = None

    @classmethod
    def of(cls, instance: Instance, options: SwarmOptions, decoder: Decoder,
           link: FaultModel | None = None) -> FleetParts:
        """The parts of a fleet whose links fail as `link` says (on the loop's clock)."""
        link = link or FaultModel()
        return cls(instance, options, decoder, options.distance(instance),
                   options.swarm_config(instance, hops=not link.radio.full),
                   Exact(instance.grid), parking(instance), reach=Reach(instance.grid),
                   link=link,
                   sight=None if link.radio.shelves is None else Sight(instance.grid))

    def sender(self, rid: int, inc: int) -> Sender:
        """What robot `rid`'s incarnation `inc` signs and stamps its messages with."""
        o = self.options
        return make_sender(o.swarm, rid, inc, o.swarm_key, o.run)

    def robot(self, agent: Agent, inc: int, started: float, transport: Transport,
              sender: Sender, plan_timeout: float | None = None) -> RobotActor:
        """Robot `agent` (standing where `agent.pos` says), incarnation `inc`, that joined
        at `started` (time units); `plan_timeout` in time units (None: the actor's)."""
        o = self.options
        member = SwarmMember(agent, self.instance.agents, self.estimator, self.config,
                             inc=inc, started=started, home=self.homes[agent.id],
                             groupings=self.groupings, reach=self.reach)
        timeout: dict[str, Any] = {} if plan_timeout is None else {"plan_timeout": plan_timeout}
        return RobotActor(member, transport, sender, self.decoder, o.time_unit,
                          travel=self.travel, max_skew=2 * o.dead_after, **timeout)
