"""gcbha.instance/1: round trips, and one refusal per kind of bad file."""
from __future__ import annotations

import copy
import json
import re

import numpy as np
import pytest

from gcbha.scenarios.formats import (FORMAT, FormatError, instance_from_dict, instance_to_dict,
                                     load_instance, save_instance)
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.grid import GridMap


def test_round_trip_hand_instance(tiny_hand_instance, tmp_path):
    path = tmp_path / "i.json"
    save_instance(tiny_hand_instance, path)
    loaded = load_instance(path)
    assert loaded == tiny_hand_instance
    assert loaded.layout == tiny_hand_instance.layout
    assert json.loads(path.read_text())["format"] == FORMAT
    assert [p.name for p in tmp_path.iterdir()] == ["i.json"]  # no temp file left behind


def test_round_trip_generated_with_and_without_layout(tmp_path, movingai_dir):
    default = generate_instance(np.random.default_rng(1), 10, 20)
    grid = GridMap.read_movingai(movingai_dir / "micro" / "rand10x10_s12.map")
    moving = generate_instance(np.random.default_rng(1), 3, 5, grid=grid, large_agent_share=0)
    for name, inst in (("a.json", default), ("b.json", moving)):
        save_instance(inst, tmp_path / name)
        assert load_instance(tmp_path / name) == inst
    assert "layout" not in json.loads((tmp_path / "b.json").read_text())["map"]


def test_dict_round_trip_keeps_parent(tiny_hand_instance):
    data = instance_to_dict(tiny_hand_instance)
    data["tasks"][1]["parent"] = 7
    assert instance_from_dict(json.loads(json.dumps(data))).tasks[1].parent == 7


def _set(path, value):
    """A mutation that sets `data[path...] = value` (a missing key path deletes it)."""
    def apply(data):
        *parents, last = path
        target = data
        for key in parents:
            target = target[key]
        if value is _DELETE:
            del target[last]
        else:
            target[last] = value
    return apply


_DELETE = object()


def _grid_row(y, row):
    return _set(("map", "grid", y), row)


BAD = [
    # (id, mutation, field, reason pattern)
    ("unknown format", _set(("format",), "gcbha.plan/1"), "format", "unknown format"),
    ("unknown version", _set(("format",), "gcbha.instance/2"), "format", "unsupported version"),
    ("format not a string", _set(("format",), 1), "format", "expected a string"),
    ("missing agents", _set(("agents",), _DELETE), "agents", "missing"),
    ("extra top-level field", _set(("extra",), 1), "extra", "unknown field"),
    ("extra agent field", _set(("agents", 0, "colour"), "red"), r"agents\[0\]\.colour",
     "unknown field"),
    ("missing task field", _set(("tasks", 1, "t_end"), _DELETE), r"tasks\[1\]\.t_end", "missing"),
    ("tasks not a list", _set(("tasks",), {}), "tasks", "expected a list"),
    ("width mismatch", _set(("map", "width"), 17), r"map\.grid\[0\]", "16 cells"),
    ("height mismatch", _set(("map", "height"), 8), r"map\.grid", "9 rows"),
    ("short grid row", _grid_row(4, "." * 15), r"map\.grid\[4\]", "15 cells"),
    ("bad grid character", _grid_row(0, "...T" + "." * 12), r"map\.grid\[0\]", "column 3"),
    ("grid row not a string", _grid_row(0, 5), r"map\.grid\[0\]", "expected a string"),
    ("layout does not match grid", _grid_row(0, "@" + "." * 15), "map.layout", r"\(0, 0\)"),
    ("invalid layout", _set(("map", "layout", "w"), 5), "map.layout", "cross-aisles"),
    ("layout field wrong type", _set(("map", "layout", "l"), "4"), r"map\.layout\.l",
     "expected an integer"),
    ("agent off the map", _set(("agents", 0, "pos"), [16, 0]), r"agents\[0\]\.pos", "off the"),
    ("agent on a blocked cell", _set(("agents", 0, "pos"), [3, 2]), r"agents\[0\]\.pos",
     "blocked"),
    ("2x2 footprint half blocked", _set(("agents", 1, "pos"), [2, 1]), r"agents\[1\]\.pos",
     "2x2 footprint"),
    ("position of three numbers", _set(("agents", 0, "pos"), [0, 0, 0]), r"agents\[0\]\.pos",
     r"expected \[x, y\]"),
    ("position not integers", _set(("agents", 0, "pos"), [0.5, 0]), r"agents\[0\]\.pos\[0\]",
     "expected an integer"),
    ("pickup on a blocked cell", _set(("tasks", 0, "pickup"), [4, 2]), r"tasks\[0\]\.pickup",
     "blocked"),
    ("delivery off the map", _set(("tasks", 1, "delivery"), [0, -1]), r"tasks\[1\]\.delivery",
     "off the"),
    ("duplicate agent id", _set(("agents", 1, "id"), 0), r"agents\[1\]\.id", "duplicate"),
    ("duplicate task id", _set(("tasks", 1, "id"), 0), r"tasks\[1\]\.id", "duplicate"),
    ("id is a boolean", _set(("tasks", 0, "id"), True), r"tasks\[0\]\.id", "expected an integer"),
    ("zero request", _set(("tasks", 0, "request"), 0), r"tasks\[0\]\.request", "positive"),
    ("negative request", _set(("tasks", 0, "request"), -5), r"tasks\[0\]\.request", "positive"),
    ("request not a number", _set(("tasks", 0, "request"), "20"), r"tasks\[0\]\.request",
     "expected a number"),
    ("negative capacity", _set(("agents", 0, "capacity"), -1), r"agents\[0\]\.capacity",
     "positive"),
    ("t_end before t_start", _set(("tasks", 1, "t_end"), 4), r"tasks\[1\]\.t_end", "before"),
    ("negative t_start", _set(("tasks", 0, "t_start"), -1), r"tasks\[0\]\.t_start", "negative"),
    ("NaN time", _set(("tasks", 0, "t_start"), float("nan")), r"tasks\[0\]\.t_start", "finite"),
    ("infinite value", _set(("tasks", 0, "value"), float("inf")), r"tasks\[0\]\.value", "finite"),
    ("negative value", _set(("tasks", 0, "value"), -1), r"tasks\[0\]\.value", "negative"),
    ("empty cargo list", _set(("agents", 0, "cargo"), []), r"agents\[0\]\.cargo", "at least one"),
    ("empty task cargo", _set(("tasks", 0, "cargo"), ""), r"tasks\[0\]\.cargo", "non-empty"),
    ("parent not an integer", _set(("tasks", 0, "parent"), "x"), r"tasks\[0\]\.parent",
     "expected an integer"),
    ("zero speed", _set(("agents", 0, "speed"), 0), r"agents\[0\]\.speed", "at least 1"),
    ("speed not dividing the fastest", _set(("agents", 0, "speed"), 3), r"agents\[1\]\.speed",
     "does not divide"),
    ("zero size", _set(("agents", 0, "size"), 0), r"agents\[0\]\.size", "at least 1"),
    ("lambda zero", _set(("params", "lambda"), 0), r"params\.lambda", r"\(0, 1\]"),
    ("lambda above one", _set(("params", "lambda"), 1.5), r"params\.lambda", r"\(0, 1\]"),
    ("capacity flag not a boolean", _set(("params", "capacity"), 1), r"params\.capacity",
     "true or false"),
    ("request group zero", _set(("params", "request_group"), 0), r"params\.request_group",
     "positive"),
]


