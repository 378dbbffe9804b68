"""TA-Prioritized (Liu, Ma, Li, Koenig, AAMAS 2019, "Task and path planning for multi-agent
pickup and delivery"), its task-assignment half.

Liu et al. solve a special TSP over agent and task nodes with LKH-3 to get one task sequence per
agent minimising the makespan. No external solver is used here; the sequences come from a
documented heuristic on the same objective:

1. Regret-2 insertion. Every open task has, for every eligible agent, its cheapest feasible
   insertion position in that agent's sequence, the cost being the agent's completion time
   after the insertion (min-max: the makespan is the largest completion time). The task whose
   best and second-best agents differ most (a task only one agent can still take first) is
   inserted at its best place; ties go to the smaller cost, then the lower task id. Only the
   changed agent's insertion costs are recomputed. A task with no feasible insertion is left
   out (insertions only delay an agent, so it can never fit later).
2. Improvement, first improvement under an iteration cap (and a wall-clock safety budget that
   deterministic runs do not hit on instances of Experiment 1): relocate a task of the agent
   that sets the makespan to its best place in any sequence, or reverse a segment of that
   agent's sequence (2-opt), accepting a change when it lowers (makespan, sum of completion
   times) lexicographically; then try once more to insert the tasks left out.

Agents carry one task at a time (pickup -> delivery, as in Liu et al.); each task is one trip, so
`max_trips` bounds the sequence length. Cargo, capacity (one task's request, Eq. 2) and time
windows (waiting for `t_start`, delivery by `t_end`) are respected. The path-planning half,
prioritized planning along these sequences, is the planner's (Experiment 2); `stats` records
the priority order it uses: agents by decreasing completion time of their sequence (the agent
bounding the makespan plans first, so it is the least delayed), ties to the lower id.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import Allocation
from . import AllocConfig
from .baseline_common import (build_allocation, busy_reasons, effective, eligible,
                              feasible_from_start, real_tasks, sequential, serve_alone)

MAX_MOVES = 500  # improvement moves accepted at most
TIME_BUDGET_S = 5.0  # safety cap on the improvement phase


@dataclass
class Sequence:
    """One agent's task sequence with the delivery time of each task."""

    agent: Agent  # as the constraints see it
    d: Estimator
    tasks: list[Task] = field(default_factory=list)
    drop: list[float] = field(default_factory=list)

    @property
    def completion(self) -> float:
        return self.drop[-1] if self.drop else 0.0

    def state(self, n: int) -> tuple[Cell, float]:
        """Where and when the agent is after its first `n` tasks."""
        return (self.agent.pos, 0.0) if n == 0 else (self.tasks[n - 1].delivery, self.drop[n - 1])

    def timed(self, tasks: list[Task]) -> list[float] | None:
        pos, t, out = self.agent.pos, 0.0, []
        for task in tasks:
            s = serve_alone(self.agent, pos, t, task, self.d)
            if s is None:
                return None
            pos, t = task.delivery, s.t_drop
            out.append(t)
        return out

    def insertion(self, task: Task, n: int) -> float | None:
        """Completion time with `task` inserted at `n`; None if any task would be late."""
        pos, t = self.state(n)
        s = serve_alone(self.agent, pos, t, task, self.d)
        if s is None:
            return None
        pos, t = task.delivery, s.t_drop
        for k in range(n, len(self.tasks)):
            s = serve_alone(self.agent, pos, t, self.tasks[k], self.d)
            if s is None:
                return None
            if s.t_drop == self.drop[k]:
                return self.completion  # the delay was absorbed by a wait: the rest is unchanged
            pos, t = self.tasks[k].delivery, s.t_drop
        return t

    def best_insertion(self, task: Task, max_len: int | None) -> tuple[float, int] | None:
        if not eligible(self.agent, task) or (max_len is not None and len(self.tasks) >= max_len):
            return None
        best = None
        for n in range(len(self.tasks) + 1):
            c = self.insertion(task, n)
            if c is not None and (best is None or c < best[0]):
                best = (c, n)
        return best

    def set(self, tasks: list[Task]) -> bool:
        drop = self.timed(tasks)
        if drop is None:
            return False
        self.tasks, self.drop = list(tasks), drop
        return True


def objective(seqs: list[Sequence]) -> tuple[float, float]:
    return (max((s.completion for s in seqs), default=0.0), sum(s.completion for s in seqs))


