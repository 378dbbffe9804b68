"""GCBHA, CBGA (as the paper runs it) and CBBA: one consensus auction, three settings.

- gcbha: decompose (Alg. 2), group (Alg. 3), auction the groups with Eq. 8, unpack and sort
  (Alg. 5).
- cbga: the same auction on the decomposed tasks, no grouping, Euclidean estimates.
- cbba: plain CBBA on the decomposed tasks with the default (shelf-aware) estimate, the
  reference that isolates what grouping does.

A trip is one allocation round: each agent takes tasks up to its capacity (Eq. 2), delivers
them, and is free again; what is left is auctioned again among the agents from where and when
their last trip ended, until nothing more can be assigned.
"""
from __future__ import annotations

import time

import numpy as np

from gcbha.planner.distance import make_estimator
from gcbha.scenarios.model import Instance

from ..allocation import Allocation, finish_route
from ..core import AuctionCore
from ..runner import make_topology, run_rounds
from ..score import Scorer, Stop
from ..tasks import RoutePoint, decompose, group, unpack_and_sort
from . import AllocConfig
from .reasons import unassigned_reasons


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    t0 = time.perf_counter()
    est_name = config.estimator_name(instance)
    d = make_estimator(est_name, instance.grid, instance.layout)
    rng = np.random.default_rng(config.seed)
    params = instance.params
    real = decompose(instance.tasks, instance.agents) if params.capacity else list(instance.tasks)
    grouped = config.algorithm == "gcbha"
    request_group = config.request_group or params.request_group

    stops = {a.id: Stop(a.pos, 0.0) for a in instance.agents}
    fleet = [a.id for a in instance.agents]
    routes: dict[int, list[RoutePoint]] = {a.id: [] for a in instance.agents}
    remaining = list(real)
    rounds = messages = trips = groups_auctioned = 0
    converged = True
    while remaining and (config.max_trips is None or trips < config.max_trips):
        items = group(remaining, request_group, d, instance.grid).groups if grouped else remaining
        groups_auctioned += len(items)
        cores = []
        for a in instance.agents:
            core = AuctionCore(a, Scorer(a, d, params.lam, config.group_bid), stops[a.id],
                               capacity=params.capacity, fleet=fleet)
            core.add_items(items)
            cores.append(core)
        topo = make_topology(config.topology, {a.id: stops[a.id].pos for a in instance.agents},
                             rng)
        stats = run_rounds(cores, topo, config.max_rounds)
        rounds += stats.rounds
        messages += stats.messages
        converged &= stats.converged
        trips += 1
        won: set[int] = set()
        for core in cores:
            tasks = [t for j in core.path for t in core.items[j].real_tasks()]
            if not tasks:
                continue
            stop = stops[core.id]
            points, dropped = unpack_and_sort(tasks, core.agent, stop.pos, stop.time, d,
                                              params.lam, params.capacity)
            if not points:
                continue
            routes[core.id].extend(points)
            stops[core.id] = Stop(points[-1].pos, points[-1].eta)
            won.update(p.task.id for p in points)
        if not won:
            break
        remaining = [t for t in remaining if t.id not in won]

    agents = [finish_route(a, routes[a.id], instance, d) for a in instance.agents]
    return Allocation(
        algorithm=config.algorithm,
        estimator=est_name,
        agents=agents,
        unassigned=unassigned_reasons(instance, remaining, agents, params.capacity),
        stats={"runtime_s": time.perf_counter() - t0, "rounds": rounds, "messages": messages,
               "trips": trips, "converged": converged, "items_auctioned": groups_auctioned,
               "request_group": request_group if grouped else None,
               "group_bid": config.group_bid if grouped else None,
               "topology": config.topology},
    )

