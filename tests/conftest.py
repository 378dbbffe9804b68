"""Shared fixtures: small, seeded worlds that any test may use (keep them generic)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.model import GENERAL, SPECIAL, Agent, Instance, Params, Task
from gcbha.scenarios.warehouse import Layout, warehouse

MOVINGAI = Path(__file__).parent / "data" / "movingai"  # a copy of the shared MovingAI data (README.md there)

# A 16×9 warehouse: two shelf rows (y = 2 and 6, one cell thick) of two shelf columns
# (x = 3..6 and 9..12), 2-cell cross-aisles, 3-cell aisles, endpoints at x = 1 and 14.
TINY_LAYOUT = Layout(x0=3, y0=2, l=4, w=6, h=4, thickness=1, columns=2, rows=2, width=16, height=9)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def tiny_layout() -> Layout:
    return TINY_LAYOUT


@pytest.fixture
def tiny_hand_instance() -> Instance:
    """A hand-made instance on the tiny warehouse: one small and one large agent, two tasks."""
    grid, layout = warehouse(TINY_LAYOUT)
    agents = [Agent(id=0, pos=(0, 0)),
              Agent(id=1, pos=(0, 4), capacity=200.0, cargo=(GENERAL, SPECIAL), speed=2, size=2)]
    tasks = [Task(id=0, pickup=(3, 1), delivery=(1, 3), t_start=0.0, t_end=50.0, request=20.0,
                  value=200.0),
             Task(id=1, pickup=(4, 3), delivery=(14, 3), t_start=5.0, t_end=60.0, request=30.0,
                  cargo=SPECIAL, value=300.0)]
    return Instance(grid=grid, agents=agents, tasks=tasks, params=Params(), layout=layout)


@pytest.fixture
def tiny_instance() -> Instance:
    """A seeded random instance on the tiny warehouse (4 agents, 8 tasks)."""
    return generate_instance(np.random.default_rng(7), 4, 8, layout=TINY_LAYOUT)


@pytest.fixture
def movingai_dir() -> Path:
    return MOVINGAI


def pytest_collection_modifyitems(config, items) -> None:
    """With several workers (pytest-xdist, `-n`), the tests that start real processes
    (marked `zenoh`) run one after another on one worker: side by side they would share the
    cores their processes' startup and liveliness timeouts are measured against."""
    for item in items:
        if item.get_closest_marker("zenoh") is not None:
            item.add_marker(pytest.mark.xdist_group("processes"))
