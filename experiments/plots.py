"""Figures of the sweeps, mirroring the paper's Fig. 8 (Exp. 1) and Figs. 9-12 (Exp. 2).

Drawn from the runs table (`<exp>_runs.csv`, runs whose status is ok), not from the mean ± std
summary: every point is the median over its runs with the interquartile range as its bar, so
a bar never reaches below the smallest run (a runtime below zero cannot be drawn), and
runtimes, spread over decades, go on a log axis. Each legend says what the marks are and how
many runs each point holds. The images carry no titles (captions belong to the text that
shows them), only axis labels and panel letters. PNG, PDF or SVG; written atomically.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcbha.scenarios.output import writing

from .tables import Row

FORMATS = ("png", "pdf", "svg")

EXP2_FIGURES = (  # (file stem, metric, y label, log axis)
    ("fig9_path_length", "actual_length", "path length (cells, sum over agents)", False),
    ("fig9b_length_per_task", "length_per_task", "path length per task routed (cells)", False),
    ("fig10_estimate_difference", "length_abs_error",
     "|actual − predicted| length (cells)", False),
    ("fig11_planning_runtime", "plan_runtime_s", "path planning runtime (s)", True),
    ("fig12_allocation_runtime", "runtime_s", "allocation runtime (s)", True),
)
ESTIMATORS = (("eq8", "Eq. 8 (shelf-aware)"), ("euclid", "Euclidean"),
              ("manhattan", "Manhattan"), ("exact", "exact grid distance"))
MARKS = "median; bar: interquartile range"


@dataclass(frozen=True)
class Spread:
    """Median and quartiles of one point's runs (NaN when it has none)."""
    median: float
    q1: float
    q3: float
    n: int


def spread(values: Sequence[object]) -> Spread:
    xs = np.array([float(v) for v in values if isinstance(v, (int, float))
                   and not isinstance(v, bool) and np.isfinite(float(v))])
    if xs.size == 0:
        return Spread(np.nan, np.nan, np.nan, 0)
    q1, med, q3 = np.percentile(xs, [25, 50, 75])
    return Spread(float(med), float(q1), float(q3), int(xs.size))


def plot_experiment(name: str, summary: Sequence[Row], rows: Sequence[Row], out: Path,
                    fmt: str = "png") -> list[Path]:
    """Every figure of experiment `name` into `out` (`summary` is not needed: the figures are
    drawn from the runs; the argument stays for callers that pass both)."""
    if fmt not in FORMATS:
        raise ValueError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    ok = [r for r in rows if r.get("status", "ok") == "ok"]
    if name == "exp1":
        return [fig8(ok, out / f"exp1_fig8.{fmt}")]
    files = [by_fleet(ok, metric, ylabel, log, out / f"exp2_{stem}.{fmt}")
             for stem, metric, ylabel, log in EXP2_FIGURES]
    files.append(estimator_errors(ok, out / f"exp2_estimators.{fmt}"))
    return files


