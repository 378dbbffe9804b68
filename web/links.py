"""What the links dropped, per robot: the messages to each robot that the links' faults
dropped (lost, cut by a partition, out of range), read from what the fleet already counts,
the memory bus's counters at each robot's endpoint or each robot process's latest summary.
Read on the run's loop once per watch period: a few counters per robot."""
from __future__ import annotations

from typing import Any

KINDS = ("lost", "partitioned", "out_of_range")  # the faults' drops, as transports count them

Drops = tuple[int, ...]  # one count per kind of `KINDS`


def robot_drops(fleet: Any) -> dict[int, Drops]:
    """Robot -> its drops (an in-process fleet's endpoints, or the robots of a Zenoh fleet
    that sent a summary; a fleet that counts neither gives none)."""
    extra = fleet.extra()
    out: dict[int, Drops] = {}
    slots = extra.get("slots")
    if slots is not None:  # (the memory bus counts each drop at its receiver's endpoint)
        for rid, slot in slots.items():
            s = slot.endpoint.stats
            out[rid] = (s.lost, s.partitioned, s.out_of_range)
        return out
    collector = extra.get("collector")
    if collector is not None:  # (a robot process's summary carries its transport's counters)
        for rid in {r for r, _ in collector.summaries}:
            latest = collector.latest(rid)
            if latest is None:
                continue
            counters = dict(latest[1].counters)
            out[rid] = tuple(int(counters.get(k, 0)) for k in KINDS)
    return out
