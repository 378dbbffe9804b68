"""Agents, tasks and instances: the plain data every other package works on."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from .grid import Cell, GridMap
from .warehouse import Layout

GENERAL = "general"
SPECIAL = "special"
VALUE_PER_REQUEST = 10.0  # Table III: a task is worth 10 per unit of request ...
UNIFORM_VALUE = 100.0  # ... or 100, every task alike, when capacities are ignored


def default_value(request: float, capacity: bool = True) -> float:
    """A task's value by Table III's rule (the generator's, and a file's default)."""
    return VALUE_PER_REQUEST * request if capacity else UNIFORM_VALUE


@dataclass(frozen=True)
class Agent:
    """A robot. `speed` is in cells per time unit; `size` is its k×k footprint (top-left anchor)."""

    id: int
    pos: Cell
    capacity: float = 100.0
    cargo: tuple[str, ...] = (GENERAL,)
    speed: int = 1
    size: int = 1

    def carries(self, cargo: str) -> bool:
        return cargo in self.cargo

    def covers(self, anchor: Cell, target: Cell) -> bool:
        """True when `target` lies inside the footprint anchored at `anchor`."""
        return (anchor[0] <= target[0] < anchor[0] + self.size
                and anchor[1] <= target[1] < anchor[1] + self.size)


@dataclass(frozen=True)
class Task:
    """A pickup-and-delivery job. A piece of a decomposed task keeps its parent's id in `parent`;
    a group (Alg. 3) is a virtual task whose `members` are the real tasks it stands for."""

    id: int
    pickup: Cell
    delivery: Cell
    t_start: float
    t_end: float
    request: float
    cargo: str = GENERAL
    value: float = 0.0
    parent: int | None = None
    members: tuple["Task", ...] = ()

    @property
    def root(self) -> int:
        """The id of the original order this task belongs to."""
        return self.id if self.parent is None else self.parent

    def real_tasks(self) -> tuple["Task", ...]:
        return self.members if self.members else (self,)


@dataclass(frozen=True)
class Params:
    lam: float = 0.1
    request_group: float = 50.0
    capacity: bool = True  # False: capacities are ignored (Exp. 1's "no capacity" mode)


@dataclass
class Instance:
    grid: GridMap
    agents: list[Agent]
    tasks: list[Task]
    params: Params = field(default_factory=Params)
    layout: Layout | None = None
    # how the instance was made (generator name and arguments, seed); not part of its contents:
    # two instances with the same map, agents, tasks and params are the same instance
    generator: dict[str, Any] | None = field(default=None, compare=False)

    def agent(self, agent_id: int) -> Agent:
        for a in self.agents:
            if a.id == agent_id:
                return a
        raise KeyError(agent_id)

    def task(self, task_id: int) -> Task:
        for t in self.tasks:
            if t.id == task_id:
                return t
        raise KeyError(task_id)

    def with_params(self, **changes) -> "Instance":
        return replace(self, params=replace(self.params, **changes))

    @property
    def max_speed(self) -> int:
        return max((a.speed for a in self.agents), default=1)
