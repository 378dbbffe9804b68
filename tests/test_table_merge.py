"""The array consensus table against the per-item rule, and array insertion against the
scalar scorer: the same decisions on many random cases."""
from __future__ import annotations

import math
import random

import numpy as np
import pytest

from gcbha.agents import insertion, kernels
from gcbha.agents.consensus import Action, action
from gcbha.agents.core import AuctionCore, ConsensusState
from gcbha.agents.score import Scorer, Stop
from gcbha.agents.table import NONE
from gcbha.agents.tasks import group
from gcbha.planner.distance import Euclid, Memo, make_estimator
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.model import Agent, Task

CODE = {Action.LEAVE: kernels.LEAVE, Action.UPDATE: kernels.UPDATE, Action.RESET: kernels.RESET}


def test_the_compiled_rule_decides_every_row_as_the_per_item_rule():
    """20,000 random rows: winners none, the receiver, the sender or others; bids drawn
    from a few values (ties); gaps newer, older, equal or NaN."""
    rng = np.random.default_rng(0)
    i, k, n = 1, 2, 20_000
    agents = np.array([NONE, i, k, 3, 4, 5])
    zk, zi = rng.choice(agents, n), rng.choice(agents, n)
    yk, yi = rng.choice([0.5, 1.0, 2.0], n), rng.choice([0.5, 1.0, 2.0], n)
    yk[zk == NONE] = 0.0
    yi[zi == NONE] = 0.0
    gaps = np.array([-1.0, 0.0, 1.0, math.nan])
    gap_zk, gap_zi = rng.choice(gaps, n), rng.choice(gaps, n)
    gap_zi[zi == zk] = gap_zk[zi == zk]  # one member, one gap
    for r in range(n):
        table = {int(zk[r]): gap_zk[r], int(zi[r]): gap_zi[r]}
        want = action(i, k, None if zk[r] == NONE else int(zk[r]), float(yk[r]),
                      None if zi[r] == NONE else int(zi[r]), float(yi[r]),
                      lambda m: float(table.get(m, math.nan)))
        got = kernels.action(i, k, int(zk[r]), float(yk[r]), int(zi[r]), float(yi[r]),
                             float(gap_zk[r]), float(gap_zi[r]))
        assert got == CODE[want], (zk[r], yk[r], zi[r], yi[r], gap_zk[r], gap_zi[r])


def _reference_merge(c: AuctionCore, msg: ConsensusState, now: float):
    """Table I item by item over the receiver's items (the rule `receive` implements), then
    the stamps, then the release of what was lost: the plain reading of the paper."""
    bids = dict(c.bids)
    sent = msg.winners
    pos, s = c.pos, c.s

    def gap(m):
        n = pos.get(m)
        return math.nan if n is None else float(msg.stamps[n]) - float(s[n])

    for j in sorted(c.items):
        if j in c.final:
            continue
        zk, yk = sent.get(j, (None, 0.0))
        zi, yi = bids.get(j, (None, 0.0))
        act = action(c.id, msg.sender, zk, yk, zi, yi, gap)
        if act is Action.UPDATE:
            if zk is None:
                bids.pop(j, None)
            else:
                bids[j] = (zk, yk)
        elif act is Action.RESET:
            bids.pop(j, None)
    stamps = np.maximum(s, msg.stamps)
    stamps[pos[c.id]] = s[pos[c.id]]
    stamps[pos[msg.sender]] = now
    bundle = list(c.bundle)
    lost = next((n for n, j in enumerate(bundle) if bids.get(j, (None,))[0] != c.id), None)
    if lost is not None:
        for j in bundle[lost + 1:]:
            if bids.get(j, (None,))[0] == c.id:
                bids.pop(j)
        bundle = bundle[:lost]
    return bids, stamps, bundle


def _random_pair(rng: random.Random, fleet: list[int], items: list[Task], d: Memo):
    me, sender = rng.sample(fleet, 2)
    agent = Agent(me, (0, 0))
    c = AuctionCore(agent, Scorer(agent, d), Stop((0, 0), 0.0), fleet=fleet, trips="multi")
    c.add_items(items)
    names = [None, me, sender] + [m for m in fleet if m not in (me, sender)] + [99]  # 99: gone

    def view():
        out = {}
        for t in items:
            w = rng.choice(names)
            if w is not None:
                out[t.id] = (w, rng.choice([0.5, 1.0, 2.0]))
        return out

    def stamps():
        return np.array([rng.choice([-math.inf, 1.0, 2.0, 3.0]) for _ in fleet])

    for j, (w, y) in view().items():
        c.table.set(j, w, y)
    own = [j for j, (w, _) in c.bids.items() if w == me]
    rng.shuffle(own)
    c.bundle = own[:rng.randint(0, len(own))]
    c.path = list(c.bundle)
    for t in items:
        if rng.random() < 0.1:
            c.final[t.id] = rng.choice(fleet)
    c.s = stamps()
    theirs = view()
    if rng.random() < 0.3:  # it knows items this robot does not, or not all of this one's
        theirs = {j + (1000 if rng.random() < 0.3 else 0): v for j, v in theirs.items()}
    return c, ConsensusState.of(sender, theirs, stamps())


