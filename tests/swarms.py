"""Small swarms for the tests: the one way a test runs an in-process swarm (`run_swarm`), and
the one check of what a run's report must show (`check_run`), whose every demand is a
parameter, so a test says how strict it is."""
from __future__ import annotations

import asyncio
import concurrent.futures
from collections.abc import Awaitable, Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcbha.agents.pieces import GROUP_ID_BASE, HANDED_ID_BASE, handed_piece
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.model import Instance
from gcbha.scenarios.warehouse import Layout
from gcbha.swarm.memory_fleet import MemoryFleet
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.outcome import live_robots_agree as agree
from gcbha.swarm.report import RunFacts, build_report
from gcbha.swarm.run import real_tasks, run
from gcbha.swarm.scenario import Scenario, load_scenario
from gcbha.transport.clock import run_realtime, run_virtual


def small_instance(seed: int = 1, agents: int = 6, tasks: int = 10,
                   layout: Layout | None = None) -> Instance:
    """A generated instance (Table III's defaults), seeded by `seed`."""
    return generate_instance(np.random.default_rng(seed), agents, tasks, layout=layout)


@dataclass
class SwarmRun:
    """One finished in-process run: its instance, fleet, the facts `run` gathered, the
    fleet's extra (slots, bus, planner) and the report built from them."""

    inst: Instance
    scenario: Scenario
    fleet: MemoryFleet
    facts: RunFacts
    extra: dict
    report: dict

    @property
    def slots(self) -> list:
        return list(self.extra["slots"].values())

    def actors(self) -> list:
        """Every actor of the run, earlier incarnations included."""
        return [a for s in self.slots for a in (*s.history, s.actor)]

    def items(self) -> dict[int, list[int]]:
        """Item id -> the pieces it stands for, as the live robots know the items."""
        out: dict[int, list[int]] = {}
        for s in self.slots:
            if s.alive:
                for j, item in s.actor.member.core.items.items():
                    out.setdefault(j, [t.id for t in item.real_tasks()])
        return out

    def diagnosis(self) -> str:
        """What each robot believed and did: for the message of a failed check."""
        return "; ".join(
            f"{s.agent.id}: final {s.actor.member.core.final} dead {s.actor.member.liveness.dead} "
            f"status {s.actor.member.status} "
            f"committed {[(p.task.id, p.kind, p.eta) for p in s.actor.executed.committed]}"
            for s in self.slots)

    def check(self, **demands: Any) -> None:
        """`check_run` of this run, with the items as the robots know them."""
        check_run(self.report, self.inst, items=self.items(), detail=self.diagnosis,
                  **demands)


def as_scenario(scenario: str | Scenario | None, inst: Instance, seed: int) -> Scenario:
    """A built-in scenario's name, a file, or a `Scenario`; None: no faults."""
    if scenario is None:
        return Scenario()
    if isinstance(scenario, Scenario):
        return scenario
    return load_scenario(scenario, [a.id for a in inst.agents], np.random.default_rng(seed))


def run_swarm(inst: Instance, *, seed: int = 1, scenario: str | Scenario | None = None,
              realtime: bool = False,
              prepare: Callable[[MemoryFleet], None] | None = None,
              beside: Callable[[MemoryFleet], Awaitable[Any]] | None = None,
              notify: Callable[[str], None] | None = None, **options: Any) -> SwarmRun:
    """Run `inst` as an in-process swarm to its end: on the virtual clock, or the wall clock
    with `realtime`. `options` go to `SwarmOptions` (with `seed`); `prepare(fleet)` runs
    before the run starts, `beside(fleet)` on the same loop while it runs (cancelled at its
    end); `notify` hears of deaths as they happen."""
    sc = as_scenario(scenario, inst, seed)
    fleet = MemoryFleet(inst, SwarmOptions(seed=seed, **options), sc)
    if prepare is not None:
        prepare(fleet)

    async def main():
        side = asyncio.ensure_future(beside(fleet)) if beside is not None else None
        try:
            return await run(inst, fleet.options, sc, fleet, notify=notify)
        finally:
            if side is not None:
                side.cancel()
                await asyncio.gather(side, return_exceptions=True)

    facts, extra = (run_realtime if realtime else run_virtual)(main())
    return SwarmRun(inst, sc, fleet, facts, extra, build_report(inst, facts, "gcbha", sc.name))


