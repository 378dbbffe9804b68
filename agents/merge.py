"""Table I over received states, the part of `AuctionCore` that merges them (ARCHITECTURE.md,
"The auction in arrays"): a state laid over the core's columns and merged by one compiled
loop (`receive`), and runs of states that name the core's columns and bring no news of
finals merged by one compiled call, state after state (`receive_all`): the same decisions
as `receive` of each in turn."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from . import kernels
from .states import CHANGES, Change, ConsensusState, Heard
from .table import NONE


class TableMerge:
    """`AuctionCore`'s Table I over received states (mixed into it: the core's table,
    stamps, finals and bundle are what it reads and changes)."""

    def receive(self, msg: ConsensusState, now: float) -> Change:
        """Apply the action table to every item, then merge timestamps, then release what
        was lost. Returns how `y` or `z` changed (`Change`; falsy: not at all).

        The sender's rows are laid over this table's columns (an item it names that this
        agent does not auction is passed over); rows whose two views differ, of items in
        the auction and not final, are decided by Table I (`kernels.merge`: identical views
        leave or update to the same value)."""
        i, k = self.id, msg.sender
        changed = Change.ADOPTED if self._adopt_final(msg.final) else Change.NONE
        tab, s = self.table, self.s
        if msg.ids is tab.ids or kernels.same(msg.ids, tab.ids):
            zk, yk = msg.winner, msg.bid  # (it names every item this agent auctions)
            if msg.ids.flags.c_contiguous:
                tab.ids = msg.ids  # (the same columns: next time, one identity test)
        else:
            zk = np.full(len(tab), NONE, dtype=np.int64)
            yk = np.zeros(len(tab))
            if len(msg.ids):
                at = tab.cols(msg.ids)
                known = at >= 0
                zk[at[known]] = msg.winner[known]
                yk[at[known]] = msg.bid[known]
        if kernels.merge(i, k, zk, yk, tab.winner, tab.bid, self._open_cols(), msg.stamps, s,
                         self._fleet_sorted, self._by_id):
            tab.touch()
            changed |= Change.ADOPTED
        me = self.pos[i]
        own = s[me]
        np.maximum(s, msg.stamps, out=s)
        s[me] = own
        if k in self.pos:
            s[self.pos[k]] = now
        return changed | Change.OWN if changed and self._release_lost() else changed

    def receive_all(self, msgs: Sequence[ConsensusState],
                    now: float | Sequence[float]) -> list[Change]:
        """`receive` of each state in turn (the same decisions), at `now` (one time for all,
        or each state's own); the states that bring no news of finals and name this table's
        columns are merged by one kernel call (a `Heard` of such states: with the rows its
        `Stack` stacked once for every receiver)."""
        tab = self.table
        nows = np.broadcast_to(np.asarray(now, dtype=float), (len(msgs),))
        if isinstance(msgs, Heard) and msgs.stack.plain and len(msgs) > 1 and \
                msgs.stack.stamps.shape[1] == len(self.s) and (
                msgs.stack.ids is tab.ids or kernels.same(msgs.stack.ids, tab.ids)):
            st = msgs.stack
            return self._merge_rows(msgs.rows, st.senders, st.winner, st.bid, st.stamps,
                                    st.ids, nows)
        out: list[Change] = []
        run: list[int] = []
        for n, msg in enumerate(msgs):
            if self._plain(msg):
                run.append(n)
                continue
            out += self._receive_run(msgs, run, nows)
            run = []
            out.append(self.receive(msg, float(nows[n])))
        return out + self._receive_run(msgs, run, nows)

    def _plain(self, msg: ConsensusState) -> bool:
        """Whether `msg` may join a run merged by one kernel call: it names the table's
        columns, its stamps fit the fleet, and it brings no news of finals."""
        tab = self.table
        return ((msg.ids is tab.ids or kernels.same(msg.ids, tab.ids))
                and msg.stamps.shape == self.s.shape
                and (not msg.final or msg.final.items() <= self.final.items()))

    def _receive_run(self, msgs: Sequence[ConsensusState], run: list[int],
                     nows: np.ndarray) -> list[Change]:
        """The states `run` of `msgs`, one by one if fewer than two, else by one kernel call."""
        if len(run) <= 1:
            return [self.receive(msgs[n], float(nows[n])) for n in run]
        states = [msgs[n] for n in run]
        return self._merge_rows(
            np.arange(len(run)), np.array([m.sender for m in states], dtype=np.int64),
            np.stack([m.winner for m in states]), np.stack([m.bid for m in states]),
            np.stack([m.stamps for m in states]), states[-1].ids,
            np.ascontiguousarray(nows[run]))

    def _merge_rows(self, rows: np.ndarray, senders: np.ndarray, winner: np.ndarray,
                    bid: np.ndarray, stamps: np.ndarray, ids: np.ndarray, nows: np.ndarray
                    ) -> list[Change]:
        """`kernels.merge_all` of the stacked states `rows`, in that order."""
        tab = self.table
        pos = np.array([self.pos.get(k, -1) for k in senders[rows].tolist()], dtype=np.int64)
        flags, kept = kernels.merge_all(
            self.id, self.pos[self.id], rows, senders, pos, winner, bid, stamps, tab.winner,
            tab.bid, self._open_cols(), self.s, self._fleet_sorted, self._by_id,
            np.ascontiguousarray(nows, dtype=float),
            tab.cols(np.array(self.bundle, dtype=np.int64)), len(self.bundle))
        if flags.any():
            tab.touch()
        if kept < len(self.bundle):
            released = set(self.bundle[kept:])
            self.bundle = self.bundle[:kept]
            self.path = [j for j in self.path if j not in released]
        if ids.flags.c_contiguous:
            tab.ids = ids  # (the same columns: next time, one identity test)
        return [CHANGES[f] for f in flags.tolist()]