def regret_insertion(seqs: list[Sequence], tasks: list[Task], max_len: int | None) -> list[Task]:
    """Step 1; returns the tasks that fit nowhere."""
    cost = {j: [s.best_insertion(t, max_len) for s in seqs] for j, t in enumerate(tasks)}
    top = {j: _top2(c) for j, c in cost.items()}
    open_ = set(cost)
    while open_:
        pick = None  # (-regret, best cost, task index, agent index)
        for j in sorted(open_):
            best, second = top[j]
            if best is None:
                continue
            regret = second[0] - best[0] if second is not None else math.inf
            key = (-regret, best[0], j, best[1])
            if pick is None or key < pick:
                pick = key
        if pick is None:
            break
        _, _, j, i = pick
        seq, n = seqs[i], cost[j][i][1]
        seq.set(seq.tasks[:n] + [tasks[j]] + seq.tasks[n:])
        open_.discard(j)
        for k in open_:
            new = cost[k][i] = seq.best_insertion(tasks[k], max_len)
            best, second = top[k]
            agents = {x[1] for x in (best, second) if x is not None}
            if i in agents or (new is not None and (second is None or new[0] <= second[0])):
                top[k] = _top2(cost[k])
    return [tasks[j] for j in sorted(open_)]


def _top2(costs: list[tuple[float, int] | None]):
    """The cheapest and second cheapest (cost, agent index) among the feasible agents."""
    opts = sorted((c[0], i) for i, c in enumerate(costs) if c is not None)[:2]
    return (opts[0] if opts else None, opts[1] if len(opts) > 1 else None)


def improve(seqs: list[Sequence], max_len: int | None, deadline: float) -> int:
    """Step 2: relocate and 2-opt moves on the makespan agent; returns the moves accepted."""
    moves = 0
    while moves < MAX_MOVES and time.perf_counter() < deadline:
        current = objective(seqs)
        worst = max(seqs, key=lambda s: (s.completion, -s.agent.id))
        if not _relocate(seqs, worst, current, max_len) and not _two_opt(worst, seqs, current):
            break
        moves += 1
    return moves


def _relocate(seqs: list[Sequence], src: Sequence, current: tuple[float, float],
              max_len: int | None) -> bool:
    for k in range(len(src.tasks)):
        task = src.tasks[k]
        rest = src.tasks[:k] + src.tasks[k + 1:]
        before = (list(src.tasks), list(src.drop))
        if not src.set(rest):
            continue
        for dst in seqs:
            found = dst.best_insertion(task, max_len)
            if found is None:
                continue
            saved = (list(dst.tasks), list(dst.drop))
            dst.set(dst.tasks[:found[1]] + [task] + dst.tasks[found[1]:])
            if objective(seqs) < current:
                return True
            dst.tasks, dst.drop = saved
        src.tasks, src.drop = before
    return False


def _two_opt(seq: Sequence, seqs: list[Sequence], current: tuple[float, float]) -> bool:
    n = len(seq.tasks)
    before = (list(seq.tasks), list(seq.drop))
    for a in range(n - 1):
        for b in range(a + 2, n + 1):
            cand = seq.tasks[:a] + seq.tasks[a:b][::-1] + seq.tasks[b:]
            if seq.set(cand) and objective(seqs) < current:
                return True
            seq.tasks, seq.drop = list(before[0]), list(before[1])
    return False


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    t0 = time.perf_counter()
    est_name = config.estimator_name(instance)
    d = make_estimator(est_name, instance.grid, instance.layout)
    cap = instance.params.capacity
    tasks = real_tasks(instance)
    seqs = [Sequence(effective(a, cap), d) for a in instance.agents]
    left = regret_insertion(seqs, tasks, config.max_trips)
    moves = improve(seqs, config.max_trips, time.perf_counter() + TIME_BUDGET_S)
    if moves and left:
        left = regret_insertion(seqs, left, config.max_trips)
    order = sorted(seqs, key=lambda s: (-s.completion, s.agent.id))
    makespan, _ = objective(seqs)
    why = busy_reasons(left, feasible_from_start(instance, left, d),
                       "time window lost: no place left in an eligible agent's sequence")
    return build_allocation(
        instance, "ta-priority", est_name, d,
        {s.agent.id: sequential(s.tasks) for s in seqs}, left,
        {"runtime_s": time.perf_counter() - t0, "rounds": 1, "messages": 0,
         "trips": max((len(s.tasks) for s in seqs), default=0), "makespan": makespan,
         "improvement_moves": moves, "priority_order": [s.agent.id for s in order]}, why)
