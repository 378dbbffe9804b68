"""Whole in-process swarms over a radio that reaches only so far: a fleet whose graph is
connected but several hops across, and a fleet that starts in pieces (lossy links on top
are measured, not tested: docs/notes/2026-12-25-radio-over-hops.md). What each must show is `check_run`'s: the live robots agree (within each group in
reach at the end), every piece is accounted for, none is delivered twice, no moves overlap."""
from __future__ import annotations

import numpy as np

from gcbha.swarm.scenario import Scenario
from gcbha.transport.radio import Radio, Reach

from swarms import run_swarm, small_instance


def start_graph(inst, radio: str) -> Reach:
    return Reach(Radio.parse(radio)), np.array([a.pos for a in inst.agents], dtype=float)


def test_a_fleet_several_hops_across_agrees_and_serves():
    inst = small_instance(3, agents=12, tasks=20)
    reach, xy = start_graph(inst, "range:25")
    assert reach.diameter(xy) >= 3  # connected, and no robot hears every other
    run = run_swarm(inst, seed=3, scenario=Scenario(link={"radio": "range:25"}))
    run.check(some_delivered=True)
    assert run.report["radio"] == "range:25" and run.report["stats"]["out_of_range"] > 0


def test_a_fleet_that_starts_in_pieces_delivers_nothing_twice_and_agrees():
    inst = small_instance(1, agents=12, tasks=20)
    reach, xy = start_graph(inst, "range:15")
    assert len(reach.components(xy)) >= 3
    run = run_swarm(inst, seed=1, scenario=Scenario(link={"radio": "range:15"}))
    run.check(some_delivered=True)
