"""The exact optimum of Eq. 1 under Eq. 2-4 for small instances: the quality ceiling.

One trip per agent: each agent serves at most one bundle of real tasks (decomposed pieces when
capacities count) whose requests sum to at most its capacity (Eq. 2), from its start at time 0.
Eq. 9 is not linear in time, so the problem is solved as set partitioning over enumerated
columns: for every agent and every bundle of tasks it may carry, the best visiting order.

Columns. A labelling search per agent walks every visiting order of pickups and deliveries
with each pickup before its delivery (Eq. 4), waiting for `t_start`, every delivery by `t_end`;
every order that ends with nothing on board is a bundle's candidate, and the best Eq. 9 score
per bundle is kept. Orders may interleave (two pickups, then two deliveries), not only the
sequential pickup -> delivery service: the auction's Alg. 5 routes interleave, so a ceiling
over sequential service alone could be beaten by them. The search goes layer by layer (one
more point visited per layer) and prunes a partial order when
- another reached the same state (tasks done, tasks on board, place) no later, with no lower
  score and no later pickups of what is on board: exact, since every later time is monotone
  in the earlier ones and Eq. 9 decreases in both of its times;
- a delivery is late, or a task on board (or just picked) can no longer be delivered in time
  even directly. This relies on the estimator obeying the triangle inequality: Euclidean,
  Manhattan and exact grid distances do, and Eq. 8 showed no violation in 20,000 random
  triples of cells on the default warehouse.

MILP (scipy `milp`, HiGHS): maximise Σ score·x over columns, each task in at most one chosen
column, each agent in at most one, x binary. `stats` reports the LP relaxation's bound and the
MILP status. Instances whose enumeration would be too large are refused up front with a
one-line ValueError (bounds on the eligible tasks per agent and on the bundles within
capacity), and the search itself stops with the same kind of error once it has taken
`MAX_NODES` steps (partial orders made and compared), so that it never runs for hours.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import csr_matrix

from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import Allocation
from ..score import eq9
from . import AllocConfig
from .baseline_common import (Point, build_allocation, busy_reasons, effective, eligible,
                              feasible_from_start, real_tasks)

MAX_TASKS_PER_AGENT = 12  # eligible real tasks of one agent
MAX_COLUMNS = 50_000  # bundles within capacity, summed over the agents
MAX_NODES = 5_000_000  # search steps in all (labels made and compared): well under a minute
TIME_LIMIT_S = 60.0  # for HiGHS; a run that hits it says so in stats


@dataclass(frozen=True)
class Column:
    agent: int
    tasks: frozenset[int]  # indices into the real tasks
    score: float
    order: tuple[Point, ...]


def largest_bundle(agent: Agent, tasks: list[Task]) -> int:
    """How many tasks fit one trip at most (Eq. 2): the smallest requests first."""
    total, k = 0.0, 0
    for r in sorted(t.request for t in tasks):
        if total + r > agent.capacity + 1e-9:
            break
        total, k = total + r, k + 1
    return k


def check_size(fleet: list[Agent], tasks: list[Task]) -> None:
    """Refuse, in one line, what the enumeration cannot finish in reasonable time."""
    columns, worst = 0, 0
    for a in fleet:
        mine = [t for t in tasks if eligible(a, t)]
        k = largest_bundle(a, mine)
        columns += sum(math.comb(len(mine), j) for j in range(1, k + 1))
        worst = max(worst, len(mine))
    if worst > MAX_TASKS_PER_AGENT or columns > MAX_COLUMNS:
        raise ValueError(
            f"optimal: instance too large ({len(tasks)} tasks, {len(fleet)} agents: up to "
            f"{worst} tasks per agent and {columns:,} bundles within capacity; limits "
            f"{MAX_TASKS_PER_AGENT} and {MAX_COLUMNS:,}); use a smaller instance")


@dataclass(frozen=True)
class _Label:
    """A partial visiting order: when it ends, its score so far, when what is on board was
    picked up (by task index, ascending), and the order itself."""

    t: float
    score: float
    picks: tuple[float, ...]
    route: tuple[Point, ...]

    def dominates(self, other: "_Label") -> bool:
        return (self.t <= other.t and self.score >= other.score
                and all(a <= b for a, b in zip(self.picks, other.picks)))


class _Search:
    """Every visiting order of one agent, layer by layer (one more point visited per layer),
    keeping per state only the labels no other label dominates; the best per bundle."""

    def __init__(self, agent: Agent, tasks: list[Task], idx: list[int], d: Estimator,
                 lam: float) -> None:
        self.a, self.tasks, self.idx, self.d, self.lam = agent, tasks, idx, d, lam
        self.best: dict[frozenset[int], tuple[float, tuple[Point, ...]]] = {}
        self.nodes = 0

    def dist(self, p: Cell, q: Cell) -> float:
        return self.d(p, q, self.a.size) / self.a.speed

    def run(self, budget: int) -> None:
        # state: (tasks done, tasks on board, where the agent is) as bitmasks and a cell
        layer = {(0, 0, self.a.pos): [_Label(0.0, 0.0, (), ())]}
        while layer:
            nxt: dict[tuple, list[_Label]] = {}
            for (done, board, pos), labels in layer.items():
                if self.nodes > budget:
                    raise ValueError(f"optimal: instance too large (more than {MAX_NODES:,} "
                                     f"search steps); use a smaller instance")
                if done and not board:
                    key = frozenset(j for j in self.idx if done >> j & 1)
                    top = max(labels, key=lambda lb: lb.score)
                    if key not in self.best or top.score > self.best[key][0]:
                        self.best[key] = (top.score, top.route)
                for lb in labels:
                    self._expand(done, board, pos, lb, nxt)
            layer = nxt

    def _expand(self, done: int, board: int, pos: Cell, lb: _Label, nxt: dict) -> None:
        tasks = self.tasks
        onboard = [k for k in self.idx if board >> k & 1]
        load = sum(tasks[k].request for k in self.idx if (done | board) >> k & 1)
        for j in self.idx:
            task = tasks[j]
            bit = 1 << j
            if board & bit:  # deliver it
                t2 = lb.t + self.dist(pos, task.delivery)
                if t2 > task.t_end + 1e-9 or math.isinf(t2):
                    continue
                r = onboard.index(j)
                gain = eq9(task, lb.picks[r], t2, self.lam)
                label = _Label(t2, lb.score + gain, lb.picks[:r] + lb.picks[r + 1:],
                               lb.route + ((task, "delivery"),))
                self._insert(nxt, (done | bit, board & ~bit, task.delivery), label)
            elif not done & bit and load + task.request <= self.a.capacity + 1e-9:
                t2 = max(lb.t + self.dist(pos, task.pickup), task.t_start)
                if math.isinf(t2) or any(
                        t2 + self.dist(task.pickup, tasks[k].delivery) > tasks[k].t_end + 1e-9
                        for k in (*onboard, j)):
                    continue
                r = sum(1 for k in onboard if k < j)
                label = _Label(t2, lb.score, lb.picks[:r] + (t2,) + lb.picks[r:],
                               lb.route + ((task, "pickup"),))
                self._insert(nxt, (done, board | bit, task.pickup), label)

    # the load counts every task of the trip, delivered or not: Eq. 2 bounds the bundle

    def _insert(self, layer: dict, key: tuple, label: _Label) -> None:
        """Keep only the labels of a state that no other dominates; each comparison counts
        as one unit of work against the budget."""
        labels = layer.setdefault(key, [])
        self.nodes += len(labels) + 1
        if any(old.dominates(label) for old in labels):
            return
        labels[:] = [old for old in labels if not label.dominates(old)]
        labels.append(label)


def columns(instance: Instance, tasks: list[Task], d: Estimator) -> tuple[list[Column], int]:
    cap, lam = instance.params.capacity, instance.params.lam
    out: list[Column] = []
    nodes = 0
    for a in instance.agents:
        agent = effective(a, cap)
        idx = [j for j, t in enumerate(tasks) if eligible(agent, t)]
        search = _Search(agent, tasks, idx, d, lam)
        search.run(MAX_NODES - nodes)
        nodes += search.nodes
        out += [Column(a.id, key, s, order) for key, (s, order) in sorted(
            search.best.items(), key=lambda kv: sorted(kv[0]))]
    return out, nodes


def solve(cols: list[Column], n_tasks: int, agent_ids: list[int],
          integral: bool) -> tuple[np.ndarray, float, int]:
    """Maximise Σ score over the columns; returns x, the objective and HiGHS's status."""
    row_of = {a: n_tasks + r for r, a in enumerate(agent_ids)}
    rows, cols_ = [], []
    for c, col in enumerate(cols):
        for j in col.tasks:
            rows.append(j)
            cols_.append(c)
        rows.append(row_of[col.agent])
        cols_.append(c)
    a = csr_matrix((np.ones(len(rows)), (rows, cols_)), shape=(n_tasks + len(agent_ids), len(cols)))
    res = milp(-np.array([col.score for col in cols]),
               integrality=np.full(len(cols), 1 if integral else 0),
               bounds=Bounds(0, 1), constraints=LinearConstraint(a, -np.inf, 1),
               options={"time_limit": TIME_LIMIT_S})
    if res.x is None:
        raise RuntimeError(f"optimal: HiGHS found no solution ({res.message})")
    return res.x, -float(res.fun), int(res.status)


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    t0 = time.perf_counter()
    est_name = config.estimator_name(instance)
    d = make_estimator(est_name, instance.grid, instance.layout)
    tasks = real_tasks(instance)
    fleet = [effective(a, instance.params.capacity) for a in instance.agents]
    check_size(fleet, tasks)
    cols, nodes = columns(instance, tasks, d)
    orders: dict[int, list[Point]] = {}
    objective = lp_bound = 0.0
    status = 0
    if cols:
        ids = [a.id for a in instance.agents]
        x, objective, status = solve(cols, len(tasks), ids, integral=True)
        _, lp_bound, _ = solve(cols, len(tasks), ids, integral=False)
        for col, v in zip(cols, x):
            if v > 0.5:
                orders[col.agent] = list(col.order)
    served = {t.id for o in orders.values() for t, _ in o}
    remaining = [t for t in tasks if t.id not in served]
    why = busy_reasons(remaining, feasible_from_start(instance, remaining, d),
                       "not in the optimal one-trip allocation")
    return build_allocation(
        instance, "optimal", est_name, d, orders, remaining,
        {"runtime_s": time.perf_counter() - t0, "rounds": 1, "messages": 0, "trips": 1,
         "columns": len(cols), "search_steps": nodes, "objective": objective,
         "lp_bound": lp_bound, "milp_status": status, "proven_optimal": status == 0}, why)
