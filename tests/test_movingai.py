"""MovingAI .scen and mapf-visualizer files, and `gcbha mapf`."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from gcbha.main import main
from gcbha.scenarios.movingai import (ScenAgent, ScenFormatError, positions, read_scen,
                                      visualizer_text, write_scen)

DATA = Path(__file__).parent / "data" / "movingai"
MICRO = DATA / "micro"


@pytest.fixture()
def gcbha(capsys):
    def run(*args: str):
        code = main(list(args))
        out = capsys.readouterr()
        return code, out.out, out.err
    return run


def test_scen_round_trip(tmp_path):
    rows = read_scen(MICRO / "rand8x8_s1.scen")
    assert len(rows) == 8 and rows[0].start == (5, 5) and rows[0].goal == (0, 4)
    write_scen(tmp_path / "x.scen", rows)
    assert read_scen(tmp_path / "x.scen") == rows
    assert read_scen(tmp_path / "x.scen", 3) == rows[:3]


@pytest.mark.parametrize("text,msg", [
    ("", "line 1: expected 'version 1'"),
    ("version 1\n0\tm.map\t8\t8\t1\t1\n", "line 2: expected 9 fields"),
    ("version 1\n0\tm.map\t8\t8\ta\t1\t2\t2\t3\n", "line 2: expected integers"),
])
def test_bad_scen_is_one_line(tmp_path, text, msg):
    (tmp_path / "bad.scen").write_text(text)
    with pytest.raises(ScenFormatError, match=msg):
        read_scen(tmp_path / "bad.scen")


def test_visualizer_text():
    moves = [[(0, 0, 0, 1, 1, 0), (1, 1, 0, 3, 1, 0), (3, 1, 0, 4, 1, 1)], []]
    assert positions(moves[0], (0, 0), 5) == [(0, 0), (1, 0), (1, 0), (1, 0), (1, 1), (1, 1)]
    text = visualizer_text([(0, 0), (5, 5)], moves)
    assert text.splitlines() == ["0:(0,0),(5,5),", "1:(1,0),(5,5),", "2:(1,0),(5,5),",
                                 "3:(1,0),(5,5),", "4:(1,1),(5,5),"]


def test_mapf_command_solves_and_writes(tmp_path, gcbha):
    code, out, err = gcbha("mapf", str(MICRO / "mapf_swap4.map"), str(MICRO / "mapf_swap4.scen"),
                           "--agents", "4", "-o", str(tmp_path / "p.json"), "--paths",
                           str(tmp_path / "p.txt"))
    assert code == 0, err
    assert "optimal, sum of costs 28, lower bound 28" in out
    assert json.loads((tmp_path / "p.json").read_text())["format"] == "gcbha.plan/1"
    lines = (tmp_path / "p.txt").read_text().splitlines()
    assert lines[0] == "0:(0,2),(4,2),(2,4),(2,0)," and len(lines) >= 8
    code, out, err = gcbha("mapf", str(MICRO / "rand8x8_s1.map"), str(MICRO / "rand8x8_s1.scen"),
                           "--agents", "8", "--solver", "ecbs", "--w", "1.2", "--csv")
    header, row = out.strip().splitlines()
    rec = dict(zip(header.split(","), row.split(",")))
    assert code == 0 and rec["status"] == "bounded" and rec["agents"] == "8"
    assert int(rec["lower_bound"]) <= 52 <= int(rec["soc"]) <= 1.2 * int(rec["lower_bound"])


def test_mapf_timeout_reports_bound_and_exits_1(gcbha):
    code, out, err = gcbha("mapf", str(MICRO / "rand10x10_s12.map"),
                           str(MICRO / "rand10x10_s12.scen"), "--agents", "14", "--solver",
                           "cbs", "--time-limit", "0.3", "--csv")
    rec = dict(zip(*(ln.split(",") for ln in out.strip().splitlines())))
    assert code == 1 and rec["status"] == "timeout" and rec["soc"] == ""
    assert int(rec["lower_bound"]) >= 124 and int(rec["nodes"]) > 0
    assert "no plan" in err


@pytest.mark.parametrize("args,msg", [
    (["--agents", "0"], "argument --agents: expected an integer in 1.."),
    (["--agents", "99"], "99 agents asked for, the file has 8"),
    (["--agents", "2", "--time-limit", "0"], "argument --time-limit: expected a number in (0,"),
])
def test_mapf_bad_input_exits_2(gcbha, args, msg):
    code, out, err = gcbha("mapf", str(MICRO / "rand8x8_s1.map"), str(MICRO / "rand8x8_s1.scen"),
                           *args)
    assert code == 2 and msg in err and len(err.strip().splitlines()) == 1


def test_mapf_shared_start_is_refused(tmp_path, gcbha):
    rows = read_scen(MICRO / "rand8x8_s1.scen", 2)
    rows = [rows[0], ScenAgent(rows[0].start, rows[1].goal, 0, "x", 8, 8, 1.0)]
    write_scen(tmp_path / "same.scen", rows)
    code, out, err = gcbha("mapf", str(MICRO / "rand8x8_s1.map"), str(tmp_path / "same.scen"),
                           "--agents", "2")
    assert code == 2 and "agents 0 and 1: starts overlap" in err
