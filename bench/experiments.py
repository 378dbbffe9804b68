"""Print the compact Markdown tables of RESULTS.md from the experiments' runs CSVs.

    python bench/experiments.py exp1 experiments/results/exp1/exp1_runs.csv
    python bench/experiments.py exp2 experiments/results/exp2/exp2_runs.csv
    python bench/experiments.py ratios experiments/results/exp1/exp1_runs.csv
    python bench/experiments.py claims experiments/results/exp1/exp1_runs.csv \
        experiments/results/exp2/exp2_runs.csv
    python bench/experiments.py claims1 experiments/results/exp1/exp1_runs.csv  # Exp. 1 only
    python bench/experiments.py kept experiments/results/exp2/exp2_runs.csv
        # Exp. 2: pieces delivered on time when executed / on time by the evaluator

(The full summaries, every metric, are `<exp>_summary.md` beside the CSVs.)
"""
from __future__ import annotations

import math
import sys
from collections import defaultdict

from gcbha.experiments import exp1, exp2
from gcbha.experiments.tables import markdown_table, read_csv, summarise

TABLES = {
    "exp1": [(("capacity", "tasks", "agents", "algorithm"),
              ("runtime_s", "total_score", "score_predicted", "orders_on_time", "late",
               "rounds", "messages", "unassigned"))],
    "exp2": [(("tasks", "agents", "algorithm"),
              ("actual_length", "length_per_task", "length_abs_error", "length_rel_error",
               "plan_runtime_s", "runtime_s", "delivered", "missed")),
             (("tasks", "agents", "algorithm"),
              ("est_error_eq8", "est_error_manhattan", "est_error_euclid", "est_error_exact"))],
}


RATIOS = (("gcbha-50", "runtime_s"), ("gcbha-100", "runtime_s"), ("gcbha-50", "total_score"),
          ("gcbha-100", "total_score"), ("gcbha-50", "orders_on_time"),
          ("gcbha-100", "orders_on_time"), ("gcbha-50", "messages"), ("gcbha-100", "messages"),
          ("ncar", "total_score"))


