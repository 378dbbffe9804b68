"""Every allocator behind one interface: `allocate(instance, config) -> Allocation`."""
from __future__ import annotations

import importlib
from dataclasses import dataclass

from gcbha.scenarios.model import Instance

from ..allocation import Allocation
from ..options import GroupBid, Trips, bid_rule, coerce

# name -> module in this package holding `allocate(instance, config)`
ALGORITHMS = {
    "gcbha": "auction",
    "cbga": "auction",
    "cbba": "auction",
    "ncar": "ncar",
    "central": "central",
    "ta-priority": "ta_priority",
    "optimal": "optimal",
    "cbga-hunt": "cbga_groups",
}

# The estimator each algorithm uses unless told otherwise (the paper's comparison setting).
DEFAULT_ESTIMATOR = {"gcbha": "eq8", "cbga": "euclid", "cbba": "eq8", "ncar": "euclid",
                     "central": "exact", "ta-priority": "manhattan", "optimal": "eq8",
                     "cbga-hunt": "euclid"}


@dataclass(frozen=True)
class AllocConfig:
    algorithm: str = "gcbha"
    estimator: str | None = None  # None: the algorithm's default
    request_group: float | None = None  # None: the instance's params.request_group
    group_bid: GroupBid | None = None  # None: `options.bid_rule`
    topology: str = "full"
    seed: int = 0
    max_rounds: int = 2000
    max_trips: int | None = None  # None: until nothing more can be assigned; with multi-trip
    # routes, the trips of each agent's route
    trips: Trips = Trips.MULTI
    serve_all: bool = True  # multi-trip: a last auction serves leftovers even at a loss of score

    def __post_init__(self) -> None:
        """Strings given for the choices become their enums (ValueError naming the field)."""
        object.__setattr__(self, "trips", coerce(Trips, self.trips, "trips"))
        if self.group_bid is not None:
            object.__setattr__(self, "group_bid", coerce(GroupBid, self.group_bid, "group_bid"))

    def group_bid_for(self) -> GroupBid:
        return bid_rule(self.group_bid, self.trips)

    def estimator_name(self, instance: Instance) -> str:
        name = self.estimator or DEFAULT_ESTIMATOR[self.algorithm]
        if name == "eq8" and instance.layout is None:
            return "exact"  # no shelf layout to apply Eq. 8 to: the exact grid distance
        return name


def allocate(instance: Instance, config: AllocConfig) -> Allocation:
    if config.algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm: unknown {config.algorithm!r}; choose one of "
                         f"{', '.join(ALGORITHMS)}")
    module = importlib.import_module(f"{__name__}.{ALGORITHMS[config.algorithm]}")
    return module.allocate(instance, config)
