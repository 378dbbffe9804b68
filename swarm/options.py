"""The swarm's options, in one place: what every fleet runs with (`SwarmOptions`), how a
Zenoh fleet is spread over processes (`ZenohOptions`), and the rules derived from them (the
estimator, dead-after on the wall clock)."""
from __future__ import annotations

import secrets
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from gcbha.agents.allocators import AllocConfig
from gcbha.agents.swarm_config import SwarmConfig
from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.model import Instance
from gcbha.transport.freshness import Freshness

DEAD_AFTER_S = 10.0  # see wall_dead_after
CLOSE_TIMEOUT_S = 10.0  # the most a robot process waits for its Zenoh session to close
# the most a process's wall clock may differ from the epoch of the `start` it accepts: a
# `start` recorded in an earlier run and replayed is older than that
START_SKEW_S = 30.0


@dataclass
class SwarmOptions:
    swarm: str = "gcbha"
    algorithm: str = "gcbha"
    request_group: float | None = None
    group_bid: str | None = None  # None: SwarmConfig.bid_rule
    estimator: str | None = None  # None: the algorithm's own (`estimator_name`)
    seed: int = 0
    quiet: float = 1.5
    rebroadcast: float = 1.0
    dead_after: float = 5.0
    time_unit: float = 1.0  # loop seconds per time unit (1 on the virtual clock)
    announce_every: float = 2.0
    time_limit: float | None = None  # default: the last deadline + 10
    swarm_key: str | None = None  # None: a fresh random one per run (`with_credentials`)
    relay: str = "auto"  # see SwarmConfig.relay
    run: str | None = None  # the run's id (None: a fresh one; a hand-started process
    # learns it from the launcher's `start`)
    online: bool = False  # announce each order only from its release time (swarm/arrivals.py)

    def swarm_config(self, instance: Instance) -> SwarmConfig:
        return SwarmConfig(self.algorithm, self.request_group or instance.params.request_group,
                           self.group_bid, instance.params.lam, instance.params.capacity,
                           self.quiet, self.rebroadcast, self.dead_after, relay=self.relay,
                           settle="bundle" if self.online else "view", online=self.online)

    def freshness(self, clock: Callable[[], float | None]) -> Freshness:
        """A receiver's replay and skew check: a message stamped more than twice dead-after
        away from the receiver's clock is news of nothing (and a replay)."""
        return Freshness(clock, max_skew=2 * self.dead_after)

    def estimator_name(self, instance: Instance) -> str:
        """The allocators' rule (the algorithm's own unless told; Eq. 8 needs a layout); an
        explicit choice is kept or refused, never swapped."""
        if self.estimator == "eq8" and instance.layout is None:
            raise ValueError("estimator: eq8 needs a warehouse layout; this instance has none")
        return AllocConfig(self.algorithm, self.estimator).estimator_name(instance)

    def distance(self, instance: Instance) -> Estimator:
        return make_estimator(self.estimator_name(instance), instance.grid, instance.layout)

    def limit(self, instance: Instance) -> float:
        """When the run stops at the latest (time units)."""
        return self.time_limit or max((t.t_end for t in instance.tasks), default=0.0) + 10.0


def with_credentials(options: SwarmOptions, rng: np.random.Generator | None = None
                     ) -> SwarmOptions:
    """`options` with a key and a run id: the ones given, else fresh ones, drawn from `rng`
    (one process: a seeded run stays reproducible, and its bus is nobody else's) or from the
    OS (a Zenoh run: the key must be secret)."""
    def fresh(nbytes: int) -> str:
        if rng is None:
            return secrets.token_hex(nbytes)
        return bytes(rng.integers(0, 256, nbytes, dtype=np.uint8)).hex()

    return replace(options, swarm_key=options.swarm_key or fresh(32),
                   run=options.run or fresh(8))


def wall_dead_after(options: SwarmOptions, liveliness: bool, floor_s: float) -> SwarmOptions:
    """`options` with `dead_after` raised to at least `floor_s` wall seconds when liveliness
    tokens watch the members. A killed or hung process loses its token (at once, or after
    the Zenoh lease), so silence only has to catch what tokens cannot see (a live process
    whose messages do not arrive); on a busy machine a process can stall for longer than a
    few time units while it builds its bundle, and declaring it dead then only churns the
    auction. Without tokens, silence is the only detector and `dead_after` is kept."""
    if not liveliness or options.dead_after * options.time_unit >= floor_s:
        return options
    return replace(options, dead_after=floor_s / options.time_unit)


@dataclass
class ZenohOptions:
    """How the swarm is spread over processes (the `--transport zenoh` flags)."""

    router: str | None = None  # an existing router's endpoint; None: embed one
    agents_per_process: int | None = None  # None: auto (`auto_agents_per_process`)
    mode: str = "auto"  # robots' Zenoh mode: peer (mesh, survives a router restart), client,
    # or auto (`zenoh_mode`)
    lease_s: float = 1.0
    external: tuple[int, ...] = ()  # robots started by hand (`gcbha agent`), not spawned
    external_planner: bool = False
    startup_timeout: float = 120.0  # wall seconds for every process to declare itself
    summary_every: float = 2.0  # time units
    liveliness: bool = True
    dead_after_s: float = DEAD_AFTER_S  # with liveliness: silence this long (wall) at least
    run_dir: str | None = None
    python: str = sys.executable
    # robot processes are forked by a server that imported what a robot needs once
    # (swarm/forkserver.py) rather than each started from scratch
    fork_server: bool = True
    # wall seconds for processes to exit after `stop`, before SIGTERM: more than a robot's own
    # bound on closing its session, so that a slow but orderly close is not cut short (a
    # robot killed that way in the middle of its close exited with -15)
    stop_timeout: float = CLOSE_TIMEOUT_S + 5.0
