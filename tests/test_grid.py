"""The grid map: footprints, neighbours, distances, ASCII and MovingAI io."""
from __future__ import annotations

from collections import deque

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcbha.scenarios.grid import GridMap, MapFormatError

ROWS = ["....",
        ".@..",
        "....",
        "...@"]


@pytest.fixture
def grid() -> GridMap:
    return GridMap.from_rows(ROWS)


def test_fits_size_one_is_free_cells(grid):
    assert np.array_equal(grid.fits(1), ~grid.blocked)
    assert grid.width == 4 and grid.height == 4


def test_fits_size_two(grid):
    fits = grid.fits(2)
    # anchors whose 2×2 footprint avoids (1, 1) and (3, 3) and stays on the map
    expected = {(2, 0), (2, 1), (0, 2), (1, 2)}
    assert {(int(x), int(y)) for y, x in np.argwhere(fits)} == expected
    assert grid.footprint_free((2, 0), 2) and not grid.footprint_free((0, 0), 2)
    assert not grid.footprint_free((3, 0), 2)  # would hang off the right edge
    assert not grid.fits(5).any()


def test_neighbours(grid):
    assert sorted(grid.neighbours((0, 0))) == [(0, 1), (1, 0)]
    assert sorted(grid.neighbours((2, 1))) == [(2, 0), (2, 2), (3, 1)]
    assert sorted(grid.neighbours((2, 1), size=2)) == [(2, 0)]
    assert sorted(grid.neighbours((1, 2), size=2)) == [(0, 2)]


def test_in_bounds_and_is_free(grid):
    assert grid.is_free((0, 0)) and not grid.is_free((1, 1))
    assert not grid.is_free((-1, 0)) and not grid.is_free((4, 0))


def test_distances_from(grid):
    d = grid.distances_from([(0, 0)])
    assert d[0, 3] == 3 and d[3, 2] == 5 and np.isinf(d[1, 1])
    d2 = grid.distances_from([(2, 0)], size=2)
    assert d2[1, 2] == 1 and np.isinf(d2[2, 0])  # (0, 2) is cut off for a 2×2 agent
    assert np.isinf(grid.distances_from([(1, 1)])).all()  # a blocked source is ignored


def bfs(grid: GridMap, sources: list, size: int) -> dict:
    """Moves from the nearest source to every anchor reached, cell by cell (`neighbours`)."""
    dist = {c: 0 for c in sources if grid.footprint_free(c, size)}
    queue = deque(dist)
    while queue:
        c = queue.popleft()
        for n in grid.neighbours(c, size):
            if n not in dist:
                dist[n] = dist[c] + 1
                queue.append(n)
    return dist


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12), st.integers(1, 12), st.floats(0.0, 0.6), st.integers(1, 3),
       st.integers(0, 2**32 - 1))
def test_distances_and_components_agree_with_a_plain_search(w, h, density, size, seed):
    rng = np.random.default_rng(seed)
    grid = GridMap(rng.random((h, w)) < density)
    cells = [(x, y) for y in range(h) for x in range(w)]
    sources = [cells[i] for i in rng.choice(len(cells), int(rng.integers(1, 4)))]
    expected = bfs(grid, sources, size)
    d = grid.distances_from(sources, size)
    assert {(x, y): int(d[y, x]) for x, y in cells if np.isfinite(d[y, x])} == expected
    labels = grid.components(size)
    for x, y in cells:  # one label per connected set of anchors, -1 where it does not fit
        if not grid.footprint_free((x, y), size):
            assert labels[y, x] == -1
            continue
        mates = bfs(grid, [(x, y)], size)
        assert {c for c in cells if labels[c[1], c[0]] == labels[y, x]} == set(mates)


def test_rows_and_ascii(grid):
    assert grid.to_rows() == ROWS
    assert GridMap.from_rows(grid.to_rows()) == grid
    assert grid.ascii({(0, 0): "A"}).splitlines()[0] == "A..."


@pytest.mark.parametrize("rows, match", [([], "no rows"), (["..", "."], "row 1 has 1"),
                                         ([".x"], "unknown cell 'x'")])
def test_from_rows_errors(rows, match):
    with pytest.raises(MapFormatError, match=match):
        GridMap.from_rows(rows)


def test_movingai_round_trip_benchmark_maps(movingai_dir, tmp_path):
    maps = sorted((movingai_dir / "maps").glob("*.map")) + sorted(
        (movingai_dir / "micro").glob("*.map"))
    assert maps
    for path in maps:
        grid = GridMap.read_movingai(path)
        header = dict(line.split() for line in path.read_text().splitlines()[:3])
        assert (grid.height, grid.width) == (int(header["height"]), int(header["width"]))
        out = tmp_path / path.name
        grid.write_movingai(out)
        assert GridMap.read_movingai(out) == grid


def test_movingai_blocked_letters(tmp_path):
    path = tmp_path / "m.map"
    path.write_text("type octile\nheight 2\nwidth 4\nmap\n.T@O\nWGS.\n")
    grid = GridMap.read_movingai(path)
    assert grid.blocked.tolist() == [[False, True, True, True], [True, False, False, False]]


BAD_MAPS = [
    ("type octile\nheight 2\nwidth 2\n", "no 'map' line"),
    ("type octile\nheight 2\nwidth 2\n..\n..\n", "line 4: expected"),
    ("type octile\nheight x\nwidth 2\nmap\n..\n..\n", "integer 'height'"),
    ("type octile\nwidth 2\nmap\n..\n..\n", "integer 'height'"),
    ("type octile\nheight 3\nwidth 2\nmap\n..\n..\n", "2 map rows, header says 3"),
    ("type octile\nheight 2\nwidth 3\nmap\n..\n..\n", "header says 3"),
    ("type octile\nheight 2\nwidth 2\nmap\n..\n.?\n", "unknown cell"),
    ("type octile\nheight 2\nwidth 2\nmap\n..\n...\n", "row 1 has 3"),
    ("type octile extra\nheight 2\nwidth 2\nmap\n..\n..\n", "line 1"),
]


@pytest.mark.parametrize("text, match", BAD_MAPS)
def test_bad_map_files(tmp_path, text, match):
    path = tmp_path / "bad.map"
    path.write_text(text)
    with pytest.raises(MapFormatError) as err:
        GridMap.read_movingai(path)
    assert str(err.value).startswith(f"{path}: ") and match in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_map_file(tmp_path):
    with pytest.raises(MapFormatError, match="cannot read"):
        GridMap.read_movingai(tmp_path / "none.map")
