"""GCBHA, CBGA (as the paper runs it) and CBBA: one consensus auction, three settings.

- gcbha: decompose (Alg. 2), group (Alg. 3), auction the groups with Eq. 8, route them.
- cbga: the same auction on the decomposed tasks, no grouping, Euclidean estimates.
- cbba: plain CBBA on the decomposed tasks with the default (shelf-aware) estimate, the
  reference that isolates what grouping does.

Two ways to build routes (`AllocConfig.trips`):

- `multi` (default): an agent's path runs over several trips, one per item, each within the
  capacity (Eq. 2 per trip; a group's members are carried together). A bid may place an item
  anywhere in the path, so an agent wins an order it picks up after its first delivery. The
  route is the path as scored. What is left after the grouped auction is auctioned again as
  single tasks, inserted among the tasks already won; what still is, an agent may take by
  handing one of its items to another agent (`relocate.py`).
- `one` (the paper): a bundle is one trip within the capacity, unpacked and sorted (Alg. 5);
  what is left is auctioned again among the agents from where and when their last trip ended,
  until nothing more can be assigned.
"""
from __future__ import annotations

import time

import numpy as np

from gcbha.planner.distance import make_estimator
from gcbha.scenarios.model import Agent, Instance, Task

from ..allocation import Allocation, finish_route, retime
from ..core import AuctionCore
from ..options import Algorithm, GroupBid, Trips
from ..reach import Reach
from ..runner import make_topology, run_rounds
from ..score import Scorer, Stop, TypeMemo
from ..tasks import RoutePoint, decompose, group, unpack_and_sort
from . import AllocConfig
from .reasons import LATER_TRIPS, NOT_WON, unassigned_reasons
from .relocate import relocate

SERVE_BONUS = 10.0  # × the largest order value: any on-time insertion gains, the cheapest wins


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    t0 = time.perf_counter()
    est_name = config.estimator_name(instance)
    d = make_estimator(est_name, instance.grid, instance.layout)
    params = instance.params
    real = decompose(instance.tasks, instance.agents) if params.capacity else list(instance.tasks)
    auction = _Auction(instance, config, d, np.random.default_rng(config.seed), Reach(instance.grid))
    if config.trips == Trips.ONE:
        routes, remaining = auction.one_trip(real)
    else:
        routes, remaining = auction.multi_trip(real)
    agents = [finish_route(a, routes[a.id], instance, d) for a in instance.agents]
    grouped = config.algorithm == Algorithm.GCBHA
    return Allocation(
        algorithm=config.algorithm,
        estimator=est_name,
        agents=agents,
        unassigned=unassigned_reasons(instance, remaining, agents, params.capacity,
                                      reach=auction.reach, why=auction.why(),
                                      not_won=NOT_WON if config.trips == Trips.MULTI
                                      else LATER_TRIPS),
        stats={"runtime_s": time.perf_counter() - t0, "rounds": auction.rounds,
               "messages": auction.messages, "trips": auction.trips,
               "auctions": auction.auctions, "converged": auction.converged,
               "max_rounds_hit": auction.max_rounds_hit,
               "items_auctioned": auction.items_auctioned, "relocated": auction.relocated,
               "request_group": auction.request_group if grouped else None,
               "group_bid": auction.group_bid if grouped else None,
               "trips_mode": config.trips, "topology": config.topology},
    )


