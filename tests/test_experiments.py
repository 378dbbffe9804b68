"""Experiments 1 and 2 end to end (`--quick`): every row comes from a real run, files are whole."""
from __future__ import annotations

import csv

import pytest

from gcbha.experiments import exp1, exp2
from gcbha.experiments.spec import (EXP1_QUICK_POINTS, EXP1_VARIANTS, EXP2_QUICK_POINTS,
                                    EXP2_VARIANTS, exp1_spec, parse_points, parse_variants)
from gcbha.experiments.tables import markdown_table, read_csv, stat, summarise
from gcbha.main import main


def _rows(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def _png(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 1000, path


def test_exp1_quick_writes_every_run(tmp_path, capsys):
    rc = main(["experiment", "exp1", "--quick", "--out", str(tmp_path), "--seed", "3"])
    header, rows = _rows(tmp_path / "exp1_runs.csv")
    assert header == list(exp1.COLUMNS)
    # every variant × point × capacity × repetition, each a real run with its seed
    assert len(rows) == len(EXP1_VARIANTS) * len(EXP1_QUICK_POINTS) * 2
    assert {r["algorithm"] for r in rows} == {v.label for v in EXP1_VARIANTS}
    assert {(int(r["tasks"]), int(r["agents"])) for r in rows} == set(EXP1_QUICK_POINTS)
    assert {r["capacity"] for r in rows} == {"True", "False"}
    assert {int(r["seed"]) for r in rows} == {3}
    failed = [(r["algorithm"], r["status"]) for r in rows if r["status"] != "ok"]
    assert not failed and rc == 0, failed
    for r in rows:
        assert float(r["total_score"]) > 0
        assert int(r["assigned"]) > 0
    # the capacity-free mode values every task at 100 (Table III): scores differ from capacity's
    scores = {r["capacity"]: float(r["total_score"]) for r in rows if r["algorithm"] == "cbga"}
    assert scores["True"] != scores["False"]

    sheader, summary = _rows(tmp_path / "exp1_summary.csv")
    assert sheader[:5] == ["capacity", "tasks", "agents", "algorithm", "n"]
    assert {"runtime_s_mean", "total_score_std"} <= set(sheader)  # columns, not timings
    assert len(summary) == len(rows)  # one repetition: one summary row per run
    md = (tmp_path / "exp1_summary.md").read_text()
    assert "| capacity | tasks | agents | algorithm | n |" in md and "±" in md
    _png(tmp_path / "exp1_fig8.png")


def test_exp2_quick_plans_and_executes(tmp_path):
    rc = main(["experiment", "exp2", "--quick", "--out", str(tmp_path)])
    header, rows = _rows(tmp_path / "exp2_runs.csv")
    assert header == list(exp2.COLUMNS)
    assert len(rows) == len(EXP2_VARIANTS) * len(EXP2_QUICK_POINTS)
    failed = [(r["algorithm"], r["status"]) for r in rows if r["status"] != "ok"]
    assert not failed and rc == 0, failed
    for r in rows:
        assert int(r["actual_length"]) > 0
        assert int(r["delivered"]) + int(r["missed"]) == int(r["assigned"])
        assert r["conflicts"] in ("0", "")
        # the allocator's own estimate is one of the estimators measured on the same routes
        est = r["estimator"]
        assert float(r[f"pred_{est}"]) == pytest.approx(float(r["predicted_length"]))
    _, summary = _rows(tmp_path / "exp2_summary.csv")
    assert {(int(s["tasks"]), int(s["agents"])) for s in summary} == set(EXP2_QUICK_POINTS)
    for stem in ("fig9_path_length", "fig9b_length_per_task", "fig10_estimate_difference",
                 "fig11_planning_runtime",
                 "fig12_allocation_runtime", "estimators"):
        _png(tmp_path / f"exp2_{stem}.png")


def test_summary_is_mean_and_sample_std_of_ok_rows():
    rows = [{"a": "x", "v": 1.0, "status": "ok"}, {"a": "x", "v": 3.0, "status": "ok"},
            {"a": "x", "v": 100.0, "status": "error: boom"}, {"a": "y", "v": 2.0, "status": "ok"}]
    s = summarise(rows, ["a"], ["v"])
    assert [(r["a"], r["n"], r["v_mean"]) for r in s] == [("x", 2, 2.0), ("y", 1, 2.0)]
    assert s[0]["v_std"] == pytest.approx(2 ** 0.5) and s[1]["v_std"] == 0.0
    assert "| x | 2 | 2 ± 1.41 |" in markdown_table(s, ["a"], ["v"])
    assert stat([]).n == 0


def test_csv_round_trip(tmp_path):
    from gcbha.experiments.tables import write_csv
    rows = [{"a": 1, "b": 0.25, "c": True, "d": None, "e": "ok"}]
    write_csv(tmp_path / "t.csv", rows, ["a", "b", "c", "d", "e"])
    assert read_csv(tmp_path / "t.csv") == rows


def test_spec_seeds_and_parsing():
    spec = exp1_spec(reps=3, seed=10)
    seeds = {(j.tasks, j.agents, j.capacity, j.rep): j.seed for j in spec.jobs()}
    assert seeds[(20, 10, True, 2)] == 12 and seeds[(200, 100, False, 0)] == 10
    assert spec.runs == 7 * 2 * 3 * 4
    assert parse_points("50x20,100X50") == ((50, 20), (100, 50))
    assert [v.request_group for v in parse_variants("gcbha-75,cbga")] == [75.0, None]
    with pytest.raises(ValueError):
        parse_points("50-20")
    with pytest.raises(ValueError):
        parse_variants("nope")


@pytest.mark.parametrize("argv, message", [
    (["experiment", "exp1", "--reps", "0"], "--reps"),
    (["experiment", "exp1", "--points", "5by5"], "--points"),
    (["experiment", "exp2", "--algorithms", "magic"], "--algorithms"),
    (["experiment", "exp2", "--time-limit", "-1"], "--time-limit"),
])
def test_bad_arguments_exit_2_with_one_line(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


def test_rebuild_from_a_runs_csv(tmp_path):
    assert main(["experiment", "exp1", "--quick", "--points", "20x10", "--algorithms",
                 "gcbha-100,cbga", "--out", str(tmp_path / "a")]) == 0
    _, rows = _rows(tmp_path / "a" / "exp1_runs.csv")
    assert len(rows) == 4  # 2 variants × 1 point × 2 capacity modes × 1 repetition
    assert main(["experiment", "exp1", "--from-csv", str(tmp_path / "a" / "exp1_runs.csv"),
                 "--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "exp1_summary.csv").read_text() == \
        (tmp_path / "a" / "exp1_summary.csv").read_text()
    _png(tmp_path / "b" / "exp1_fig8.png")


def test_jobs_give_the_same_rows_in_the_same_order(tmp_path):
    from gcbha.experiments.runner import run
    from gcbha.experiments.spec import Variant

    spec = exp1_spec(reps=2, points=((8, 3),), variants=(Variant("cbga", "cbga"),
                                                         Variant("gcbha-50", "gcbha", 50.0)))
    one = run(spec, tmp_path / "one")
    two = run(spec, tmp_path / "two", jobs=2)
    keys = ("algorithm", "capacity", "seed", "total_score", "score_predicted",
            "orders_on_time", "rounds")
    assert [tuple(r[k] for k in keys) for r in one.rows] == \
           [tuple(r[k] for k in keys) for r in two.rows]
    assert all(r["total_score"] is not None and r["score_predicted"] is not None
               for r in one.rows)


def test_runs_that_hit_max_rounds_are_listed_apart_never_averaged():
    from gcbha.experiments.runner import summary_markdown

    spec = exp1_spec(reps=1, points=((8, 3),))
    base = {"algorithm": "cbga", "status": "ok", "capacity": True, "tasks": 8, "agents": 3,
            "rep": 0}
    rows = [{**base, "seed": 0, "total_score": 10.0, "converged": True, "rounds": 9},
            {**base, "seed": 1, "total_score": 1000.0, "converged": False, "rounds": 2001}]
    summary = summarise(rows, exp1.KEYS, exp1.METRICS)
    assert summary[0]["n"] == 1 and summary[0]["total_score_mean"] == 10.0
    text = summary_markdown(spec, summary, rows)
    assert "1 run(s) reached max_rounds" in text and "seed 1): 2001 rounds" in text