def test_merge_decides_as_the_per_item_rule():
    """10,000 random pairs of tables: ties, own bids, winners gone from the fleet, finals,
    stale and never-heard stamps, items one side does not know."""
    rng = random.Random(0)
    fleet = [0, 1, 2, 3, 5]
    items = [Task(j, (0, 0), (1, 1), 0.0, 100.0, 1.0, value=1.0) for j in range(12)]
    d = Memo(Euclid())
    for case in range(10_000):
        c, msg = _random_pair(rng, fleet, items, d)
        want_bids, want_stamps, want_bundle = _reference_merge(c, msg, 4.0)
        c.receive(msg, 4.0)
        assert c.bids == want_bids, case
        assert np.array_equal(c.s, want_stamps), case
        assert c.bundle == want_bundle, case


def _over(msg: ConsensusState, ids: np.ndarray) -> ConsensusState:
    """The same state naming every one of `ids` (the rows it does not name: no winner)."""
    import dataclasses

    at = {j: n for n, j in enumerate(msg.ids.tolist())}
    pick = [at.get(j) for j in ids.tolist()]
    winner = np.array([NONE if n is None else msg.winner[n] for n in pick], dtype=np.int64)
    bid = np.array([0.0 if n is None else msg.bid[n] for n in pick])
    return dataclasses.replace(msg, ids=ids, winner=winner, bid=bid)


def test_states_merged_together_decide_as_merged_one_by_one():
    """2,000 random batches of 1-6 states (most naming the receiver's items, some with news
    of finals or other items): `receive_all` leaves the table, stamps and bundle as
    `receive` of each in turn, and reports the same change for each."""
    import copy
    import dataclasses

    rng = random.Random(3)
    fleet = [0, 1, 2, 3, 5]
    items = [Task(j, (0, 0), (1, 1), 0.0, 100.0, 1.0, value=1.0) for j in range(12)]
    d = Memo(Euclid())
    batched = 0
    for case in range(2_000):
        c, first = _random_pair(rng, fleet, items, d)
        msgs = [first]
        for _ in range(rng.randint(0, 5)):
            msgs.append(_random_pair(rng, fleet, items, d)[1])
        ids = c.table.ids
        msgs = [dataclasses.replace(
            m, sender=m.sender if m.sender != c.id else next(f for f in fleet if f != c.id),
            final=m.final if rng.random() < 0.2 else {}) for m in msgs]
        msgs = [m if rng.random() < 0.2 else _over(m, ids) for m in msgs]
        one = copy.deepcopy(c)
        want = [one.receive(m, 4.0) for m in msgs]
        batched += sum(c._plain(m) for m in msgs) > 1
        got = c.receive_all(msgs, 4.0)
        assert got == want, case
        assert c.bids == one.bids and c.final == one.final, case
        assert np.array_equal(c.s, one.s), case
        assert c.bundle == one.bundle and c.path == one.path, case
    assert batched > 500  # (the kernel's path, not only the one-by-one fallback)


def test_a_state_decoded_from_its_bytes_merges_as_the_one_sent():
    from gcbha.agents.protocol import BODIES, state_body, state_from_body
    from gcbha.transport.messages import Decoder, Sender

    sender, decoder = Sender("sw", 3, protocol=BODIES), Decoder("sw", protocol=BODIES)
    rng = random.Random(7)
    fleet = [0, 1, 2, 3, 5]
    items = [Task(j, (0, 0), (1, 1), 0.0, 100.0, 1.0, value=1.0) for j in range(12)]
    d = Memo(Euclid())
    for _ in range(200):
        c, msg = _random_pair(rng, fleet, items, d)
        sent = sender.encode("state", state_body(msg, [], [], "bidding"), 0.0)
        body = decoder.decode(sent).body  # (what a receiver's handler gets: the typed body)
        back = state_from_body(msg.sender, body)
        assert back.winners == msg.winners and back.same_bids(msg)


@pytest.mark.parametrize("group_bid", ["carry", "virtual", "route"])
def test_array_insertion_finds_the_scalar_scorers_best(group_bid):
    """Every candidate at every point of random paths: the gain and the position of
    `Scorer.best_insertion`. Times are whole or half units here (integer starts, speeds 1
    and 2, Eq. 8's whole distances), so both sides compute the same times exactly."""
    inst = generate_instance(np.random.default_rng(0), 30, 120)
    d = make_estimator("eq8", inst.grid, inst.layout)
    rng = random.Random(group_bid)
    pool = list(group(inst.tasks, 50, d, None).groups) if group_bid != "virtual" \
        else list(inst.tasks)
    compared = 0
    for _ in range(25):
        agent = rng.choice(inst.agents)
        sc = Scorer(agent, d, 0.1, group_bid)
        rng.shuffle(pool)
        start = Stop(agent.pos, float(rng.randint(0, 30)))
        path: list[Task] = []
        for t in pool[:40]:
            if len(path) >= rng.randint(0, 8):
                break
            found = sc.best_insertion(path, start, t)
            if found is not None:
                path.insert(found[1], t)
        table = d.table(agent.size)
        route = insertion.route(sc, [insertion.item_shape(sc, t) for t in path], start, table)
        assert route is not None
        cands = pool[40:120]
        arrays = insertion.Candidates.of([t.id for t in cands],
                                         [insertion.item_shape(sc, t) for t in cands], table)
        gain, pos = insertion.best_insertions(sc, route, arrays, table)
        for n, t in enumerate(cands):
            want = sc.best_insertion(path, start, t)
            if want is None:
                assert gain[n] == -math.inf, t.id
            else:
                assert gain[n] == pytest.approx(want[0], rel=1e-9, abs=1e-9), t.id
                assert pos[n] == want[1], t.id
            compared += 1
    assert compared >= 1000
