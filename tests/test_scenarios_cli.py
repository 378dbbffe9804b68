"""`gcbha instance` and `gcbha show`, through the real entry point."""
from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest

from gcbha.main import main
from gcbha.scenarios.formats import load_instance


def test_instance_writes_a_valid_file_and_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    args = ["instance", "--seed", "4", "--agents", "10", "--tasks", "20"]
    assert main([*args, "-o", str(a)]) == 0
    assert main([*args, "-o", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    inst = load_instance(a)
    assert len(inst.agents) == 10 and len(inst.tasks) == 20 and inst.layout is not None
    assert "10 agents" in capsys.readouterr().out


def test_instance_options(tmp_path):
    out = tmp_path / "i.json"
    assert main(["instance", "--seed", "1", "--agents", "10", "--tasks", "20", "--no-capacity",
                 "--large-agents", "0.3", "--large-tasks", "0", "--special", "0.5",
                 "-o", str(out)]) == 0
    inst = load_instance(out)
    assert not inst.params.capacity and {t.value for t in inst.tasks} == {100.0}
    assert sum(a.size == 2 for a in inst.agents) == 3
    assert sum(t.cargo == "special" for t in inst.tasks) == 10


def test_instance_on_a_movingai_map(tmp_path, movingai_dir):
    out = tmp_path / "m.json"
    path = movingai_dir / "maps" / "warehouse-10-20-10-2-1.map"
    assert main(["instance", "--seed", "1", "--agents", "5", "--tasks", "5", "--map", str(path),
                 "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    assert (data["map"]["width"], data["map"]["height"]) == (161, 63)
    assert "layout" not in data["map"]


def test_show_prints_map_and_tables(tmp_path, capsys):
    out = tmp_path / "i.json"
    main(["instance", "--seed", "2", "--agents", "10", "--tasks", "20", "-o", str(out)])
    capsys.readouterr()
    assert main(["show", str(out)]) == 0
    text = capsys.readouterr().out
    rows = [ln for ln in text.splitlines() if len(ln) == 80 and set(ln) <= set(".@ABpd*")]
    assert len(rows) == 80  # the whole map, unwrapped
    assert "A" in text and "B" in text and "p" in "".join(rows)
    assert "agents" in text and "tasks" in text and "special" in text


@pytest.mark.parametrize("args, match", [
    (["show", "{tmp}/missing.json"], r"missing\.json: file: cannot read"),
    (["show", "{tmp}/bad.json"], r"bad\.json: format: unsupported version"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--map", "{tmp}/bad.map",
      "-o", "{tmp}/o.json"], r"bad\.map: line 4"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--large-agents", "1.5",
      "-o", "{tmp}/o.json"], "argument --large-agents: expected a number in"),
    (["instance", "--seed", "1", "--agents", "0", "--tasks", "3", "-o", "{tmp}/o.json"],
     "argument --agents: expected an integer in 1..1000"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--request-group", "nan",
      "-o", "{tmp}/o.json"], "argument --request-group: expected a number in"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--value-per-request", "inf",
      "-o", "{tmp}/o.json"], "argument --value-per-request: expected a number in"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3",
      "-o", "{tmp}/no/such/dir/o.json"], "o.json: cannot write: no such folder"),
])
def test_bad_show_or_instance_input_exits_2_with_one_line_naming_it(tmp_path, capsys, args, match):
    (tmp_path / "bad.json").write_text(json.dumps({"format": "gcbha.instance/9"}))
    (tmp_path / "bad.map").write_text("type octile\nheight 1\nwidth 1\n.\n")
    assert main([a.replace("{tmp}", str(tmp_path)) for a in args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert re.search(match, err), err


def test_subprocess_entry_point(tmp_path):
    out = tmp_path / "i.json"
    run = subprocess.run([sys.executable, "-m", "gcbha.main", "instance", "--seed", "9",
                          "--agents", "4", "--tasks", "6", "-o", str(out)],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    (tmp_path / "bad.json").write_text('{"format": "gcbha.instance/1", "map": 3}')
    bad = subprocess.run([sys.executable, "-m", "gcbha.main", "show", str(tmp_path / "bad.json")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert "Traceback" not in bad.stderr
    assert bad.stderr.strip() == f"{tmp_path / 'bad.json'}: agents: missing"


def test_table_iii_figures_are_overridable(tmp_path):
    out = tmp_path / "i.json"
    assert main(["instance", "--seed", "1", "--agents", "10", "--tasks", "30",
                 "--small-capacity", "80", "--large-speed", "4", "--large-capacity", "300",
                 "--general-request", "5", "6", "--large-request", "400", "410",
                 "--value-per-request", "2", "-o", str(out)]) == 0
    inst = load_instance(out)
    assert {(a.speed, a.capacity) for a in inst.agents} == {(1, 80.0), (4, 300.0)}
    assert {t.request for t in inst.tasks if t.request < 400} <= {5.0, 6.0}
    assert all(400 <= t.request <= 410 for t in inst.tasks if t.request > 6)
    assert all(t.value == 2 * t.request for t in inst.tasks)


def test_speeds_that_do_not_divide_are_refused(tmp_path, capsys):
    assert main(["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--large-speed", "3",
                 "--small-speed", "2", "-o", str(tmp_path / "o.json")]) == 2
    assert capsys.readouterr().err.strip() == ("instance: speeds: 2 does not divide 3 (the planner "
                                               "needs whole ticks per cell)")
