"""Experiment 1 (Table III): allocation runtime and total score on one instance, per variant.

Scores are evaluated (every route re-timed with exact grid distances); the allocator's own
prediction is kept as `score_predicted`."""
from __future__ import annotations

import time

from gcbha.agents.allocation import Allocation
from gcbha.agents.allocators import allocate
from gcbha.agents.evaluate import evaluate
from gcbha.planner.distance import Estimator
from gcbha.scenarios.model import Instance

from .spec import Job, Variant
from .tables import Row

COLUMNS = ("experiment", "algorithm", "base_algorithm", "request_group", "estimator", "capacity",
           "tasks", "agents", "rep", "seed", "status", "runtime_s", "total_score", "score_predicted",
           "orders_on_time", "pieces_on_time", "late", "rounds", "messages", "trips",
           "converged", "assigned", "unassigned", "predicted_length")
KEYS = ("capacity", "tasks", "agents", "algorithm")
METRICS = ("runtime_s", "total_score", "score_predicted", "orders_on_time", "pieces_on_time",
           "late", "rounds", "messages", "assigned", "unassigned")
HEADERS = {"runtime_s": "runtime (s)", "total_score": "score (evaluated)",
           "score_predicted": "score (predicted)", "orders_on_time": "orders on time",
           "pieces_on_time": "pieces on time", "late": "pieces late",
           "assigned": "tasks routed", "unassigned": "orders unassigned"}


def base_row(experiment: str, job: Job, variant: Variant) -> Row:
    return {"experiment": experiment, "algorithm": variant.label,
            "base_algorithm": variant.algorithm, "request_group": variant.request_group,
            "capacity": job.capacity, "tasks": job.tasks, "agents": job.agents, "rep": job.rep,
            "seed": job.seed}


def allocation_figures(alloc: Allocation, wall_s: float, instance: Instance,
                       d: Estimator | None = None) -> Row:
    """What every experiment records about an allocation (runtime as the allocator measured it,
    the wall clock around the call when it does not say). `total_score` is the evaluated
    score (exact re-timing, `agents.evaluate`), the one algorithms are compared by; the
    allocator's own prediction is `score_predicted`."""
    stats = alloc.stats
    ev = evaluate(instance, alloc, d)
    return {"estimator": alloc.estimator,
            "runtime_s": float(stats.get("runtime_s", wall_s)),
            "total_score": ev.score, "score_predicted": ev.score_predicted,
            "orders_on_time": ev.orders_on_time, "pieces_on_time": ev.pieces_on_time,
            "late": len(ev.late),
            "rounds": stats.get("rounds"), "messages": stats.get("messages"),
            "trips": stats.get("trips"), "converged": stats.get("converged"),
            "assigned": sum(len(a.tasks) for a in alloc.agents),
            "unassigned": len(alloc.unassigned),
            "predicted_length": sum(a.predicted_length for a in alloc.agents)}


def measure(instance: Instance, job: Job, variant: Variant, d: Estimator | None = None) -> Row:
    """One row; an allocator that fails is recorded with its error as `status`, not raised,
    so that one broken baseline does not void an hour-long sweep."""
    row = base_row("exp1", job, variant)
    t0 = time.perf_counter()
    try:
        alloc = allocate(instance, variant.config(job.seed))
    except (ValueError, NotImplementedError, ModuleNotFoundError) as exc:
        return {**row, "status": f"error: {exc}".splitlines()[0]}
    return {**row, "status": "ok", **allocation_figures(alloc, time.perf_counter() - t0, instance, d)}
