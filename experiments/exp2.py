"""Experiment 2 (Table III): allocate, plan all paths, execute; one row per variant and run.

Figures: path length actually walked (Σ over agents, Fig. 9), the allocator's predicted length
and the difference (Fig. 10: `length_abs_error` = Σ_i |actual_i - predicted_i|, `length_diff`
= Σ actual - Σ predicted), path planning runtime (Fig. 11), allocation runtime (Fig. 12), tasks
delivered on time and missed; and the same executed routes measured by every estimator
(`est_error_<name>`), which separates the estimator's accuracy from the allocator's choices.
"""
from __future__ import annotations

from gcbha.scenarios.model import Instance
from gcbha.scenarios.simulate import PlanError

from . import planning
from .exp1 import allocation_figures, base_row
from .pipeline import ESTIMATORS, estimator_errors, run_once
from .spec import Job, Variant
from .tables import Row

COLUMNS = ("experiment", "algorithm", "base_algorithm", "request_group", "estimator", "capacity",
           "tasks", "agents", "rep", "seed", "status", "runtime_s", "total_score", "score_predicted",
           "orders_on_time", "pieces_on_time", "late", "rounds",
           "messages", "assigned", "unassigned", "planner", "plan_status", "plan_runtime_s",
           "replans", "conflicts", "targets", "targets_reached", "total_moved",
           "actual_length", "predicted_length", "length_diff", "length_abs_error",
           "length_rel_error", "delivered", "missed", "unrouted", "makespan", "length_per_task",
           *(f"pred_{e}" for e in ESTIMATORS), *(f"est_error_{e}" for e in ESTIMATORS))
KEYS = ("tasks", "agents", "algorithm")
METRICS = ("actual_length", "length_per_task", "predicted_length", "length_abs_error",
           "length_rel_error", "plan_runtime_s", "runtime_s", "total_score", "pieces_on_time", "delivered",
           "missed", "makespan", *(f"est_error_{e}" for e in ESTIMATORS))
HEADERS = {"actual_length": "path length (Fig. 9)", "length_per_task": "length / task",
           "predicted_length": "predicted",
           "length_abs_error": "Σ abs(actual − pred) (Fig. 10)", "length_rel_error": "rel. error",
           "plan_runtime_s": "planning (s) (Fig. 11)", "runtime_s": "allocation (s) (Fig. 12)",
           "total_score": "score (evaluated)", "pieces_on_time": "on time (evaluated)", "delivered": "delivered", "missed": "missed",
           "est_error_eq8": "err Eq.8", "est_error_euclid": "err Euclid",
           "est_error_manhattan": "err Manh.", "est_error_exact": "err exact"}


def derive(rows: list[Row]) -> list[Row]:
    """Figures computed from a row's own columns (so that older tables get them too):
    `length_per_task`, the path length per task routed (allocators route different numbers
    of tasks, so raw lengths alone do not compare them)."""
    out = []
    for r in rows:
        r = dict(r)
        if r.get("status") == "ok" and r.get("length_per_task") is None:
            assigned = r.get("assigned") or 0
            r["length_per_task"] = (float(r["actual_length"]) / float(assigned)
                                    if assigned else None)
        out.append(r)
    return out


def measure(instance: Instance, job: Job, variant: Variant, time_limit: float,
            solver: str = "dsfc-hcbs") -> Row:
    row = base_row("exp2", job, variant)
    try:
        result = run_once(instance, variant.config(job.seed), time_limit, solver)
    except (ValueError, NotImplementedError, ModuleNotFoundError, PlanError,
            planning.PlanningFailed) as exc:
        return {**row, "status": f"error: {type(exc).__name__}: {exc}".splitlines()[0]}
    ex = result.execution
    actual = ex.actual_length
    predicted = ex.predicted_length or 0.0
    return {
        **row, "status": "ok", **allocation_figures(result.allocation, result.alloc_wall_s, instance),
        "planner": result.plan.solver, "plan_status": result.plan.status,
        "plan_runtime_s": result.plan.runtime_s, "replans": result.plan.replans,
        "conflicts": result.plan.conflicts,
        "targets": sum(len(a.route) for a in result.allocation.agents),
        "targets_reached": result.plan.targets_reached, "total_moved": result.plan.total_moved,
        "actual_length": actual, "predicted_length": predicted,
        "length_diff": actual - predicted, "length_abs_error": ex.length_error,
        "length_rel_error": (ex.length_error or 0.0) / actual if actual else 0.0,
        "delivered": len(ex.delivered), "missed": len(ex.missed), "unrouted": len(ex.unrouted),
        "makespan": ex.makespan, **estimator_errors(result),
    }