def run_swarm_in_thread(inst: Instance, **kw: Any) -> SwarmRun:
    """`run_swarm` off the calling thread's loop (from a test that runs one of its own)."""
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        return pool.submit(lambda: run_swarm(inst, **kw)).result()


def pieces_of(item: int) -> list[int]:
    """The pieces an item id names on its own: itself, a handed-back item's piece, or a
    group's smallest member (a group's other members need the items: `SwarmRun.items`)."""
    if item >= HANDED_ID_BASE:
        return [handed_piece(item)]
    if item >= GROUP_ID_BASE:
        return [item - GROUP_ID_BASE]
    return [item]


def dead_robots(report: dict) -> set[int]:
    """Robots killed and not brought back."""
    faults = report["faults"]
    return ({f["robot"] for f in faults if f["event"] == "crash"}
            - {f["robot"] for f in faults if f["event"] == "restart"})


def held_twice(report: dict) -> dict[int, list[int]]:
    """Pieces in more than one robot's executed route: piece -> the robots."""
    held: dict[int, list[int]] = {}
    for agent in report["allocation"]["agents"]:
        for t in agent["tasks"]:
            held.setdefault(t["id"], []).append(agent["id"])
    return {j: h for j, h in held.items() if len(h) > 1}


def check_run(report: dict, inst: Instance, *,
              live_robots_agree: bool = True,
              every_piece_accounted: bool = True,
              max_conflicts: int | None = 0,
              none_delivered_twice: bool = True,
              none_held_twice: bool = False,
              dead_hold_only_what_they_delivered: bool = True,
              some_delivered: bool = False,
              items: Mapping[int, Iterable[int]] | None = None,
              detail: str | Callable[[], str] = "") -> None:
    """Assert what a run's report must show; each parameter is one demand, on or off:

    - `live_robots_agree`: some robot is alive at the end, and every live robot's final
      view names the same winners as every other in reach of it then (over hops;
      `swarm.outcome.live_robots_agree`);
    - `every_piece_accounted`: every piece is delivered, missed or open, and each miss or
      open piece gives its reason;
    - `max_conflicts`: executed moves overlap at most this often (None: not checked);
    - `none_delivered_twice`: no piece is delivered twice;
    - `none_held_twice`: no piece is in two robots' executed routes;
    - `dead_hold_only_what_they_delivered`: no robot killed for good is among the live, and
      no live view names it the winner of an item whose pieces it did not deliver (`items`:
      item -> its pieces; without it, what an id names on its own, `pieces_of`);
    - `some_delivered`: at least one piece was delivered.

    `detail` (or a function giving it) is added to the message of a failed agreement."""
    views = report["final_views"]
    ex = report["execution"]
    if live_robots_agree:
        assert views, "no live robot"
        if not agree(report):
            more = detail() if callable(detail) else detail
            raise AssertionError(f"live robots disagree: "
                                 f"{[(v['agent'], v['winners']) for v in views]} "
                                 f"(faults {report['faults']}) {more}")
    if every_piece_accounted:
        accounted = sorted(e["piece"] for e in ex["delivered"] + ex["missed"] + ex["open"])
        assert accounted == sorted(t.id for t in real_tasks(inst)), "a piece was lost"
        assert all(e.get("reason") for e in ex["missed"] + ex["open"])
    if none_delivered_twice:
        assert not report["duplicates"], f"delivered twice: {report['duplicates']}"
    if none_held_twice:
        assert not held_twice(report), f"held by two robots: {held_twice(report)}"
    if dead_hold_only_what_they_delivered:
        dead = dead_robots(report)
        assert not dead & {v["agent"] for v in views}, "a dead robot is among the live"
        by = {(e["piece"], e["agent"]) for e in ex["delivered"]}
        for v in views:
            for item, winner in v["winners"].items():
                if winner in dead:
                    pieces = (items or {}).get(int(item)) or pieces_of(int(item))
                    assert all((p, winner) in by for p in pieces), \
                        f"dead robot {winner} holds {item} in robot {v['agent']}'s view"
    if some_delivered:
        assert ex["delivered"], "nothing was delivered"
    if max_conflicts is not None:  # (last: the other demands say more of what went wrong)
        assert report["stats"]["conflicts"] <= max_conflicts, \
            f"{report['stats']['conflicts']} conflicts"
