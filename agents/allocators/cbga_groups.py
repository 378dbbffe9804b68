"""CBGA as Hunt et al. (2014, "A consensus-based grouping algorithm for multi-agent cooperative
task allocation with complex requirements", Cognitive Computation 6(3)) define it: the allocator
`cbga-hunt`, beside the paper's `cbga` (auction.py), which decomposes large tasks first (Alg. 2)
and auctions every piece to a single winner.

Here a task is never decomposed. A task that no single carrier can take (its request exceeds
the largest capacity among the agents carrying its cargo) needs `q_j = ceil(request / c)`
agents, `c` the smallest carrier capacity, each carrying an equal share `request / q_j` (so any
carrier may take a share); every other task needs one agent. When capacities are ignored every
task needs one agent.

- Winning-bids matrix. Every agent holds a tasks × agents matrix of bids (row `m`: the bids
  agent `m` has placed, as far as this agent knows) and, per agent `m`, the version of `m`'s row
  it holds. The winners of task `j` are the `q_j` highest bids in column `j` (ties to the lower
  id).
- Bundle construction (as in CBBA, on Eq. 9 with best insertion): an agent adds the task whose
  marginal gain is largest among those where that gain would place it among the winners: fewer
  than `q_j` bids, or it beats the weakest winner. Its share must fit its remaining capacity.
- Consensus (Hunt et al.'s rule: the most recent information about each agent wins). Only agent
  `m` writes its row, and it bumps the row's version whenever it changes it; a receiver replaces
  its copy of row `m` when the sender's version is newer (row versions, a monotone counter per
  owner, stand in for the timestamps `s_m`, so two changes in one round stay ordered). Then an
  agent no longer among the winners of a task in its bundle releases it and every task after it
  (their bids assumed the old path), and bumps its own version.

Each converged trip is unpacked and sorted (Alg. 5), like the other auctions; later trips
auction the shares still open from where and when each agent's previous trip ended. The
synchronous round runner of `runner.py` moves the states and counts rounds and messages. If the
auction stops at `max_rounds` without agreement, a share is kept only by the `q_j` agents with
the highest own bids (counted in `stats["conflicts"]`), so no task is ever over-served.
"""
from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from gcbha.planner.distance import make_estimator
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import Allocation, finish_route
from ..consensus import beats
from ..runner import make_topology, run_rounds
from ..score import Scorer, Stop
from ..tasks import RoutePoint, unpack_and_sort
from . import DEFAULT_ESTIMATOR, AllocConfig
from .reasons import unassigned_reasons

NAME = "cbga-hunt"


@dataclass(frozen=True)
class HuntState:
    """What an agent sends: the version of every row it holds (by agent index, -1 for none)
    and the rows themselves. Rows are never changed in place, so they are shared, not copied."""

    sender: int
    versions: np.ndarray
    rows: dict[int, dict[int, float]]  # agent id -> {task: bid}