# --- the figures -----------------------------------------------------------------------------
def fig8(rows: Sequence[Row], path: Path) -> Path:
    """A/B: runtime and score without capacity; C/D: with capacity (the paper's panels)."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.2))
    panels = (("A", False, "runtime_s", "runtime (s)"), ("B", False, "total_score", "total score"),
              ("C", True, "runtime_s", "runtime (s)"), ("D", True, "total_score", "total score"))
    labels = _labels(rows)
    counts: list[int] = []
    for ax, (letter, cap, metric, ylabel) in zip(axes.ravel(), panels):
        sub = [r for r in rows if bool(r.get("capacity")) == cap]
        points = sorted({(int(r["tasks"]), int(r["agents"])) for r in sub})
        x = np.arange(len(points))
        for k, label in enumerate(labels):
            s = _spreads(sub, label, metric, lambda r: (int(r["tasks"]), int(r["agents"])),
                         points)
            counts += [p.n for p in s if p.n]
            _whiskers(ax, x + (k - (len(labels) - 1) / 2) * 0.08, s, f"C{k}", _MARKERS[k % 6],
                      label, line=True)
        ax.set_xticks(x, [f"({m},{n})" for m, n in points], rotation=30)
        ax.set_xlabel("(tasks, agents)")
        ax.set_ylabel(f"{ylabel}, {'with' if cap else 'without'} capacity")
        if metric == "runtime_s":
            log_axis(ax)
        else:
            ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        _letter(ax, letter)
    _legend(fig, axes.ravel()[0], counts)
    return save_figure(fig, path)


def by_fleet(rows: Sequence[Row], metric: str, ylabel: str, log: bool, path: Path) -> Path:
    """One panel per fleet size (the paper's 20 and 50 agents); per task count one mark per
    algorithm: bars on a linear axis, points on a log axis (a bar has no base there)."""
    plt = pyplot()
    fleets = sorted({int(r["agents"]) for r in rows}) or [0]
    fig, axes = plt.subplots(1, len(fleets), figsize=(5 * len(fleets), 3.6), squeeze=False)
    labels = _labels(rows)
    counts: list[int] = []
    for ax, n in zip(axes[0], fleets):
        sub = [r for r in rows if int(r["agents"]) == n]
        tasks = sorted({int(r["tasks"]) for r in sub})
        series = {lab: _spreads(sub, lab, metric, lambda r: int(r["tasks"]), tasks)
                  for lab in labels}
        counts += [p.n for s in series.values() for p in s if p.n]
        _grouped(ax, tasks, series, log)
        ax.set_xlabel(f"tasks ({n} agents)")
        ax.set_ylabel(ylabel)
    _legend(fig, axes[0][0], counts)
    return save_figure(fig, path)


def estimator_errors(rows: Sequence[Row], path: Path) -> Path:
    """How far each distance estimate of the executed routes is from the executed length:
    Σ|actual − estimate| / Σ actual per run, over the runs of every algorithm."""
    plt = pyplot()
    fleets = sorted({int(r["agents"]) for r in rows}) or [0]
    fig, axes = plt.subplots(1, len(fleets), figsize=(5 * len(fleets), 3.6), squeeze=False)
    counts: list[int] = []
    for ax, n in zip(axes[0], fleets):
        sub = [r for r in rows if int(r["agents"]) == n]
        tasks = sorted({int(r["tasks"]) for r in sub})
        series = {label: [spread([r.get(f"est_error_{e}") for r in sub if int(r["tasks"]) == m])
                          for m in tasks] for e, label in ESTIMATORS}
        counts += [p.n for s in series.values() for p in s if p.n]
        _grouped(ax, tasks, series, log=False)
        ax.set_xlabel(f"tasks ({n} agents)")
        ax.set_ylabel("relative error of the route-length estimate")
    _legend(fig, axes[0][0], counts, what="runs of all algorithms")
    return save_figure(fig, path)


# --- helpers ---------------------------------------------------------------------------------
_MARKERS = "osD^vP"


def pyplot():
    """matplotlib, imported when a figure is drawn (it costs half a second) and headless."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grouped(ax, xs: list[int], series: dict[str, list[Spread]], log: bool) -> None:
    x = np.arange(len(xs))
    width = 0.8 / max(len(series), 1)
    for k, (label, s) in enumerate(series.items()):
        at = x + (k - (len(series) - 1) / 2) * width
        if log:
            _whiskers(ax, at, s, f"C{k}", _MARKERS[k % 6], label, line=False)
        else:
            med = np.array([p.median for p in s])
            ax.bar(at, np.nan_to_num(med), width * 0.92, color=f"C{k}", label=label)
            _whiskers(ax, at, s, "black", None, None, line=False)
    ax.set_xticks(x, [str(v) for v in xs])
    ax.grid(axis="y", alpha=0.3)
    if log:
        log_axis(ax)
    else:
        ax.set_ylim(bottom=0)


def log_axis(ax) -> None:
    """A log y axis whose ticks read as plain numbers (0.5, 2, 10) when it spans few decades."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_yscale("log")
    lo, hi = ax.get_ylim()
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    ax.yaxis.set_major_formatter(plain)
    ax.yaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
    ax.yaxis.set_minor_formatter(plain if hi / max(lo, 1e-300) < 300 else NullFormatter())


def _whiskers(ax, x: np.ndarray, s: list[Spread], colour: str, marker: str | None,
              label: str | None, line: bool) -> None:
    med = np.array([p.median for p in s])
    lo = np.array([p.median - p.q1 for p in s])
    hi = np.array([p.q3 - p.median for p in s])
    ax.errorbar(x, med, yerr=np.vstack([np.nan_to_num(lo), np.nan_to_num(hi)]), color=colour,
                marker=marker, ms=5 if marker else 0, capsize=3, lw=1.2 if line else 0,
                elinewidth=1, label=label)


def _spreads(rows: Sequence[Row], label: str, metric: str, key: Callable[[Row], object],
             keys: list) -> list[Spread]:
    by: dict[object, list[object]] = {}
    for r in rows:
        if r["algorithm"] == label:
            by.setdefault(key(r), []).append(r.get(metric))
    return [spread(by.get(k, [])) for k in keys]


def _labels(rows: Sequence[Row]) -> list[str]:
    return list(dict.fromkeys(str(r["algorithm"]) for r in rows))


def runs_per_point(counts: Sequence[int]) -> str:
    """`n = 10` when every point holds as many runs, else the range."""
    if not counts:
        return "n = 0"
    lo, hi = min(counts), max(counts)
    return f"n = {lo}" if lo == hi else f"n = {lo}–{hi}"


def _legend(fig, ax, counts: Sequence[int], what: str = "runs") -> None:
    """One legend above the panels (never over a bar), saying what the marks mean and n."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=min(len(labels), 4), fontsize=8,
               frameon=False, title=f"{MARKS}; {runs_per_point(counts)} {what} per point",
               title_fontsize=8, bbox_to_anchor=(0.5, 1.0))
    rows = -(-len(labels) // 4) if labels else 0
    fig.tight_layout(rect=(0, 0, 1, 1 - (0.09 + 0.045 * rows) * 3.6 / fig.get_figheight()))


def _letter(ax, letter: str) -> None:
    ax.text(-0.13, 1.02, letter, transform=ax.transAxes, fontsize=11, weight="bold",
            va="bottom")


def save_figure(fig, path: Path) -> Path:
    """Write `path` (its suffix is the format) through the one output writer."""
    import matplotlib.pyplot as plt

    import matplotlib

    fmt = path.suffix.lstrip(".").lower() or "png"
    try:
        # text stays text in SVG and PDF (TrueType), so a figure can be edited and searched
        with matplotlib.rc_context({"svg.fonttype": "none", "pdf.fonttype": 42}), \
                writing(path) as f:
            fig.savefig(f, format=fmt, dpi=150, metadata=_metadata(fmt))
    finally:
        plt.close(fig)
    return path


def _metadata(fmt: str) -> dict:
    """No creation date or tool version in the file: the same runs give the same bytes."""
    if fmt == "png":
        return {"Software": None}
    if fmt == "pdf":
        return {"Creator": None, "Producer": None, "CreationDate": None}
    return {"Creator": None, "Date": None}
