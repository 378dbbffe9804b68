"""Which pieces an Alg. 3 group stands for: an auction item names a group by its smallest
member only, so the page forms the groups as every robot does (a pure function of the
orders and the swarm's config) to give each member the state of the group it is in."""
from __future__ import annotations

from gcbha.agents.member import SwarmMember
from gcbha.agents.reach import Reach
from gcbha.scenarios.model import Instance
from gcbha.swarm.options import SwarmOptions


def group_members(instance: Instance, options: SwarmOptions) -> dict[int, tuple[int, ...]]:
    """Group id -> the ids of its pieces, for every group of two or more that the robots of
    this run auction (none if the algorithm does not group)."""
    if not instance.agents or not instance.tasks:
        return {}
    member = SwarmMember(instance.agents[0], instance.agents, options.distance(instance),
                         options.swarm_config(instance), reach=Reach(instance.grid))
    member.on_tasks(list(instance.tasks), 0.0)
    return {j: tuple(m.id for m in t.members) for j, t in member.core.items.items()
            if t.members}