@dataclass
class HuntCore:
    """One agent of CBGA, sans-IO like `AuctionCore`: time and messages are arguments.
    `fleet` lists every agent id, in the order of the version vectors."""

    agent: Agent
    scorer: Scorer
    start: Stop
    fleet: list[int]
    capacity: bool = True
    items: dict[int, Task] = field(default_factory=dict)  # task id -> the share it would carry
    need: dict[int, int] = field(default_factory=dict)  # task id -> winners wanted
    bundle: list[int] = field(default_factory=list)
    path: list[int] = field(default_factory=list)
    rows: dict[int, dict[int, float]] = field(default_factory=dict)  # agent -> its bids
    bids: dict[int, dict[int, float]] = field(default_factory=dict)  # task -> agent -> bid

    def __post_init__(self) -> None:
        self.id = self.agent.id
        self.index = {m: k for k, m in enumerate(self.fleet)}
        self.versions = np.full(len(self.fleet), -1, dtype=np.int64)

    def add_items(self, shares: list[Task], need: dict[int, int]) -> None:
        for t in shares:
            self.items.setdefault(t.id, t)
            self.need[t.id] = need[t.id]

    # --- the matrix ---------------------------------------------------------------------------
    def top(self, j: int, without: int | None = None) -> list[tuple[float, int]]:
        """The `q_j` best bids on `j` as (-bid, agent), best first (ties to the lower id)."""
        col = self.bids.get(j)
        if not col:
            return []
        bids = [(-b, m) for m, b in col.items() if m != without]
        q = self.need.get(j, 1)
        if q == 1:
            return [min(bids)] if bids else []
        return heapq.nsmallest(q, bids)

    def winners(self, j: int) -> list[int]:
        return [m for _, m in self.top(j)]

    @property
    def z(self) -> dict[int, tuple[int, ...]]:
        """Winners per task, for the runner's agreement test."""
        return {j: tuple(sorted(self.winners(j))) for j in sorted(self.bids) if self.bids[j]}

    def _set_row(self, m: int, row: dict[int, float], version: int) -> None:
        for j in self.rows.get(m, ()):
            self.bids[j].pop(m, None)
        self.rows[m] = row
        for j, b in row.items():
            self.bids.setdefault(j, {})[m] = b
        self.versions[self.index[m]] = version

    def _own(self, row: dict[int, float]) -> None:
        self._set_row(self.id, row, int(max(self.versions[self.index[self.id]], 0)) + 1)

    # --- bundle construction ------------------------------------------------------------------
    def build_bundle(self, now: float) -> bool:
        changed = False
        while True:
            path = [self.items[j] for j in self.path]
            base = self.scorer.path_score(path, self.start)
            if base is None:
                return changed
            load = sum(self.items[j].request for j in self.bundle)
            room = self.agent.capacity - load + 1e-9 if self.capacity else math.inf
            best: tuple[float, int, int] | None = None
            held = set(self.bundle)
            for j in sorted(self.items):
                task = self.items[j]
                if j in held or task.request > room or not self.agent.carries(task.cargo):
                    continue
                others = self.top(j, without=self.id)
                weakest = (-others[-1][0], others[-1][1]) if len(others) == self.need[j] else None
                if weakest and not beats(_upper_bound(self.scorer, task), self.id, *weakest):
                    continue
                found = self.scorer.insertion(tuple(self.path), path, self.start, task, base)
                if found is None:
                    continue
                gain, pos = found
                if weakest is None and gain <= 0:
                    continue
                if weakest is not None and not beats(gain, self.id, *weakest):
                    continue
                if best is None or gain > best[0]:
                    best = (gain, j, pos)
            if best is None:
                return changed
            gain, j, pos = best
            self.bundle.append(j)
            self.path.insert(pos, j)
            self._own({**self.rows.get(self.id, {}), j: gain})
            changed = True

    # --- consensus ----------------------------------------------------------------------------
    def outbox(self) -> HuntState:
        return HuntState(self.id, self.versions.copy(), dict(self.rows))

    def receive_all(self, msgs: list[HuntState], now: float) -> list[bool]:
        """`receive` of each state in turn (the round runner's call)."""
        return [self.receive(msg, now) for msg in msgs]

    def receive(self, msg: HuntState, now: float) -> bool:
        """Newer rows replace older ones (the owner's version decides), then release."""
        changed = False
        me = self.index[self.id]
        for k in np.flatnonzero(msg.versions > self.versions):
            if k == me:
                continue
            m = self.fleet[k]
            row = msg.rows.get(m, {})
            if row != self.rows.get(m):
                changed = True
            self._set_row(m, row, int(msg.versions[k]))
        return self._release_lost() or changed

    def _release_lost(self) -> bool:
        for n, j in enumerate(self.bundle):
            if self.id not in self.winners(j):
                break
        else:
            return False
        released = set(self.bundle[n:])
        self.bundle = self.bundle[:n]
        self.path = [j for j in self.path if j not in released]
        self._own({j: b for j, b in self.rows.get(self.id, {}).items() if j not in released})
        return True


def _upper_bound(scorer: Scorer, task: Task) -> float:
    """No insertion gains more than the task scores when picked up at `t_start`."""
    slack = task.t_end - task.t_start - scorer.d(task.pickup, task.delivery) / scorer.agent.speed
    return -math.inf if slack < 0 else task.value * math.log(scorer.lam * slack + 1.0)


# --- the allocator ---------------------------------------------------------------------------
def requirements(instance: Instance) -> dict[int, int]:
    """Agents each task needs: several when no single carrier can take it."""
    need = {}
    for t in instance.tasks:
        caps = [a.capacity for a in instance.agents if a.carries(t.cargo)]
        if instance.params.capacity and caps and t.request > max(caps) + 1e-9:
            need[t.id] = math.ceil(t.request / min(caps) - 1e-9)
        else:
            need[t.id] = 1
    return need