class _Auction:
    """The auctions of one allocation and their running totals."""

    def __init__(self, instance: Instance, config: AllocConfig, d, rng: np.random.Generator,
                 reach: Reach) -> None:
        self.instance, self.config, self.d, self.rng, self.reach = instance, config, d, rng, reach
        self.grouped = config.algorithm == Algorithm.GCBHA
        self.request_group = config.request_group or instance.params.request_group
        self.group_bid = config.group_bid_for()
        self.rounds = self.messages = self.trips = self.auctions = self.items_auctioned = 0
        self.max_rounds_hit = 0
        self.relocated = 0  # leftovers served by relocation
        self.converged = True
        self.cores: list[AuctionCore] = []
        self.scorers: dict[int, Scorer] = {}
        self.typed: dict[tuple, TypeMemo] = {}  # Scorer.type_key -> what its scorers share
        self.paths: dict[int, list[Task]] = {}  # the final multi-trip paths

    def run(self, items: list[Task], stops: dict[int, Stop],
            seeded: dict[int, list[Task]] | None = None, bonus: float = 0.0) -> list[AuctionCore]:
        inst, config = self.instance, self.config
        fleet = [a.id for a in inst.agents]
        cores = []
        for a in inst.agents:
            scorer = self.scorers.get(a.id)
            if scorer is None:  # (one per agent for every auction: it keeps what it computed)
                scorer = self.scorers[a.id] = self.scorer(a)
            core = AuctionCore(a, scorer, stops[a.id],
                               capacity=inst.params.capacity, fleet=fleet, trips=config.trips,
                               reach=self.reach,
                               max_items=config.max_trips if config.trips == Trips.MULTI else None,
                               bonus=bonus)
            if seeded:
                core.seed(seeded[a.id])
            core.add_items(items)
            cores.append(core)
        if seeded:  # (every table gets the same columns: states merge without realignment)
            held = [t.id for path in seeded.values() for t in path]
            for core in cores:
                core.table.add(held)
        topo = make_topology(config.topology, {a.id: stops[a.id].pos for a in inst.agents},
                             self.rng)
        stats = run_rounds(cores, topo, config.max_rounds)
        self.rounds += stats.rounds
        self.messages += stats.messages
        self.converged &= stats.converged
        self.max_rounds_hit += not stats.converged
        self.auctions += 1
        self.items_auctioned += len(items)
        self.cores = cores
        return cores

    def scorer(self, agent: Agent) -> Scorer:
        """A scorer for `agent` that shares what it computes with the agents of its type."""
        scorer = Scorer(agent, self.d, self.instance.params.lam, self.group_bid)
        scorer.typed = self.typed.setdefault(scorer.type_key, scorer.typed)
        return scorer

    def items(self, tasks: list[Task], first: bool) -> list[Task]:
        if self.grouped and first:
            return group(tasks, self.request_group, self.d, self.instance.grid).groups
        return tasks

    def one_trip(self, real: list[Task]) -> tuple[dict[int, list[RoutePoint]], list[Task]]:
        inst, params, config = self.instance, self.instance.params, self.config
        stops = {a.id: Stop(a.pos, 0.0) for a in inst.agents}
        routes: dict[int, list[RoutePoint]] = {a.id: [] for a in inst.agents}
        remaining = list(real)
        while remaining and (config.max_trips is None or self.trips < config.max_trips):
            items = group(remaining, self.request_group, self.d, inst.grid).groups \
                if self.grouped else remaining
            cores = self.run(items, stops)
            self.trips += 1
            won: set[int] = set()
            for core in cores:
                tasks = [t for j in core.path for t in core.items[j].real_tasks()]
                if not tasks:
                    continue
                stop = stops[core.id]
                points, _ = unpack_and_sort(tasks, core.agent, stop.pos, stop.time, self.d,
                                            params.lam, params.capacity)
                if not points:
                    continue
                routes[core.id].extend(points)
                stops[core.id] = Stop(points[-1].pos, points[-1].eta)
                won.update(p.task.id for p in points)
            if not won:
                break
            remaining = [t for t in remaining if t.id not in won]
        return routes, remaining

    def multi_trip(self, real: list[Task]) -> tuple[dict[int, list[RoutePoint]], list[Task]]:
        inst = self.instance
        stops = {a.id: Stop(a.pos, 0.0) for a in inst.agents}
        paths: dict[int, list[Task]] = {a.id: [] for a in inst.agents}
        remaining, first, bonus = list(real), True, 0.0
        while remaining:
            cores = self.run(self.items(remaining, first), stops, paths, bonus)
            won = {t.id for core in cores for j in core.bundle
                   for t in core.items[j].real_tasks()}
            for core in cores:
                paths[core.id] = core.path_tasks()
            remaining = [t for t in remaining if t.id not in won]
            if not won and not (first and self.grouped):
                if bonus or not self.config.serve_all:
                    break
                # what no agent gains by is served where it costs the least score
                bonus = SERVE_BONUS * max(t.value for t in real)
            first = False
        scorers = {a.id: self.scorer(a) for a in inst.agents}
        if remaining and self.config.serve_all:
            before = len(remaining)
            cores = {c.id: c for c in self.cores}  # (their rule: cargo, footprint, capacity)
            remaining = relocate(remaining, paths, stops, scorers, list(inst.agents),
                                 lambda a, t: cores[a.id].eligible(t), self.config.max_trips)
            self.relocated = before - len(remaining)
        self.paths = paths
        routes: dict[int, list[RoutePoint]] = {}
        for a in inst.agents:
            scorer = scorers[a.id]
            points = [p for item in paths[a.id] for p in scorer.points(item)]
            route = retime(a, points, self.d, inst.params.capacity)
            if route is None:
                raise RuntimeError(f"agent {a.id}: its won path does not re-time as scored")
            routes[a.id] = route
            self.trips += len(paths[a.id])
        return routes, remaining

    def why(self):
        """For the reasons (multi-trip routes): would a leftover task still fit somewhere in
        the agent's final route on time? (None with one-trip bundles: every trip is full.)"""
        if self.config.trips == Trips.ONE:
            return None
        cores = {c.id: c for c in self.cores}
        single = self.group_bid if self.group_bid != GroupBid.VIRTUAL else GroupBid.ROUTE

        def fits(agent, task: Task) -> bool:
            core = cores.get(agent.id)
            if core is None:
                return False
            scorer = Scorer(agent, self.d, self.instance.params.lam, single)
            return scorer.best_insertion(self.paths[agent.id], core.start, task) is not None

        return fits
