"""The radio: its spellings, who hears whom (range, shelves, endpoints that stand nowhere),
the line of sight on a grid, and where a Zenoh publication says its sender stood."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.sight import Sight
from gcbha.transport.radio import Radio, RadioError, Reach


@pytest.mark.parametrize("text, radio", [
    ("full", Radio()), ("range:12", Radio(12.0)), ("range:7.5", Radio(7.5)),
    ("range:20,shelves", Radio(20.0, 0)), ("range:20,shelves:3", Radio(20.0, 3)),
])
def test_spellings_parse_and_print_back(text, radio):
    assert Radio.parse(text) == radio and str(radio) == text
    assert Radio.parse(str(radio)) == radio


@pytest.mark.parametrize("text", ["", "range", "range:", "range:0", "range:-3", "range:nan",
                                  "range:inf", "range:x", "range:5,walls", "range:5,shelves:x",
                                  "range:5,shelves:-1", "range:5,shelves,2", "near:5", 12])
def test_anything_else_is_refused_in_one_line(text):
    with pytest.raises(RadioError) as err:
        Radio.parse(text)
    assert "\n" not in str(err.value) and "expected" in str(err.value)


def test_range_is_euclidean_between_anchors_and_nowhere_hears_all():
    reach = Reach(Radio(5.0))
    assert reach.hears((0, 0), (3, 4)) and not reach.hears((0, 0), (4, 4))
    assert reach.hears(None, (100, 100)) and reach.hears((0, 0), None)
    assert Reach(Radio()).hears((0, 0), (1e6, 0))


def test_the_audience_of_one_sender_is_what_each_link_says():
    grid = GridMap(np.random.default_rng(3).random((30, 40)) < 0.25)
    sight = Sight(grid)
    rng = np.random.default_rng(4)
    for radio in (Radio(8.0), Radio(8.0, 0), Radio(12.0, 2)):
        reach = Reach(radio, sight)
        for _ in range(20):
            xy = np.column_stack([rng.integers(0, 40, 25), rng.integers(0, 30, 25)]).astype(float)
            xy[rng.random(25) < 0.1] = np.nan
            a = (float(rng.integers(0, 40)), float(rng.integers(0, 30)))
            mask = reach.audience(a, xy)
            each = [reach.hears(a, None if math.isnan(x) else (x, y)) for x, y in xy]
            assert mask.tolist() == each


def test_shelves_need_the_map():
    with pytest.raises(ValueError):
        Reach(Radio(5.0, 0))


def test_line_of_sight_counts_the_blocked_cells_crossed():
    grid = GridMap.from_rows([
        ".....",
        "..@..",
        ".....",
    ])
    sight = Sight(grid)
    assert sight((0, 1), (4, 1)) == 1      # straight through the shelf
    assert sight((0, 0), (4, 0)) == 0      # past it
    assert sight((1, 0), (3, 2)) == 1      # diagonally through its centre
    assert sight((1, 0), (2, 0)) == 0
    assert sight((2, 0), (3, 1)) == 0      # corner to corner past it: it only touches
    assert sight((4, 1), (0, 1)) == sight((0, 1), (4, 1))  # the same both ways
    assert sight((2, 1), (2, 1)) == 1      # (a cell crosses itself)


def test_line_of_sight_is_symmetric_on_a_random_map():
    grid = GridMap(np.random.default_rng(5).random((20, 20)) < 0.3)
    sight = Sight(grid)
    rng = np.random.default_rng(6)
    for _ in range(300):
        a, b = tuple(rng.integers(0, 20, 2)), tuple(rng.integers(0, 20, 2))
        n = sight(a, b)
        assert n == Sight(grid)(b, a)
        assert 0 <= n <= max(abs(a[0] - b[0]), abs(a[1] - b[1])) * 2 + 1


def test_a_publication_says_where_its_sender_stood():
    zenoh = pytest.importorskip("gcbha.transport.zenoh")
    assert zenoh.origin(b"7@3.0,4.5") == ("7", (3.0, 4.5))
    assert zenoh.origin(b"planner") == ("planner", None)
    assert zenoh.origin(None) == (None, None)
    assert zenoh.origin(b"7@x,1") == ("7", None)
    assert zenoh.origin(b"7@nan,1") == ("7", None)


def test_components_and_diameter_of_a_fleet_in_reach():
    reach = Reach(Radio(2.0))
    line = np.array([[0, 0], [2, 0], [4, 0], [6, 0]], dtype=float)
    assert reach.components(line) == [[0, 1, 2, 3]] and reach.diameter(line) == 3
    split = np.array([[0, 0], [2, 0], [9, 0], [20, 20], [np.nan, np.nan]], dtype=float)
    # (an endpoint that stands nowhere hears everyone: it joins every group into one)
    assert reach.components(split) == [[0, 1, 2, 3, 4]] and reach.diameter(split) == 2
    assert reach.components(split[:4]) == [[0, 1], [2], [3]]
    assert reach.diameter(split[:4]) is None