def share(task: Task, q: int) -> Task:
    """One agent's part of a task needing `q` agents (the task itself when `q` is 1)."""
    return task if q == 1 else replace(task, request=task.request / q, value=task.value / q)


def estimator_name(instance: Instance, config: AllocConfig) -> str:
    name = config.estimator or DEFAULT_ESTIMATOR.get(config.algorithm) or "euclid"
    return "exact" if name == "eq8" and instance.layout is None else name


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    t0 = time.perf_counter()
    est_name = estimator_name(instance, config)
    d = make_estimator(est_name, instance.grid, instance.layout)
    rng = np.random.default_rng(config.seed)
    params = instance.params
    need = requirements(instance)
    shares = {t.id: share(t, need[t.id]) for t in instance.tasks}
    slots = dict(need)  # shares of each task still open
    next_id = max((t.id for t in instance.tasks), default=-1) + 1
    stops = {a.id: Stop(a.pos, 0.0) for a in instance.agents}
    fleet = [a.id for a in instance.agents]
    routes: dict[int, list[RoutePoint]] = {a.id: [] for a in instance.agents}
    rounds = messages = trips = conflicts = 0
    converged = True
    while any(slots.values()) and (config.max_trips is None or trips < config.max_trips):
        open_ = [shares[j] for j in sorted(slots) if slots[j] > 0]
        cores = []
        for a in instance.agents:
            core = HuntCore(a, Scorer(a, d, params.lam), stops[a.id], fleet,
                            capacity=params.capacity)
            core.add_items(open_, slots)
            cores.append(core)
        topo = make_topology(config.topology, {a.id: stops[a.id].pos for a in instance.agents},
                             rng)
        stats = run_rounds(cores, topo, config.max_rounds)
        rounds, messages, trips = rounds + stats.rounds, messages + stats.messages, trips + 1
        converged &= stats.converged
        keep, lost = _arbitrate(cores, slots)
        conflicts += lost
        placed: dict[int, int] = {}
        for core in cores:
            mine = []
            for j in core.path:
                if core.id not in keep[j]:
                    continue
                piece = shares[j]
                if need[j] > 1:
                    piece = replace(piece, id=next_id, parent=j)
                    next_id += 1
                mine.append(piece)
            if not mine:
                continue
            stop = stops[core.id]
            points, _ = unpack_and_sort(mine, core.agent, stop.pos, stop.time, d, params.lam,
                                        params.capacity)
            if not points:
                continue
            routes[core.id].extend(points)
            stops[core.id] = Stop(points[-1].pos, points[-1].eta)
            for p in points:
                if p.kind == "pickup":
                    placed[p.task.root] = placed.get(p.task.root, 0) + 1
        if not placed:
            break
        for j, n in placed.items():
            slots[j] -= n

    agents = [finish_route(a, routes[a.id], instance, d) for a in instance.agents]
    remaining = [shares[j] for j in sorted(slots) if slots[j] > 0]
    reasons = dict(unassigned_reasons(instance, remaining, agents, params.capacity))
    for j in reasons:
        if need[j] > 1 and slots[j] < need[j]:
            reasons[j] = (f"needs {need[j]} agents, only {need[j] - slots[j]} took a share "
                          "in time")
    return Allocation(
        algorithm=NAME, estimator=est_name, agents=agents, unassigned=sorted(reasons.items()),
        stats={"runtime_s": time.perf_counter() - t0, "rounds": rounds, "messages": messages,
               "trips": trips, "converged": converged, "conflicts": conflicts,
               "multi_agent_tasks": sum(q > 1 for q in need.values()),
               "topology": config.topology})


def _arbitrate(cores: list[HuntCore], slots: dict[int, int]) -> tuple[dict[int, set[int]], int]:
    """Who keeps each task: every holder after a converged auction; else the best own bids."""
    holders: dict[int, list[tuple[float, int]]] = {j: [] for j in slots}
    for core in cores:
        own = core.rows.get(core.id, {})
        for j in core.path:
            holders[j].append((-own.get(j, 0.0), core.id))
    keep, lost = {}, 0
    for j, hs in holders.items():
        hs.sort()
        keep[j] = {m for _, m in hs[: slots[j]]}
        lost += max(0, len(hs) - slots[j])
    return keep, lost
