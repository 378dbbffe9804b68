"""How late a process's event loop wakes (swarm/lag.py), and how a run says that the machine
did not keep up."""
from __future__ import annotations

import asyncio
import time

from gcbha.swarm.lag import LoopLag, combined, sample
from gcbha.swarm.outcome import one_line, rows


def test_wake_ups_later_than_the_bound_are_counted_and_combined_over_processes():
    a, b = LoopLag(late_s=0.025), LoopLag(late_s=0.025)
    for lag in (0.001, 0.03, 0.002):
        a.record(lag)
    b.record(0.2)
    out = combined([a.as_list(), b.as_list(), []])
    assert (out["samples"], out["late"], out["worst_s"]) == (4, 2, 0.2)
    assert out["late_share"] == 0.5 and not out["kept_up"]
    assert combined([[], LoopLag(0.025).as_list()]) is None  # (no samples: nothing to say)


def test_a_loop_blocked_for_longer_than_the_bound_is_seen_late():
    lag = LoopLag(late_s=0.05)

    async def main():
        sampler = asyncio.create_task(sample(lag, period=0.01))
        await asyncio.sleep(0.05)
        time.sleep(0.15)  # (a robot process busy with something else)
        await asyncio.sleep(0.05)
        sampler.cancel()

    asyncio.run(main())
    assert lag.late >= 1 and lag.worst_s >= 0.1 and lag.samples >= 3


def test_an_overloaded_run_says_so_in_its_outcome():
    from gcbha.swarm.outcome import summarize

    report = {
        "algorithm": "gcbha", "scenario": "clean", "duplicates": [], "final_views": [],
        "execution": {"delivered": [], "missed": [], "open": [], "predicted_length": 0,
                      "actual_length": 0},
        "stats": {"consensus_at": None, "conflicts": 0, "total_score": 0.0, "dropped": {},
                  "end_time": 10.0, "wall_s": 1.0,
                  "loop_lag": combined([[0.025, 100, 5, 0.3]])}}
    s = summarize(report)
    assert "machine overloaded (5.0% of loop wake-ups late)" in one_line(s)
    assert ("robot loops late by over half a tick / worst", "5.0% / 0.30 s") in rows(s)
    report["stats"]["loop_lag"] = None
    assert "overloaded" not in one_line(summarize(report))
