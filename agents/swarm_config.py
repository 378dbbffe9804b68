"""What every robot of a swarm is told alike: the auction's parameters and the protocol's
periods and modes."""
from __future__ import annotations

from dataclasses import dataclass

from .options import Algorithm, GroupBid, Relay, Settle, Trips, bid_rule, coerce, values


@dataclass(frozen=True)
class SwarmConfig:
    algorithm: Algorithm = Algorithm.GCBHA
    request_group: float = 50.0
    group_bid: GroupBid | None = None  # None: `bid_rule`
    lam: float = 0.1
    capacity: bool = True
    quiet: float = 1.5  # own y, z unchanged this long before committing
    rebroadcast: float = 1.0  # state re-sent this often (the heartbeat)
    dead_after: float = 5.0  # silent this long: declared dead
    send_gap: float = 0.1  # at most one step and one state sent per this long
    # adopted news (relaying) is sent at most this often: relayed at every step, a lossy
    # fleet's states would echo each other's at the send gap and the CPU go to merging them
    relay_gap: float = 0.5
    # send a view that changed only by adopting a sender's at once ("on"), or only with the
    # next heartbeat ("off": the broadcast reached everyone the sender reaches), or "auto":
    # relay once this robot has seen more than LOSS_TO_RELAY of its peers' states go
    # missing (relays repair heavy loss sooner; on a clean bus they are only more messages)
    relay: Relay = Relay.AUTO
    # "multi": a robot's route runs over several trips, and it keeps bidding while it drives
    # (from where and when its committed route is expected to end), so it wins orders it
    # picks up after its first delivery; "one": the paper's one-trip bundle, bid on again
    # only once the trip is over
    trips: Trips = Trips.MULTI
    # when a robot may commit its bundle: "view", once every live member shows the same
    # winners as its own view, unchanged for `quiet`; "bundle", once every live member names
    # it the winner of each item of its bundle, unchanged for `quiet`. Orders that keep
    # arriving (online) keep views moving: on a lossy link whole views are seldom equal
    # for `quiet`, and with "view" robots would commit next to nothing
    settle: Settle = Settle.VIEW
    # orders arrive at their release times (`t_start`): Alg. 3 groups only the orders released
    # together, the batches every robot hears alike however many announcements it missed
    # (grouping whatever one announcement brought would give a robot that missed a release
    # other items than its peers, which nobody could settle)
    online: bool = False
    # multi-trip: every gain is raised by SERVE_BONUS × the largest order value, so that an
    # order a robot can serve on time is won even where it costs the route some score (the
    # allocator's last auction does the same for its leftovers; a swarm has no "last")
    serve_all: bool = True
    # the radio reaches only some robots (`--radio range:R`): news travels over hops, so a
    # robot relays what it adopts (relay "auto" turns on), and it commits on the word of the
    # members it does not hear directly by Table I's stamps (agents/settling.py)
    hops: bool = False

    def __post_init__(self) -> None:
        """Strings given for the choices become their enums (ValueError naming the field)."""
        for name, kind in (("algorithm", Algorithm), ("relay", Relay), ("trips", Trips),
                           ("settle", Settle)):
            object.__setattr__(self, name, coerce(kind, getattr(self, name), name))
        if self.group_bid is not None:
            object.__setattr__(self, "group_bid", coerce(GroupBid, self.group_bid, "group_bid"))

    @property
    def bid_rule(self) -> GroupBid:
        """How a group is scored (`options.bid_rule`)."""
        return bid_rule(self.group_bid, self.trips)


RELAY_MODES = values(Relay)
SETTLE_MODES = values(Settle)
LOSS_TO_RELAY = 0.02  # the share of peers' states seen missing that turns relaying on
