"""Which cells an agent's footprint can reach: connected components of its move graph.

Estimates such as Euclid or Eq. 8 are finite between any two cells, so an allocator using them
would happily send a 2×2 robot to a cell no 2×2 footprint can cover (a snapped group position
in a one-cell gap). One component labelling per footprint size answers every such question.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from gcbha.planner.distance import Exact
from gcbha.scenarios.grid import Cell, GridMap
from gcbha.scenarios.model import Agent, Task


@dataclass
class Reach:
    grid: GridMap
    _exact: Exact = field(init=False, repr=False)
    _known: dict[tuple[Cell, int, int], tuple[Task, bool]] = field(default_factory=dict,
                                                                   repr=False)
    # (item id, footprint) -> (item, the components from which every point of it is reached)
    _labels: dict[tuple[int, int], tuple[Task, frozenset[int]]] = field(default_factory=dict,
                                                                        repr=False)

    def __post_init__(self) -> None:
        self._exact = Exact(self.grid)

    def cell(self, start: Cell, target: Cell, size: int) -> bool:
        """A footprint anchored at `start` can move until it covers `target`."""
        here = self._label(start, size)
        return here >= 0 and here in self._covering(target, size)

    def _label(self, start: Cell, size: int) -> int:
        """The component of an anchor (-1: the footprint does not fit there)."""
        x, y = start
        if not (0 <= x < self.grid.width and 0 <= y < self.grid.height):
            return -1
        return int(self.grid.components(size)[y, x])

    def _covering(self, target: Cell, size: int) -> set[int]:
        """The components from which a footprint can come to cover `target`."""
        lab = self.grid.components(size)
        return {int(lab[ay, ax]) for ax, ay in self._exact.anchors_covering(target, size)}

    def __call__(self, agent: Agent, item: Task) -> bool:
        """The agent can reach every pickup and delivery of the item's real tasks (kept by
        start, footprint and item: every auction of an allocation asks again)."""
        key = (agent.pos, agent.size, item.id)
        got = self._known.get(key)
        if got is None or got[0] is not item:
            got = self._known[key] = (item, self._reaches(agent, item))
        return got[1]

    def _reaches(self, agent: Agent, item: Task) -> bool:
        key = (item.id, agent.size)
        got = self._labels.get(key)
        if got is None or got[0] is not item:
            labels = None
            for t in item.real_tasks():
                for c in (t.pickup, t.delivery):
                    here = self._covering(c, agent.size)
                    labels = here if labels is None else labels & here
            got = self._labels[key] = (item, frozenset(labels or ()))
        here = self._label(agent.pos, agent.size)
        return here >= 0 and here in got[1]
