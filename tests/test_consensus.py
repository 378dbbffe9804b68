"""Table I row by row, and the auction's agreement over many communication graphs."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import itertools
import math

from gcbha.agents.consensus import Action, action, actors, beats, gap_of
from gcbha.agents.core import AuctionCore, Change, ConsensusState
from gcbha.agents.runner import agreed, make_topology, run_rounds
from gcbha.agents.score import Scorer, Stop
from gcbha.agents.tasks import decompose
from gcbha.planner.distance import make_estimator
from gcbha.scenarios.generate import generate_instance

I, K, M, N = 1, 2, 3, 4
U, R, L = Action.UPDATE, Action.RESET, Action.LEAVE
OLD, NEW = {M: 1.0, N: 1.0}, {M: 5.0, N: 5.0}


def act(zk, yk, zi, yi, sk=None, si=None):
    return action(I, K, zk, yk, zi, yi, gap_of(sk or {}, si or {}))


# (sender z, sender y, receiver z, receiver y, sender stamps, receiver stamps, expected)
ROWS = {
    "k-i higher": (K, 5.0, I, 3.0, {}, {}, U),
    "k-i lower": (K, 3.0, I, 5.0, {}, {}, L),
    "k-i tie to lower id": (K, 4.0, I, 4.0, {}, {}, L),  # i=1 < k=2 keeps it
    "k-k": (K, 1.0, K, 9.0, {}, {}, U),
    "k-m newer about m": (K, 1.0, M, 9.0, NEW, OLD, U),
    "k-m higher bid": (K, 9.0, M, 1.0, OLD, NEW, U),
    "k-m neither": (K, 1.0, M, 9.0, OLD, NEW, L),
    "k-none": (K, 1.0, None, 0.0, {}, {}, U),
    "i-i": (I, 3.0, I, 3.0, {}, {}, L),
    "i-k": (I, 3.0, K, 4.0, {}, {}, R),
    "i-m newer": (I, 3.0, M, 4.0, NEW, OLD, R),
    "i-m older": (I, 3.0, M, 4.0, OLD, NEW, L),
    "i-none": (I, 3.0, None, 0.0, {}, {}, L),
    "m-i newer and higher": (M, 9.0, I, 1.0, NEW, OLD, U),
    "m-i newer but lower": (M, 1.0, I, 9.0, NEW, OLD, L),
    "m-k newer": (M, 1.0, K, 9.0, NEW, OLD, U),
    "m-k older": (M, 1.0, K, 9.0, OLD, NEW, R),
    "m-m newer": (M, 1.0, M, 9.0, NEW, OLD, U),
    "m-m older": (M, 1.0, M, 9.0, OLD, NEW, L),
    "m-n both newer": (M, 1.0, N, 9.0, NEW, OLD, U),
    "m-n m newer, higher": (M, 9.0, N, 1.0, {M: 5.0, N: 1.0}, {M: 1.0, N: 5.0}, U),
    "m-n n newer, m older": (M, 1.0, N, 9.0, {M: 1.0, N: 5.0}, {M: 5.0, N: 1.0}, R),
    "m-n m newer, lower, n older": (M, 1.0, N, 9.0, {M: 5.0, N: 1.0}, {M: 1.0, N: 5.0}, L),
    "m-none newer": (M, 1.0, None, 0.0, NEW, OLD, U),
    "m-none older": (M, 1.0, None, 0.0, OLD, NEW, L),
    "none-i": (None, 0.0, I, 3.0, {}, {}, L),
    "none-k": (None, 0.0, K, 3.0, {}, {}, U),
    "none-m newer": (None, 0.0, M, 3.0, NEW, OLD, U),
    "none-m older": (None, 0.0, M, 3.0, OLD, NEW, L),
    "none-none": (None, 0.0, None, 0.0, {}, {}, L),
}


@pytest.mark.parametrize("row", ROWS, ids=list(ROWS))
def test_table_row(row):
    zk, yk, zi, yi, sk, si, expected = ROWS[row]
    assert act(zk, yk, zi, yi, sk, si) is expected


def test_rows_naming_no_actor_always_leave():
    """Every combination of winners (none, i, k, two others), bids and gaps: a row whose
    winners are none of `actors` is LEAVE, so skipping it unread changes nothing."""
    others, gaps = (M, N), (-1.0, 0.0, 1.0, math.nan)
    for zk, zi in itertools.product((None, I, K, M, N), repeat=2):
        for yk, yi in itertools.product((1.0, 2.0), repeat=2):
            for gm, gn in itertools.product(gaps, repeat=2):
                gap = {M: gm, N: gn}.get
                newer = [m for m in others if gap(m) > 0]
                named = actors(I, K, newer)
                got = action(I, K, zk, yk, zi, yi, lambda m: gap(m, math.nan))
                if zk not in named and zi not in named:
                    assert got is Action.LEAVE, (zk, yk, zi, yi, gm, gn, got)


def test_no_winner_is_not_a_zero_bid():
    assert beats(0.0, 5, 0.0, None)
    assert not beats(0.0, None, 0.0, 5)
    assert beats(1.0, 7, 1.0, 8) and not beats(1.0, 8, 1.0, 7)


def _cores(instance, estimator="eq8"):
    d = make_estimator(estimator, instance.grid, instance.layout)
    items = decompose(instance.tasks, instance.agents)
    cores = []
    for a in instance.agents:
        c = AuctionCore(a, Scorer(a, d, instance.params.lam), Stop(a.pos, 0.0),
                        fleet=[b.id for b in instance.agents])
        c.add_items(items)
        cores.append(c)
    return cores


def _check_consistent(cores):
    assert agreed(cores)
    winners = cores[0].z
    held: dict[int, int] = {}
    for c in cores:
        for j in c.path:
            assert j not in held, f"task {j} held by {held[j]} and {c.id}"
            held[j] = c.id
            assert winners[j] == c.id
        assert c.load() <= c.agent.capacity + 1e-9
        assert all(c.agent.carries(c.items[j].cargo) for j in c.path)
        assert c.scorer.path_score(c.path_tasks(), c.start) is not None  # every window met
    assert set(held) == set(winners)


def test_release_outbid_task_and_everything_after():
    inst = generate_instance(np.random.default_rng(3), 3, 12, capacity=False)
    c = _cores(inst)[0]
    c.capacity = False
    c.build_bundle(1.0)
    assert len(c.bundle) >= 2
    first, later = c.bundle[0], c.bundle[1:]
    other = max(a.id for a in inst.agents)
    msg = ConsensusState.of(other, {first: (other, c.y[first] + 1.0)},
                            np.where(np.array(c.fleet) == other, 2.0, -np.inf))
    assert c.receive(msg, 2.0) == Change.ADOPTED | Change.OWN  # the release is news
    assert c.bundle == [] and c.path == []
    assert all(j not in c.z for j in later)  # later tasks reset, not kept as own
    assert c.z[first] == other


def test_adopting_a_view_is_only_the_senders_news():
    inst = generate_instance(np.random.default_rng(3), 3, 12, capacity=False)
    a, b, _ = _cores(inst)
    a.build_bundle(1.0)
    assert b.receive(a.outbox(), 1.0) == Change.ADOPTED  # b held nothing: only a's bids
    assert b.z == a.z
    assert b.receive(a.outbox(), 1.0) == Change.NONE


class _Flood:
    """A core whose view is a set of facts (our runner's logic in isolation): agent 0 has
    one to tell, receivers adopt what they did not know, or report an own change."""

    def __init__(self, ident: int, own_change: bool = False) -> None:
        self.id, self.z, self.own_change = ident, frozenset(), own_change

    def build_bundle(self, now: float) -> bool:
        if self.id == 0 and not self.z:
            self.z = frozenset({"news"})
            return True
        return False

    def outbox(self) -> frozenset:
        return self.z

    def receive(self, msg: frozenset, now: float) -> Change | bool:
        if msg <= self.z:
            return Change.NONE
        self.z = self.z | msg
        return True if self.own_change else Change.ADOPTED

    def receive_all(self, msgs: list[frozenset], now: float) -> list[Change | bool]:
        return [self.receive(m, now) for m in msgs]


@pytest.mark.parametrize("spec, messages", [
    ("full", 12),  # round 1: everyone's first state; the news reached everyone directly
    ("line", 10),  # 6 in round 1, then each adopter passes it one hop further (2 + 2)
])
def test_receivers_relay_only_beyond_the_senders_reach(spec, messages):
    cores = [_Flood(i) for i in range(4)]
    topo = make_topology(spec, {i: (i, 0) for i in range(4)}, np.random.default_rng(0))
    stats = run_rounds(cores, topo, 20)
    assert stats.converged and all(c.z == {"news"} for c in cores)
    assert stats.messages == messages


def test_a_change_of_its_own_is_always_sent():
    """A core that reports a plain True (the Hunt core does) is taken as an own change."""
    cores = [_Flood(i, own_change=True) for i in range(4)]
    stats = run_rounds(cores, make_topology("full", {i: (i, 0) for i in range(4)},
                                            np.random.default_rng(0)), 20)
    assert stats.converged and stats.messages == 12 + 3 * 3  # the three adopters speak once


TOPOLOGIES = ["full", "ring", "line", "geometric:45", "dynamic:0.2"]


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), n_agents=st.integers(2, 7), n_tasks=st.integers(1, 18),
       topology=st.sampled_from(TOPOLOGIES))
def test_agreement_on_graphs(seed, n_agents, n_tasks, topology):
    inst = generate_instance(np.random.default_rng(seed), n_agents, n_tasks)
    cores = _cores(inst)
    rng = np.random.default_rng(seed)
    if topology.startswith("geometric"):
        # a geometric graph must be connected for global agreement: widen until it is
        r = 45.0
        while True:
            topo = make_topology(f"geometric:{r}", {a.id: a.pos for a in inst.agents}, rng)
            g = topo(0)
            seen, todo = {inst.agents[0].id}, [inst.agents[0].id]
            while todo:
                for nb in g[todo.pop()]:
                    if nb not in seen:
                        seen.add(nb)
                        todo.append(nb)
            if len(seen) == n_agents:
                break
            r *= 1.5
    else:
        topo = make_topology(topology, {a.id: a.pos for a in inst.agents}, rng)
    stats = run_rounds(cores, topo, 3000)
    assert stats.converged
    _check_consistent(cores)


def test_same_seed_same_result():
    inst = generate_instance(np.random.default_rng(11), 6, 20)
    runs = []
    for _ in range(2):
        cores = _cores(inst)
        run_rounds(cores, make_topology("dynamic:0.3", {a.id: a.pos for a in inst.agents},
                                        np.random.default_rng(5)), 3000)
        runs.append([c.path for c in cores])
    assert runs[0] == runs[1]
