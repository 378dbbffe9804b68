"""The swarm's options, in one place: what every fleet runs with (`SwarmOptions`), how a
Zenoh fleet is spread over processes (`ZenohOptions`), and the rules derived from them (the
estimator, dead-after on the wall clock)."""
from __future__ import annotations

import secrets
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from gcbha import flags
from gcbha.agents.allocators import AllocConfig
from gcbha.agents.options import (Algorithm, EstimatorName, GroupBid, Relay, Settle, coerce,
                                  values)
from gcbha.agents.swarm_config import SwarmConfig
from gcbha.planner.distance import Estimator, make_estimator
from gcbha.scenarios.model import Instance
from gcbha.transport.freshness import Freshness

from .schema import Role, option

LAUNCHER, PROCESS = frozenset({Role.LAUNCHER}), frozenset({Role.PROCESS})

DEAD_AFTER_S = 10.0  # see wall_dead_after
CLOSE_TIMEOUT_S = 10.0  # the most a robot process waits for its Zenoh session to close
# the most a process's wall clock may differ from the epoch of the `start` it accepts: a
# `start` recorded in an earlier run and replayed is older than that
START_SKEW_S = 30.0


@dataclass
class SwarmOptions:
    """What every robot and process of one swarm runs with; the fields with a flag are the
    schema of the swarm's flags (`swarm/schema.py`): `gcbha swarm` and the processes it
    starts take them alike."""

    swarm: str = option("gcbha", "--swarm", "swarm name (key prefix gcbha/<swarm>)",
                        type=flags.name, roles=PROCESS)
    algorithm: Algorithm = option(Algorithm.GCBHA, "--algorithm",
                                  "auction the robots run", choices=values(Algorithm),
                                  process_help="the robots' auction (the same in every "
                                  "process)")
    request_group: float | None = option(None, "--group", "request_group of Alg. 3 (default: "
                                         "the instance's)", type=flags.REQUEST, metavar="R")
    group_bid: GroupBid | None = option(  # None: SwarmConfig.bid_rule
        None, "--group-bid", "score a group as its virtual task (paper), its members' route, "
        "or its members carried together (default: carry on multi-trip routes)",
        choices=values(GroupBid), roles=PROCESS)
    estimator: EstimatorName | None = option(  # None: the algorithm's own (`estimator_name`)
        None, "--estimator", "distance estimator (default: the algorithm's own)",
        choices=values(EstimatorName))
    seed: int = option(0, "--seed", "seed of the instance, the fault draws and the robots",
                       type=flags.SEED, flag_default=1,
                       process_help="the swarm's seed (the same in every process)")
    quiet: float = option(1.5, "--quiet-period", "time units a robot's view must stay "
                          "unchanged before it commits", type=flags.TIME, metavar="T",
                          roles=PROCESS)
    rebroadcast: float = option(1.0, "--rebroadcast", "time units between heartbeats (a "
                                "robot's state re-sent)", type=flags.TIME, metavar="T",
                                roles=PROCESS)
    dead_after: float = option(5.0, "--dead-after", "time units of silence before a robot is "
                               "declared dead", type=flags.TIME, metavar="T")
    # loop seconds per time unit (1 on the virtual clock; the flag's default on the wall's)
    time_unit: float = option(1.0, "--time-unit", "wall seconds per time unit (with "
                              "--realtime, and over Zenoh)", type=flags.TIME_UNIT,
                              metavar="S", flag_default=0.05, process_help="wall seconds per time "
                              "unit (the same in every process)")
    announce_every: float = 2.0
    time_limit: float | None = option(  # default: the last deadline + 10
        None, "--time-limit", "stop after this many time units (default: the last deadline "
        "+ 10)", type=flags.TIME, metavar="T", roles=LAUNCHER)
    swarm_key: str | None = option(  # None: a fresh random one per run (`with_credentials`)
        None, "--swarm-key", "sign messages with this key (or GCBHA_SWARM_KEY)", passed=False,
        process_help="sign messages (or GCBHA_SWARM_KEY)")
    relay: Relay = option(Relay.AUTO, "--relay", "re-send news adopted from another robot at "
                          "once: on, off, or auto (once states are seen missing)",
                          choices=values(Relay), process_help="re-send news adopted from "
                          "another robot at once (auto: once states are seen missing)")
    # the run's id (None: a fresh one; a hand-started process learns it from the launcher's
    # `start`)
    run: str | None = option(None, "--run", "the run's id (what the launcher passes; by "
                             "hand, leave it out: the process takes the run of the "
                             "launcher's start)", metavar="ID", roles=PROCESS)
    # announce each order only from its release time (swarm/arrivals.py)
    online: bool = option(False, "--online", "announce each order only at its release time "
                          "(t_start): robots bid on it while they work; the summary gives "
                          "throughput, on-time share and the latency from release to pickup",
                          process_help="orders arrive over time: commit a bundle once the "
                          "swarm agrees on it, not on every order (the launcher's --online)")

    def __post_init__(self) -> None:
        """Strings given for the choices become their enums (ValueError naming the field)."""
        self.algorithm = coerce(Algorithm, self.algorithm, "algorithm")
        self.relay = coerce(Relay, self.relay, "relay")
        if self.group_bid is not None:
            self.group_bid = coerce(GroupBid, self.group_bid, "group_bid")
        if self.estimator is not None:
            self.estimator = coerce(EstimatorName, self.estimator, "estimator")

    def swarm_config(self, instance: Instance, hops: bool = False) -> SwarmConfig:
        """What every robot is told (`hops`: the radio reaches only some of them)."""
        return SwarmConfig(self.algorithm, self.request_group or instance.params.request_group,
                           self.group_bid, instance.params.lam, instance.params.capacity,
                           self.quiet, self.rebroadcast, self.dead_after, relay=self.relay,
                           settle=Settle.BUNDLE if self.online else Settle.VIEW,
                           online=self.online, hops=hops)

    def freshness(self, clock: Callable[[], float | None]) -> Freshness:
        """A receiver's replay and skew check: a message stamped more than twice dead-after
        away from the receiver's clock is news of nothing (and a replay)."""
        return Freshness(clock, max_skew=2 * self.dead_after)

    def estimator_name(self, instance: Instance) -> str:
        """The allocators' rule (the algorithm's own unless told; Eq. 8 needs a layout); an
        explicit choice is kept or refused, never swapped."""
        if self.estimator == EstimatorName.EQ8 and instance.layout is None:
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


class Fleet(StrEnum):
    """Where the swarm runs: one process on the memory bus, or OS processes over Zenoh."""

    MEMORY = "memory"
    ZENOH = "zenoh"


class ZenohMode(StrEnum):
    """How robot processes reach each other: a peer mesh (it survives a router restart),
    clients through the router (cheaper with many processes), or `auto` (`procs.zenoh_mode`)."""

    AUTO = "auto"
    PEER = "peer"
    CLIENT = "client"


@dataclass
class ZenohOptions:
    """How the swarm is spread over processes (the `--transport zenoh` flags)."""

    router: str | None = None  # an existing router's endpoint; None: embed one
    agents_per_process: int | None = None  # None: auto (`auto_agents_per_process`)
    mode: ZenohMode = ZenohMode.AUTO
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

    def __post_init__(self) -> None:
        self.mode = coerce(ZenohMode, self.mode, "zenoh mode")
