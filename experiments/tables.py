"""Result tables: every run as CSV, and mean ± std summaries as CSV and Markdown.

Rows are plain dicts (one per algorithm × point × repetition) so that a table written by one
version of the runner can still be read, summarised and plotted by the next.
"""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from gcbha.scenarios.jsonio import read_text
from gcbha.scenarios.output import write_text

Row = dict[str, object]


def write_csv(path: str | Path, rows: Sequence[Row], columns: Sequence[str]) -> None:
    """All rows with exactly `columns`, written atomically (a reader never sees half a table)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore",
                            lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: _cell(row.get(c)) for c in columns})
    write_text(path, buf.getvalue())


def read_csv(path: str | Path) -> list[Row]:
    """Rows with numbers parsed back (ints stay ints, empty cells become None); the file is
    read as every input file is (a regular file of bounded size: `jsonio.read_text`)."""
    text = read_text(path)
    return [{k: _parse(v) for k, v in r.items()} for r in csv.DictReader(io.StringIO(text))]


@dataclass(frozen=True)
class Stat:
    mean: float
    std: float  # sample standard deviation (ddof = 1); 0 for a single value
    n: int

    def show(self, digits: int = 3) -> str:
        if self.n == 0:
            return "–"
        return f"{_fmt(self.mean, digits)} ± {_fmt(self.std, digits)}"


def stat(values: Iterable[object]) -> Stat:
    xs = [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)
          and math.isfinite(float(v))]
    if not xs:
        return Stat(math.nan, math.nan, 0)
    mean = sum(xs) / len(xs)
    var = sum((x - mean) ** 2 for x in xs) / (len(xs) - 1) if len(xs) > 1 else 0.0
    return Stat(mean, math.sqrt(var), len(xs))


def summarise(rows: Sequence[Row], keys: Sequence[str], metrics: Sequence[str]) -> list[Row]:
    """One row per distinct `keys` tuple (in first-seen order) over the rows whose status is ok
    and whose auction converged:
    `n`, then `<metric>_mean` and `<metric>_std` per metric."""
    groups: dict[tuple, list[Row]] = {}
    for row in rows:
        if row.get("status", "ok") != "ok" or row.get("converged") is False:
            continue  # failed, or an auction cut off at max_rounds: never averaged in
        groups.setdefault(tuple(row.get(k) for k in keys), []).append(row)
    out = []
    for key, members in groups.items():
        summary: Row = dict(zip(keys, key))
        summary["n"] = len(members)
        for m in metrics:
            s = stat(r.get(m) for r in members)
            summary[f"{m}_mean"] = s.mean
            summary[f"{m}_std"] = s.std
        out.append(summary)
    return out


def summary_columns(keys: Sequence[str], metrics: Sequence[str]) -> list[str]:
    return [*keys, "n", *(f"{m}_{s}" for m in metrics for s in ("mean", "std"))]


def markdown_table(summary: Sequence[Row], keys: Sequence[str], metrics: Sequence[str],
                   headers: dict[str, str] | None = None, digits: int = 3) -> str:
    """A GitHub Markdown table: the keys, n, and `mean ± std` per metric."""
    headers = headers or {}
    cols = [*keys, "n", *metrics]
    lines = ["| " + " | ".join(headers.get(c, c) for c in cols) + " |",
             "|" + "|".join("---" for _ in cols) + "|"]
    for row in summary:
        cells = [str(_cell(row.get(k))) for k in keys] + [str(row.get("n", 0))]
        for m in metrics:
            cells.append(Stat(float(row[f"{m}_mean"]), float(row[f"{m}_std"]),
                              int(row.get("n", 0) or 0)).show(digits))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _fmt(x: float, digits: int) -> str:
    if math.isnan(x):
        return "–"
    if x == 0:
        return "0"
    if abs(x) >= 10 ** digits:
        return f"{x:.0f}"
    return f"{x:.{digits}g}"


def _cell(value: object) -> object:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(round(value, 9)) if math.isfinite(value) else str(value)
    return value


def _parse(text: str | None) -> object:
    if text is None or text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text
