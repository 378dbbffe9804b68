"""A swarm report says which instance it belongs to, and holds it: render and check need
no guess at the seed."""
from __future__ import annotations

import json

from gcbha.main import main
from gcbha.scenarios.formats import fingerprint, load_instance


def test_report_holds_its_instance_and_save_instance_writes_the_same(tmp_path, capsys):
    report, inst = tmp_path / "r.json", tmp_path / "i.json"
    code = main(["swarm", "--agents", "4", "--tasks", "4", "--seed", "3", "--quiet",
                 "--report", str(report), "--save-instance", str(inst)])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(report.read_text())
    saved = load_instance(inst)
    assert doc["made_for"]["fingerprint"] == fingerprint(saved)
    assert doc["made_for"]["generator"]["seed"] == 3
    assert doc["instance"]["fingerprint"] == fingerprint(saved)


def test_render_takes_the_instance_from_the_report(tmp_path, capsys):
    report, out = tmp_path / "r.json", tmp_path / "routes.png"
    assert main(["swarm", "--agents", "4", "--tasks", "4", "--quiet",
                 "--report", str(report)]) == 0
    assert main(["render", str(report), "-o", str(out)]) == 0, capsys.readouterr().err
    assert out.stat().st_size > 0
    other = tmp_path / "other.json"
    assert main(["instance", "--seed", "9", "--agents", "4", "--tasks", "4",
                 "-o", str(other)]) == 0
    capsys.readouterr()
    assert main(["render", str(report), "--instance", str(other), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_a_piece_nobody_committed_to_is_called_infeasible_only_when_it_is():
    """A report's reason for a piece no robot took: "infeasible" only if no eligible robot,
    leaving its start at once, could meet the window; else it was not won."""
    from dataclasses import replace

    import numpy as np

    from gcbha.agents.allocators.reasons import INFEASIBLE
    from gcbha.planner.distance import make_estimator
    from gcbha.scenarios.generate import generate_instance
    from gcbha.agents.executed import Executed
    from gcbha.swarm.report import NOT_WON, RobotRecord, RunFacts, build_report
    from gcbha.swarm.run import real_tasks

    inst = generate_instance(np.random.default_rng(2), 3, 3)
    first = inst.tasks[0]  # its window closes before any robot could bring it
    inst = replace(inst, tasks=[replace(first, t_start=0.0, t_end=1.0), *inst.tasks[1:]])
    pieces = {t.id: t for t in real_tasks(inst)}
    facts = RunFacts([RobotRecord(a, True, [Executed()], {}) for a in inst.agents], {}, pieces,
                     make_estimator("exact", inst.grid, inst.layout), end=1e4, wall_s=0.0)
    reasons = {m["task"]: m["reason"] for m in build_report(
        inst, facts, "gcbha", "idle")["execution"]["missed"]}
    assert reasons[first.id] == INFEASIBLE
    assert {reasons[t.id] for t in inst.tasks[1:]} == {NOT_WON}


def test_a_run_whose_robots_collided_says_so_and_exits_3(capsys, monkeypatch):
    import gcbha.swarm.report as report_mod

    monkeypatch.setattr(report_mod, "count_conflicts", lambda *a, **k: 2)
    code = main(["swarm", "--agents", "3", "--tasks", "3", "--seed", "3", "--quiet"])
    assert code == 3
    assert "2 pairs of robots collided" in capsys.readouterr().err
