"""`gcbha plan`, `gcbha check-plan`, `gcbha distance`: results, and bad input as one line."""
from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from gcbha.main import main

from gcbha.scenarios.formats import save_instance
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import Agent, Instance, Task

@dataclass
class Run:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture()
def gcbha(capsys):
    def run(*args: str) -> Run:
        code = main(list(args))
        out = capsys.readouterr()
        return Run(code, out.out, out.err)
    return run


@pytest.fixture()
def files(tmp_path):
    grid = GridMap.from_rows(["@@@@@@@@@@@@", "............", "............", "............",
                              "@@@@@@@@@@@@"])
    tasks = [Task(1, (6, 1), (11, 3), 0.0, 100.0, 10.0), Task(2, (0, 3), (5, 3), 0.0, 100.0, 10.0)]
    inst = Instance(grid, [Agent(0, (0, 1), speed=2, size=2), Agent(1, (11, 2), speed=1)], tasks)
    save_instance(inst, tmp_path / "inst.json")
    (tmp_path / "targets.json").write_text(json.dumps(
        {"format": "gcbha.targets/1", "targets": {"0": [[11, 2]], "1": [[0, 2], [5, 3]]}}))
    (tmp_path / "alloc.json").write_text(json.dumps(
        {"format": "gcbha.allocation/1", "algorithm": "test", "agents": [
            {"id": 0, "route": [{"task": 1, "kind": "pickup", "pos": [6, 1], "eta": 3},
                                {"task": 1, "kind": "delivery", "pos": [11, 3], "eta": 6}]},
            {"id": 1, "route": [{"task": 2, "kind": "pickup", "pos": [0, 3], "eta": 11}]}]}))
    return tmp_path


def test_plan_with_targets_then_check(files, gcbha):
    out = files / "plan.json"
    r = gcbha("plan", str(files / "inst.json"), "--targets", str(files / "targets.json"),
              "--solver", "cbs", "-o", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["format"] == "gcbha.plan/1" and data["tick"] == 0.5
    assert data["solver"].endswith("cbs") and data["stats"]["replans"] >= 1
    r = gcbha("check-plan", str(files / "inst.json"), str(out), "--targets",
              str(files / "targets.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "valid" in r.stdout


def test_plan_from_allocation_is_lifelong(files, gcbha):
    out = files / "plan.json"
    r = gcbha("plan", str(files / "inst.json"), str(files / "alloc.json"), "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["solver"].startswith("lifelong/")
    r = gcbha("check-plan", str(files / "inst.json"), str(out), "--allocation",
              str(files / "alloc.json"))
    assert r.returncode == 0, r.stdout


def test_check_plan_reports_the_first_violation(files, gcbha):
    out = files / "plan.json"
    assert gcbha("plan", str(files / "inst.json"), "--targets", str(files / "targets.json"),
                 "-o", str(out)).returncode == 0
    data = json.loads(out.read_text())
    data["agents"][1]["moves"][0][3] += 5  # a move that takes too long
    out.write_text(json.dumps(data))
    r = gcbha("check-plan", str(files / "inst.json"), str(out))
    assert r.returncode == 1
    assert "invalid" in r.stdout and "ticks" in r.stdout


@pytest.mark.parametrize("what", ["missing", "notjson", "format", "cell", "agent"])
def test_a_bad_targets_file_for_plan_exits_2_with_one_line_naming_it(files, gcbha, what):
    bad = files / "bad.json"
    content = {"missing": None, "notjson": "{", "format": json.dumps({"format": "x"}),
               "cell": json.dumps({"format": "gcbha.targets/1", "targets": {"0": [[1]]}}),
               "agent": json.dumps({"format": "gcbha.targets/1", "targets": {"7": [[1, 1]]}})}
    if content[what] is not None:
        bad.write_text(content[what])
    r = gcbha("plan", str(files / "inst.json"), "--targets", str(bad), "-o",
              str(files / "p.json"))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert "bad.json" in r.stderr


def test_bad_instance_and_plan_files(files, gcbha):
    (files / "broken.json").write_text('{"format": "gcbha.instance/1"}')
    r = gcbha("check-plan", str(files / "broken.json"), str(files / "targets.json"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    r = gcbha("check-plan", str(files / "inst.json"), str(files / "targets.json"))
    assert r.returncode == 2 and "format" in r.stderr and "Traceback" not in r.stderr


def test_distance_prints_a_json_list(files, gcbha):
    (files / "pairs.json").write_text(json.dumps([[[0, 1], [11, 3]], [[0, 2], [0, 2]]]))
    r = gcbha("distance", str(files / "inst.json"), "--estimator", "exact", "--pairs",
              str(files / "pairs.json"))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout) == [13.0, 0.0]
    r = gcbha("distance", str(files / "inst.json"), "--estimator", "eq8", "--pairs",
              str(files / "pairs.json"))
    assert r.returncode == 2 and "eq8" in r.stderr
