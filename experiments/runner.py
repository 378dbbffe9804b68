"""Runs an experiment sweep and writes its results: every run, summaries, plots.

Output folder (`--out`):

- `<exp>_runs.csv`: one row per variant × point × repetition (with the seed), the raw figures;
- `<exp>_summary.csv` and `<exp>_summary.md`: mean ± std over the repetitions;
- `<exp>_fig*.png` (or .pdf, .svg): the plots mirroring the paper's figures (see `plots.py`);
- `<exp>_spec.json`: the parameters, so the folder says how it was made.

Library code never prints: progress goes to the `on_row` callback (the CLI draws rich bars).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gcbha.agents.evaluate import exact_distance
from gcbha.scenarios.output import write_json, write_text
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.model import Instance

from . import exp1, exp2, plots
from .spec import Job, Spec
from .tables import Row, markdown_table, read_csv, summarise, summary_columns, write_csv

OnRow = Callable[[Row], None]


@dataclass
class Outcome:
    rows: list[Row]
    summary: list[Row]
    files: list[Path] = field(default_factory=list)

    @property
    def failed(self) -> list[Row]:
        return [r for r in self.rows if r.get("status") != "ok"]

    @property
    def unconverged(self) -> list[Row]:
        """Runs whose auction reached max_rounds: listed apart, never averaged."""
        return [r for r in self.rows if r.get("converged") is False]


def make_instance(job: Job) -> Instance:
    """Table III instance of a job: the seed alone decides it."""
    return generate_instance(np.random.default_rng(job.seed), job.agents, job.tasks,
                             capacity=job.capacity)


def job_rows(spec: Spec, job: Job) -> list[Row]:
    """The rows of one job: every variant on its one instance."""
    module = _module(spec)
    instance = make_instance(job)
    d = exact_distance(instance)  # the evaluator's distances, shared by the variants
    if spec.name == "exp2":
        return [module.measure(instance, job, v, spec.plan_time_limit, spec.solver)
                for v in spec.variants]
    return [module.measure(instance, job, v, d) for v in spec.variants]


def iter_rows(spec: Spec, jobs: int = 1) -> Iterator[Row]:
    """Every run of the sweep, one row at a time (one instance per job, shared by variants),
    in job order; with `jobs` > 1 the jobs run in that many processes (rows then arrive as
    their jobs finish, and `run` puts them back in job order)."""
    if jobs <= 1:
        for job in spec.jobs():
            yield from job_rows(spec, job)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(job_rows, spec, job): n for n, job in enumerate(spec.jobs())}
        for fut in as_completed(futures):
            for row in fut.result():
                yield {**row, "_job": futures[fut]}


def run(spec: Spec, out: str | Path, on_row: OnRow | None = None, fmt: str = "png",
        jobs: int = 1) -> Outcome:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[Row] = []
    partial = out / f"{spec.name}_runs.partial.csv"
    for row in iter_rows(spec, jobs):
        rows.append(row)
        write_csv(partial, rows, _module(spec).COLUMNS)  # a long sweep cut short keeps its rows
        if on_row is not None:
            on_row(row)
    rows.sort(key=lambda r: r.get("_job", 0))  # stable: variants keep their order
    rows = [{k: v for k, v in r.items() if k != "_job"} for r in rows]
    outcome = write_outputs(spec, rows, out, fmt=fmt)
    partial.unlink(missing_ok=True)
    return outcome


def rebuild(spec: Spec, runs_csv: Path | list[Path], out: Path, fmt: str = "png") -> Outcome:
    """Summaries and plots again from the rows of earlier (or interrupted) sweeps; several
    tables (sweeps over different points or seeds) are merged in job order."""
    rows: list[Row] = []
    for path in runs_csv if isinstance(runs_csv, list) else [runs_csv]:
        part = read_csv(path)
        missing = [c for c in ("algorithm", "status", "tasks", "agents", "rep", "seed")
                   if part and c not in part[0]]
        if missing:
            raise ValueError(f"{path}: not a {spec.name} runs table: no column {missing[0]!r}")
        rows += part
    rows.sort(key=lambda r: (bool(r.get("capacity")), int(r["tasks"]), int(r["agents"]),
                             int(r["seed"])))  # stable: variants keep their order
    out.mkdir(parents=True, exist_ok=True)
    paths = runs_csv if isinstance(runs_csv, list) else [runs_csv]
    return write_outputs(spec, rows, out, {"rebuilt_from": [str(p) for p in paths],
                                           "note": "rows come from the tables named here; "
                                                   "points, reps and seeds are theirs"},
                         fmt=fmt)


def write_outputs(spec: Spec, rows: list[Row], out: Path, note: dict | None = None,
                  fmt: str = "png") -> Outcome:
    module = _module(spec)
    if hasattr(module, "derive"):
        rows = module.derive(rows)
    files = [out / f"{spec.name}_runs.csv", out / f"{spec.name}_summary.csv",
             out / f"{spec.name}_summary.md", out / f"{spec.name}_spec.json"]
    write_csv(files[0], rows, module.COLUMNS)
    summary = summarise(rows, module.KEYS, module.METRICS)
    write_csv(files[1], summary, summary_columns(module.KEYS, module.METRICS))
    write_text(files[2], summary_markdown(spec, summary, rows))
    write_json(files[3], {**spec.to_dict(), **(note or {})})
    files += plots.plot_experiment(spec.name, summary, rows, out, fmt)
    return Outcome(rows, summary, files)


def summary_markdown(spec: Spec, summary: list[Row], rows: list[Row]) -> str:
    module = _module(spec)
    # n counted per point: merged shards all number their one repetition 0
    runs = plots.runs_per_point([int(r["n"]) for r in summary])
    seeds = sorted({int(r["seed"]) for r in rows if r.get("seed") is not None})
    text = (f"# {spec.name}: mean ± std over the runs of each point ({runs}; seeds "
            f"{', '.join(map(str, seeds))}){' (quick)' if spec.quick else ''}\n\n")
    text += markdown_table(summary, module.KEYS, module.METRICS, module.HEADERS)
    stuck = [r for r in rows if r.get("status") == "ok" and r.get("converged") is False]
    if stuck:
        text += (f"\n{len(stuck)} run(s) reached max_rounds without converging and are left "
                 "out of the means:\n\n")
        for r in stuck:
            text += (f"- {r['algorithm']} ({r['tasks']} tasks, {r['agents']} agents, capacity "
                     f"{'on' if r.get('capacity') else 'off'}, seed {r['seed']}): "
                     f"{r.get('rounds')} rounds\n")
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        text += f"\n{len(failed)} run(s) failed and are left out of the means:\n\n"
        seen = set()
        for r in failed:
            key = (r["algorithm"], r["status"])
            if key not in seen:
                seen.add(key)
                text += f"- {r['algorithm']}: {r['status']}\n"
    return text


def _module(spec: Spec):
    if spec.name == "exp1":
        return exp1
    if spec.name == "exp2":
        return exp2
    raise ValueError(f"experiment: unknown {spec.name!r}")
