"""Inputs bounded before work starts: each input that used to hang or end in a traceback is
refused with exit 2 and one line naming the file and the field."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import pytest

from gcbha.main import main
from gcbha.scenarios.formats import instance_to_dict, save_instance
from gcbha.scenarios.generate import seeded_instance
from gcbha.scenarios.jsonio import InputFileError, parse_json, read_json
from gcbha.scenarios.limits import LIMITS

DEEP = "[" * 200_000 + "]" * 200_000


@pytest.fixture(scope="module")
def base():
    return instance_to_dict(seeded_instance(1, 4, 6))


@pytest.fixture
def files(tmp_path, base):
    """An instance, an allocation and a plan made for it, and a way to write variants."""
    inst, alloc, plan = (str(tmp_path / n) for n in ("i.json", "a.json", "p.json"))
    (tmp_path / "i.json").write_text(json.dumps(base))
    assert main(["allocate", inst, "--algorithm", "central", "-o", alloc, "--quiet"]) == 0
    assert main(["plan", inst, alloc, "-o", plan]) == 0

    def variant(name, source, change):
        doc = json.loads(open(source).read())
        change(doc)
        path = tmp_path / name
        path.write_text(json.dumps(doc))
        return str(path)

    return tmp_path, inst, alloc, plan, variant


def refused(capsys, args, pattern):
    """Exit 2, one line on stderr, no traceback, matching `pattern`."""
    code = main(args)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert pattern in err, err
    return err


def _all(key, value):
    def change(doc):
        for a in doc["agents"]:
            a[key] = value
    return change


HANGS = [
    ("request", lambda d: d["tasks"][0].update(request=1e12), "tasks[0].request: must be at most"),
    ("capacity", _all("capacity", 0), "agents[0].capacity: must be positive"),
    ("speed", _all("speed", 10**6), "agents[0].speed: must be at most 64"),
]


@pytest.mark.parametrize("name, change, pattern", HANGS)
def test_former_hangs_are_refused_at_once(files, name, change, pattern):
    """As a separate process, so that a regression fails (timeout) instead of hanging."""
    tmp, inst, _, _, variant = files
    path = variant(f"{name}.json", inst, change)
    run = subprocess.run([sys.executable, "-m", "gcbha.main", "allocate", path],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stdout + run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.stderr, run.stderr
    assert lines[0].startswith(f"{path}: {pattern}"), lines[0]


@pytest.mark.parametrize("name, change, pattern", HANGS)
def test_former_hangs_are_refused_by_the_swarm(files, capsys, name, change, pattern):
    tmp, inst, _, _, variant = files
    path = variant(f"{name}.json", inst, change)
    refused(capsys, ["swarm", "--quiet", "--instance", path], f"{path}: {pattern}")


@pytest.mark.parametrize("change, pattern", [
    (lambda d: d["agents"][0].update(id=10**30), "agents[0].id: must be at most 2147483647"),
    (lambda d: d["agents"][0].update(id=-3), "agents[0].id: must be at least 0"),
    (lambda d: d["tasks"][0].update(id=10**30), "tasks[0].id: must be at most"),
    (lambda d: d.update(agents=[]), "agents: must list at least one agent"),
    (lambda d: d["tasks"][0].update(request=1e6), "tasks: decompose into"),
    (lambda d: d["agents"][0].update(capacity=1e-9), "tasks: decompose into"),
    (lambda d: (d["agents"][0].update(capacity=1e-300), d["tasks"][0].update(request=1e9)),
     "tasks: decompose into inf pieces"),
    (lambda d: d["agents"][0].update(size=100), "agents[0].size: must be at most"),
    (lambda d: d["tasks"][0].update(t_end=1e12), "tasks[0].t_end: must be at most"),
    (lambda d: d["agents"][0].update(cargo=["x"] * 100), "agents[0].cargo: 100 entries"),
    (lambda d: d["tasks"][0].update(cargo="c" * 1000), "tasks[0].cargo: 1000 characters"),
])
def test_instance_bounds(files, capsys, change, pattern):
    tmp, inst, _, _, variant = files
    refused(capsys, ["allocate", variant("v.json", inst, change)], f"v.json: {pattern}")


def test_pieces_count_only_when_capacities_count(files, capsys):
    tmp, inst, _, _, variant = files

    def no_capacity(d):
        d["tasks"][0]["request"] = 1e6
        d["params"]["capacity"] = False
    assert main(["allocate", variant("v.json", inst, no_capacity), "--quiet"]) == 0


def test_every_json_input_refuses_deep_nesting(files, capsys):
    tmp, inst, alloc, plan, _ = files
    deep = tmp / "deep.json"
    deep.write_text(DEEP)
    pattern = "deep.json: file: JSON nested more than 64 levels"
    refused(capsys, ["show", str(deep)], pattern)
    refused(capsys, ["allocate", str(deep)], pattern)
    refused(capsys, ["swarm", "--quiet", "--instance", str(deep)], pattern)
    refused(capsys, ["check", inst, str(deep)], pattern)
    refused(capsys, ["plan", inst, str(deep), "-o", str(tmp / "x.json")], pattern)
    refused(capsys, ["plan", inst, "--targets", str(deep), "-o", str(tmp / "x.json")], pattern)
    refused(capsys, ["check-plan", inst, str(deep)], pattern)
    refused(capsys, ["check-plan", inst, plan, "--allocation", str(deep)], pattern)
    refused(capsys, ["check-plan", inst, plan, "--targets", str(deep)], pattern)
    refused(capsys, ["distance", inst, "--estimator", "euclid", "--pairs", str(deep)], pattern)
    assert not (tmp / "x.json").exists()


def test_binary_and_odd_files(files, capsys):
    tmp, inst, alloc, plan, _ = files
    binary = tmp / "bin.json"
    binary.write_bytes(bytes(range(256)) * 4)
    refused(capsys, ["check-plan", inst, str(binary)], "bin.json: file: not UTF-8 text")
    refused(capsys, ["check", inst, str(binary)], "bin.json: file: not UTF-8 text")
    refused(capsys, ["show", str(tmp)], "file: is a directory")
    fifo = tmp / "fifo.json"
    os.mkfifo(fifo)
    refused(capsys, ["show", str(fifo)], "fifo.json: file: is not a regular file")


@pytest.mark.parametrize("change, pattern", [
    (lambda d: d["agents"][0].update(tasks="x"), "agents[0].tasks: expected a list"),
    (lambda d: d["agents"][0].update(id="0"), "agents[0].id: expected an integer"),
    (lambda d: d["agents"][0].update(id=99), "agents[0].id: agent 99 is not an agent of"),
    (lambda d: d["agents"][0]["route"][0].update(eta=float("nan")),
     "agents[0].route[0].eta: NaN is not a JSON number"),
    (lambda d: d["agents"][0]["route"][0].update(eta=float("inf")),
     "agents[0].route[0].eta: Infinity is not a JSON number"),
    (lambda d: d["agents"][0]["route"][0].update(eta=-1), "agents[0].route[0].eta: must not be"),
    (lambda d: d["agents"][0]["route"][0].update(pos=["a", 0]),
     "agents[0].route[0].pos[0]: expected an integer"),
    (lambda d: d["agents"][0]["route"][0].update(kind="drop"),
     "agents[0].route[0].kind: expected \"pickup\" or \"delivery\""),
    (lambda d: d["agents"][0]["route"][0].update(task=4242),
     "agents[0].route[0].task: task 4242 is not among agent"),
    (lambda d: d["agents"][0]["tasks"][0].update(parent=4242, id=4242),
     "agents[0].tasks[0].parent: task 4242 is not a task of"),
    (lambda d: d.update(unassigned=[{"task": 4242}]), "unassigned[0].task: task 4242 is not"),
])
@pytest.mark.parametrize("command", ["check", "plan"])
def test_allocation_is_checked_before_use(files, capsys, change, pattern, command):
    tmp, inst, alloc, _, variant = files

    def busy_first(d):  # the first agent with a route, moved to the front
        d["agents"].sort(key=lambda a: not a["route"])
        change(d)
    path = variant("bad.json", alloc, busy_first)
    args = [inst, path] if command == "check" else [inst, path, "-o", str(tmp / "x.json")]
    refused(capsys, [command, *args], f"bad.json: {pattern}")
    assert not (tmp / "x.json").exists()


@pytest.mark.parametrize("change, pattern", [
    (lambda d: d.update(tick=0), "tick: must be positive"),
    (lambda d: d.update(tick="1"), "tick: expected a number"),
    (lambda d: d["agents"][0].update(moves="x"), "agents[0].moves: expected a list"),
    (lambda d: d["agents"][0].update(moves=[[0, 0, 0, 1, 1]]), "agents[0].moves[0]: expected"),
    (lambda d: d["agents"][0].update(moves=[[5, 0, 0, 1, 1, 0]]), "agents[0].moves[0]: arrives"),
    (lambda d: d["agents"][0].update(moves=[[-1, 0, 0, 1, 1, 0]]),
     "agents[0].moves[0][0]: must be at least 0"),
    (lambda d: d["agents"][0].update(id=77), "agents[0].id: agent 77 is not an agent of"),
    (lambda d: d["agents"][0].update(colour="red"), "agents[0].colour: unknown field"),
    (lambda d: d.update(stats={"nodes": "many"}), "stats.nodes: expected an integer"),
])
def test_plan_is_checked_before_use(files, capsys, change, pattern):
    tmp, inst, _, plan, variant = files
    refused(capsys, ["check-plan", inst, variant("bad.json", plan, change)], f"bad.json: {pattern}")


@pytest.mark.parametrize("text, pattern", [
    ('{"a": NaN}', "a: NaN is not a JSON number"),
    ('{"a": [1, -Infinity]}', "a[1]: -Infinity is not a JSON number"),
    ('{"a": 1e400}', "a: a number too large for a float"),
    ('{"a": "1e400", "b": [0, -2e308]}', "b[1]: a number too large for a float"),
    ('{"a": {"b": 1, "b": 2}}', 'a: key "b" appears twice'),
    ('{"a": ' + "9" * 500 + "}", "a: an integer of more than 100 digits"),
    ("9" * 5000, "file: an integer of more than 100 digits"),
    (DEEP, "file: JSON nested more than 64 levels"),
    ("[" * 65 + "]" * 65, "file: JSON nested more than 64 levels"),
])
def test_the_json_reader_names_the_field(text, pattern):
    with pytest.raises(InputFileError) as err:
        parse_json(text, "f.json")
    assert str(err.value).startswith(f"f.json: {pattern}"), str(err.value)


def test_the_json_reader_reads_what_is_fine(tmp_path):
    path = tmp_path / "ok.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps({"a": [1, 2.5, "\u00e9"]}).encode())
    assert read_json(path) == {"a": [1, 2.5, "\u00e9"]}
    assert parse_json("[" * 64 + "]" * 64, "x") is not None
    big = tmp_path / "big.json"
    big.write_text(" " * 2000 + "1")
    with pytest.raises(InputFileError, match="big.json: file: 2001 bytes, more than the 1000"):
        read_json(big, max_bytes=1000)


def test_generated_files_stay_within_the_bounds(tmp_path, capsys):
    refused(capsys, ["instance", "--seed", "1", "--agents", "3", "--tasks", "3",
                     "--small-capacity", "0", "-o", str(tmp_path / "o.json")],
            "argument --small-capacity: expected a number in (0, 1e9]")
    refused(capsys, ["instance", "--seed", "1", "--agents", "3", "--tasks",
                     str(LIMITS.max_tasks + 1), "-o", str(tmp_path / "o.json")],
            "argument --tasks: expected an integer in 0..")
    refused(capsys, ["instance", "--seed", "1", "--agents", "3", "--tasks", "40",
                     "--large-tasks", "0.9", "--large-request", "100000", "100000",
                     "-o", str(tmp_path / "o.json")], "tasks: decompose into")
    assert not (tmp_path / "o.json").exists()


def test_limits_are_said_in_one_line():
    line = LIMITS.describe()
    assert "\n" not in line and "speeds 1..64" in line and str(LIMITS.max_pieces) in line


def test_a_saved_instance_at_the_bounds_reads_back(tmp_path):
    inst = seeded_instance(2, 3, 4)
    inst.agents[0] = replace(inst.agents[0], id=LIMITS.max_id)
    save_instance(inst, tmp_path / "i.json")
    assert main(["show", str(tmp_path / "i.json"), "--no-map"]) == 0


def test_map_files_are_read_as_safely(tmp_path, capsys):
    binary = tmp_path / "bin.map"
    binary.write_bytes(b"type octile\n\x80\x81")
    huge = tmp_path / "huge.map"
    huge.write_text("type octile\nheight 100000000\nwidth 100000000\nmap\n....\n")
    for path, pattern in ((binary, "bin.map: not UTF-8 text"),
                          (huge, "huge.map: header: 100000000x100000000 is outside")):
        refused(capsys, ["instance", "--seed", "1", "--agents", "2", "--tasks", "2", "--map",
                         str(path), "-o", str(tmp_path / "o.json")], pattern)