def ratios(rows: list[dict]) -> str:
    """Exp. 1 per instance against cbga on the same instance (same seed): geometric means."""
    jobs: dict[tuple, dict] = defaultdict(dict)
    for r in rows:
        if r["status"] == "ok" and r.get("converged") is not False:
            jobs[(r["capacity"], r["tasks"], r["agents"], r["seed"])][r["algorithm"]] = r
    points: dict[tuple, list[dict]] = defaultdict(list)
    for key, by_alg in jobs.items():
        points[key[:3]].append(by_alg)
    name = {"runtime_s": "runtime", "total_score": "score", "messages": "messages",
            "orders_on_time": "on time"}
    head = ["capacity", "(tasks, agents)", "n"] + [f"{name[m]} {a}/cbga" for a, m in RATIOS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key in sorted(points):
        cells = []
        for alg, metric in RATIOS:
            xs = [j[alg][metric] / j["cbga"][metric] for j in points[key]
                  if alg in j and "cbga" in j and j["cbga"][metric]]
            cells.append(f"{math.exp(sum(map(math.log, xs)) / len(xs)):.2f}" if xs else "–")
        lines.append(f"| {key[0]} | ({key[1]},{key[2]}) | {len(points[key])} | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _geo(xs: list[float]) -> float:
    return math.exp(sum(map(math.log, xs)) / len(xs)) if xs else float("nan")


def _mean(xs: list[float]) -> float:
    return sum(xs) / len(xs) if xs else float("nan")


def claims(rows1: list[dict], rows2: list[dict]) -> str:
    """The figures RESULTS.md checks the paper's claims with, computed from the runs."""
    out = []
    # Exp. 1: gcbha vs cbga on the same instance, over all instances, per capacity mode
    jobs: dict[tuple, dict] = defaultdict(dict)
    for r in rows1:
        if r["status"] == "ok" and r.get("converged") is not False:
            jobs[(r["capacity"], r["tasks"], r["agents"], r["seed"])][r["algorithm"]] = r
    for cap in sorted({k[0] for k in jobs}):
        for alg in ("gcbha-50", "gcbha-100"):
            js = [j for k, j in jobs.items() if k[0] == cap and alg in j and "cbga" in j]
            rt = [j[alg]["runtime_s"] / j["cbga"]["runtime_s"] for j in js]
            sc = [j[alg]["total_score"] / j["cbga"]["total_score"] for j in js]
            faster = sum(x < 1 for x in rt)
            line = (f"exp1 capacity={cap} {alg}/cbga over {len(js)} instances: runtime "
                    f"geo-mean {_geo(rt):.2f} (faster in {faster}), score geo-mean "
                    f"{_geo(sc):.2f} (min {min(sc):.2f}, max {max(sc):.2f})")
            if all(j[a].get("orders_on_time") is not None for j in js for a in (alg, "cbga")):
                on = [j[alg]["orders_on_time"] - j["cbga"]["orders_on_time"] for j in js]
                line += (f", orders on time minus cbga's: mean {_mean(on):+.1f} (more in "
                         f"{sum(x > 0 for x in on)}, fewer in {sum(x < 0 for x in on)})")
            out.append(line)
    stuck = [f"{r['algorithm']} ({r['tasks']},{r['agents']}) cap={r['capacity']} seed {r['seed']}"
             f" ({r['rounds']} rounds, {r['runtime_s']:.0f} s)"
             for r in rows1 if r["status"] == "ok" and r.get("converged") is False]
    out.append(f"exp1: {len(rows1)} runs, {sum(r['status'] == 'ok' for r in rows1)} ok; "
               f"not converged: {len(stuck)}" + (": " + "; ".join(stuck) if stuck else ""))
    return "\n".join(out) + "\n" + (claims_exp2(rows2) if rows2 else "")


def claims_exp2(rows2: list[dict]) -> str:
    out = []
    # Exp. 2: runs, plan status, conflicts
    ok = [r for r in exp2.derive(rows2) if r["status"] == "ok"]
    out.append(f"exp2: {len(rows2)} runs, {len(ok)} ok; plan status "
               f"{dict(sorted(defaultdict(int, {s: sum(r['plan_status'] == s for r in ok) for s in {r['plan_status'] for r in ok}}).items()))}; "
               f"conflicts {sum(int(r['conflicts'] or 0) for r in ok)}; targets reached "
               f"{sum(int(r['targets_reached']) for r in ok)} of {sum(int(r['targets']) for r in ok)}; "
               f"first legs by {dict(sorted({p: sum(r['planner'] == p for r in ok) for p in {r['planner'] for r in ok}}.items()))}")
    # Eq. 8 vs Euclid on the same executed routes
    for e in ("eq8", "manhattan", "euclid", "exact"):
        xs = [float(r[f"est_error_{e}"]) for r in ok if r.get(f"est_error_{e}") is not None]
        out.append(f"exp2 est_error_{e}: mean {_mean(xs):.4f}, min {min(xs):.4f}, "
                   f"max {max(xs):.4f} over {len(xs)} runs")
    # shortest paths among the distributed methods (cbga, gcbha-50, ta-priority), per point
    dist = ("cbga", "gcbha-50", "ta-priority")
    by_point: dict[tuple, dict] = defaultdict(lambda: defaultdict(list))
    for r in ok:
        by_point[(r["tasks"], r["agents"])][r["algorithm"]].append(r)
    for metric in ("actual_length", "length_per_task"):
        wins = 0
        cells = []
        for key in sorted(by_point):
            means = {a: _mean([float(r[metric]) for r in by_point[key][a]]) for a in dist
                     if by_point[key][a]}
            best = min(means, key=means.get)
            wins += best == "gcbha-50"
            cells.append(f"({key[0]},{key[1]}): " + ", ".join(f"{a} {means[a]:.1f}"
                                                              for a in dist if a in means))
        out.append(f"exp2 {metric}: gcbha-50 shortest among {'/'.join(dist)} at {wins} of "
                   f"{len(by_point)} points; " + "; ".join(cells))
    return "\n".join(out) + "\n"


def kept(rows: list[dict]) -> str:
    """Per point and algorithm: pieces the simulator delivered on time / pieces on time by
    exact distances (the allocation's promise), summed over the runs, with the range over
    single runs."""
    by: dict[tuple, list[tuple[int, int]]] = defaultdict(list)
    for r in rows:
        by[(int(r["tasks"]), int(r["agents"]), r["algorithm"])].append(
            (int(r["delivered"]), int(r["pieces_on_time"])))
    algs = sorted({k[2] for k in by})
    out = ["| (tasks, agents) | " + " | ".join(algs) + " |", "|---|" + "---|" * len(algs)]
    for pt in sorted({k[:2] for k in by}):
        cells = []
        for a in algs:
            runs = [(d, p) for d, p in by.get((*pt, a), []) if p]
            d, p = sum(x for x, _ in runs), sum(y for _, y in runs)
            cells.append(f"{d}/{p} = {d / p:.2f} (runs {min(x / y for x, y in runs):.2f}-"
                         f"{max(x / y for x, y in runs):.2f})" if runs else "-")
        out.append(f"| {pt} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv: list[str]) -> int:
    if len(argv) == 2 and argv[0] == "kept":
        print(kept(read_csv(argv[1])))
        return 0
    if len(argv) == 2 and argv[0] == "ratios":
        print(ratios(read_csv(argv[1])))
        return 0
    if len(argv) == 3 and argv[0] == "claims":
        print(claims(read_csv(argv[1]), read_csv(argv[2])))
        return 0
    if len(argv) == 2 and argv[0] == "claims1":
        print(claims(read_csv(argv[1]), []))
        return 0
    if len(argv) != 2 or argv[0] not in TABLES:
        print(__doc__.strip().splitlines()[0], file=sys.stderr)
        return 2
    rows = read_csv(argv[1])
    if argv[0] == "exp2":
        rows = exp2.derive(rows)
    headers = exp1.HEADERS if argv[0] == "exp1" else exp2.HEADERS
    for keys, metrics in TABLES[argv[0]]:
        print(markdown_table(summarise(rows, keys, metrics), keys, metrics, headers))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
