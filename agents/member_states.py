"""Peers' states as one robot takes them in, sans-IO: the part of `SwarmMember` that merges
them (ARCHITECTURE.md, "Sans-IO cores, thin shells"). A state message is counted, taken for
a heartbeat when it repeats what was merged from its sender, or queued; the queue is merged
when the view is next read (`_flush`), each state as of its arrival: runs that bring only
bids by one `AuctionCore.receive_all`, the others one by one (`_on_state`: incarnations,
deliveries, split groups, pieces handed back, then Table I)."""
from __future__ import annotations

import math

import numpy as np

from gcbha.transport.messages import Message

from .core import Change, ConsensusState
from .liveness import Hearing, Peer
from .member_effects import Received
from .protocol import STAMP, State, message_state
from .table import NONE


class StateIntake:
    """`SwarmMember`'s intake of peers' states (mixed into it: the member's liveness, core,
    items, deliveries and change flags are what it reads and changes)."""

    def on_state_message(self, msg: Message, now: float) -> Received:
        """A peer's state message (fresh: the shell checked it): counted, and merged unless
        it repeats what was merged from that peer, as a heartbeat does. Merged lazily: the
        states that arrive until the view is next read (any other input, a step, a question
        of the shell) are merged together then, each as of when it arrived (`_flush`)."""
        b: State = msg.body
        if len(b.stamps) != STAMP.itemsize * len(self.roster) \
                or msg.src not in self.core.pos:
            return Received.FOREIGN
        key = (msg.inc, b.bids, b.committed, b.delivered, b.split, b.handed, b.relayed,
               b.carrying)
        if self._last_body.get(msg.src) == key:
            self._flush()
            self.liveness.count_state(msg.src, msg.inc, msg.seq)
            if self._on_repeat(msg.src, msg.inc, now, np.frombuffer(b.stamps, dtype=STAMP)):
                return Received.REPEAT
            self._on_state_body(msg, now)
            return Received.MERGED
        self._last_body[msg.src] = key
        self._inbox.append((msg, now))
        return Received.MERGED

    def _on_state_body(self, msg: Message, now: float) -> None:
        b: State = msg.body
        self._on_state(msg.src, msg.inc, message_state(msg), b.delivered, now, b.split,
                       b.handed, b.relayed, b.carrying)

    def _flush(self) -> None:
        """Merge the queued states in the order they arrived, each as of its arrival: runs
        of states that bring only bids (from an incarnation already heard, with no news of
        deliveries, split groups or hand-backs, while nobody is declared dead) by one
        `AuctionCore.receive_all`, the others one by one (`on_state`): the decisions of
        merging each as it came, for a fraction of the cost."""
        if not self._inbox:
            return
        inbox, self._inbox = self._inbox, []
        run: list[tuple[ConsensusState, float, bool]] = []
        live = self.liveness
        for msg, t in inbox:
            live.count_state(msg.src, msg.inc, msg.seq)
            state = message_state(msg)
            peer = live.peers.get(msg.src)
            if peer is not None and self._bids_only(msg, state, peer):
                peer.heard = t
                peer.carrying = frozenset(msg.body.carrying)
                live.gossip(state.stamps, t)
                peer.state, peer.final, peer.processed = state, state.final, t
                run.append((state, t, live.relaying()))
                continue
            self._merge_run(run)
            run = []
            self._on_state_body(msg, t)
        self._merge_run(run)

    def _bids_only(self, msg: Message, state: ConsensusState, peer: Peer) -> bool:
        """Whether `on_state` of this state would do nothing but note the peer and merge
        its bids (and not take it for a heartbeat)."""
        b: State = msg.body
        delivered, items = self.delivered, self.items
        return (peer.inc == msg.inc and not self.liveness.dead
                and not state.same_bids(peer.state)
                and all(t in delivered for t in b.delivered)
                and all(t in delivered for t, _ in b.relayed)
                and not items.split_news(b.split)
                and all(i in items.handed for i in b.handed))

    def _merge_run(self, run: list[tuple[ConsensusState, float, bool]]) -> None:
        if not run:
            return
        changes = self.core.receive_all([s for s, _, _ in run], [t for _, t, _ in run])
        for (_, t, relaying), change in zip(run, changes):
            if change:
                self._changed(t, announce=bool(change & Change.OWN))
                self._to_relay |= not change & Change.OWN and relaying

    def on_state(self, src: int, inc: int, state: ConsensusState, delivered: list[int],
                 now: float, split: list[int] = (), handed: list[int] = (),
                 relayed: list[tuple[int, int]] = (), carrying: list[int] = ()) -> None:
        """A peer's state, merged by Table I after what it says of deliveries, split groups
        and pieces handed back."""
        self._flush()
        self._on_state(src, inc, state, delivered, now, split, handed, relayed, carrying)

    def _on_state(self, src: int, inc: int, state: ConsensusState, delivered: list[int],
                  now: float, split: list[int] = (), handed: list[int] = (),
                  relayed: list[tuple[int, int]] = (), carrying: list[int] = ()) -> None:
        hearing, peer = self.liveness.hear(src, inc, now)
        if peer is None:
            return
        if hearing is Hearing.RESTARTED:  # what the old incarnation held is released
            self._forget(src)
        peer.carrying = frozenset(carrying)
        self.liveness.gossip(state.stamps, now)
        for t in delivered:
            self._credit(t, src, now)
        for t, a in relayed:
            self._credit(t, a, now)
        news = self.items.split_news(split)
        if news:  # (before merging: the state may bid on their members)
            self._split(news, now)
        if self.items.auction_handed(handed, self.delivered):
            self._changed(now)
        if state.same_bids(peer.state) and state.final == peer.final and self._merged(peer):
            self.core.stamp(src, now)  # a heartbeat repeating what was already merged
            return
        peer.state, peer.final, peer.processed = state, state.final, now
        if self.liveness.dead:
            state = self._without_dead(state)
        change = self.core.receive(state, now)
        if change:
            self._changed(now, announce=bool(change & Change.OWN))
            self._to_relay |= not change & Change.OWN and self.liveness.relaying()

    def _on_repeat(self, src: int, inc: int, now: float, stamps: np.ndarray) -> bool:
        """A state identical to the last one `src` sent: only the heartbeat (and what it says
        of who is alive) counts, unless this robot's own view changed since it merged that
        state (then False: merge it)."""
        peer = self.liveness.peers.get(src)
        if peer is None or peer.inc != inc or src in self.liveness.dead \
                or not self._merged(peer):
            return False
        peer.heard = now
        self.core.stamp(src, now)
        self.liveness.gossip(stamps, now)
        return True

    def _without_dead(self, state: ConsensusState) -> ConsensusState:
        """What a peer still credits to a member this robot declared dead is not taken back
        (the peer has not noticed yet); delivered tasks stay with their deliverer."""
        dead = self.liveness.dead
        kept = self._delivered_items()
        stamps = state.stamps.copy()
        stamps[[self.core.pos[m] for m in dead if m in self.core.pos]] = -math.inf
        winner = state.winner
        gone = np.isin(winner, np.fromiter(dead, dtype=np.int64))
        if kept:
            gone &= ~np.isin(state.ids, np.fromiter(kept, dtype=np.int64))
        return ConsensusState(
            state.sender, state.ids, np.where(gone, NONE, winner),
            np.where(gone, 0.0, state.bid), stamps,
            {j: w for j, w in state.final.items() if w not in dead or j in kept})
