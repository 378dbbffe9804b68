"""The in-process swarm: the memory bus, the planner service and the robots on one loop."""
from __future__ import annotations

from gcbha.swarm.service import LegPlanner, PlannerService
from gcbha.scenarios.model import Instance
from gcbha.transport.messages import Decoder, Sender

from .run import ProgressFn, SwarmOptions, run_swarm
from .scenario import Scenario


async def run_inprocess(instance: Instance, options: SwarmOptions, scenario: Scenario,
                        progress: ProgressFn | None = None):
    def planner(endpoint, clock) -> PlannerService:
        return PlannerService(LegPlanner(instance.grid, instance.agents), endpoint,
                              Sender(options.swarm, "planner", 0, options.swarm_key),
                              Decoder(options.swarm, key=options.swarm_key), clock=clock,
                              notice_every_s=options.time_unit)

    return await run_swarm(instance, options, scenario, planner, progress)