@pytest.mark.parametrize("mutate, field, reason", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_file_is_refused(tiny_hand_instance, tmp_path, mutate, field, reason):
    data = copy.deepcopy(instance_to_dict(tiny_hand_instance))
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))  # NaN and Infinity become JSON's non-standard literals
    with pytest.raises(FormatError) as err:
        load_instance(path)
    message = str(err.value)
    assert "\n" not in message
    assert re.match(rf"^{re.escape(str(path))}: {field}: .*{reason}", message), message


@pytest.mark.parametrize("text, field", [
    ('{"format": "gcbha.instance/1",', "line 1 column"),
    ("[1, 2]", r"\(top level\)"),
    ("", "line 1 column 1"),
])
def test_not_an_instance_document(tmp_path, text, field):
    path = tmp_path / "x.json"
    path.write_text(text)
    with pytest.raises(FormatError, match=rf"^{re.escape(str(path))}: {field}"):
        load_instance(path)


def test_unreadable_file(tmp_path):
    with pytest.raises(FormatError, match=r"nope\.json: file: cannot read"):
        load_instance(tmp_path / "nope.json")


def test_format_error_is_a_value_error_with_parts():
    err = FormatError("f.json", "tasks[3].pickup", "is\non a blocked cell")
    assert isinstance(err, ValueError)
    assert str(err) == "f.json: tasks[3].pickup: is on a blocked cell"
    assert (err.source, err.field) == ("f.json", "tasks[3].pickup")


MINIMAL = {
    "map": {"grid": ["......", ".@@@@.", "......"]},
    "agents": [{"id": 0, "pos": [0, 0]}, {"id": 1, "pos": [5, 2]}],
    "tasks": [{"id": 0, "pickup": [1, 0], "delivery": [4, 2], "t_start": 0, "t_end": 40,
               "request": 20}],
}


def test_minimal_hand_written_instance_gets_its_defaults(tmp_path):
    path = tmp_path / "min.json"
    path.write_text(json.dumps(MINIMAL))
    inst = load_instance(path)
    assert (inst.grid.width, inst.grid.height) == (6, 3) and inst.layout is None
    a = inst.agents[0]
    assert (a.capacity, a.cargo, a.speed, a.size) == (100.0, ("general",), 1, 1)
    t = inst.tasks[0]
    assert (t.cargo, t.value, t.parent, t.root) == ("general", 200.0, None, 0)
    assert (inst.params.lam, inst.params.request_group, inst.params.capacity) == (0.1, 50.0, True)
    # writing it out spells every default, and reads back as the same instance
    save_instance(inst, tmp_path / "full.json")
    assert load_instance(tmp_path / "full.json") == inst
    off = copy.deepcopy(MINIMAL)
    off["params"] = {"capacity": False}
    del off["tasks"][0]["t_start"]
    no_capacity = instance_from_dict(off)
    assert no_capacity.tasks[0].value == 100.0 and no_capacity.tasks[0].t_start == 0.0


def test_minimal_instance_allocates_and_plans(tmp_path, capsys):
    from gcbha.main import main

    inst, alloc, plan = (str(tmp_path / n) for n in ("i.json", "a.json", "p.json"))
    (tmp_path / "i.json").write_text(json.dumps(MINIMAL))
    assert main(["allocate", inst, "-o", alloc, "--quiet"]) == 0
    assert main(["check", inst, alloc]) == 0
    assert main(["plan", inst, alloc, "-o", plan]) == 0
    assert main(["check-plan", inst, plan, "--allocation", alloc]) == 0
    assert "valid" in capsys.readouterr().out


def test_stated_width_and_height_must_match_the_grid():
    bad = copy.deepcopy(MINIMAL)
    bad["map"]["width"] = 7
    with pytest.raises(FormatError, match=r"map\.grid\[0\]: 6 cells, but map\.width is 7"):
        instance_from_dict(bad)
