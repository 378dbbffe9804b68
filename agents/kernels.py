"""The auction's inner loops, compiled (numba): Table I over every row of received states,
and the best insertion of every candidate item at every point of a path.

Both loop over arrays a robot already holds (its consensus table, the path and candidate
arrays of agents/insertion.py) and build nothing per item. As numpy array expressions they
cost a few dozen array calls per message or per bundle step, whatever the size; compiled,
a merge of a few hundred rows and an insertion step cost microseconds (bench/kernels.py
measures both against the numpy formulation). `cache=True` keeps the machine code beside the
sources, so a process compiles each kernel once per install; a robot process forked by the
fork server inherits them compiled (`warm_up`).

The rules are those of `consensus.action` (the reference, kept in Python) and of the
insertion arithmetic in agents/insertion.py's docstring; tests/test_table_merge.py holds the
kernels to them.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

NONE = -1  # no winner (agents/table.py)
LEAVE, UPDATE, RESET = 0, 1, 2


@njit(cache=True)
def _beats(y1: float, z1: int, y2: float, z2: int) -> bool:
    if z1 < 0:
        return False
    if z2 < 0:
        return True
    return y1 > y2 or (y1 == y2 and z1 < z2)


@njit(cache=True)
def _gap(m: int, sk, si, fleet_sorted, fleet_pos) -> float:
    """s_km - s_im (NaN: no winner, not a fleet member, or never heard of by either)."""
    if m < 0:
        return math.nan
    at = np.searchsorted(fleet_sorted, m)
    if at >= fleet_sorted.shape[0] or fleet_sorted[at] != m:
        return math.nan
    p = fleet_pos[at]
    return sk[p] - si[p]  # (-inf - -inf: NaN)


@njit(cache=True)
def action(i: int, k: int, zk: int, yk: float, zi: int, yi: float, gk: float,
           gi: float) -> int:
    """`consensus.action` with -1 for no winner, `gk` and `gi` the gaps of zk and zi."""
    if zk == k:
        if zi == i:
            return UPDATE if _beats(yk, zk, yi, zi) else LEAVE
        if zi == k or zi < 0:
            return UPDATE
        return UPDATE if gi > 0 or _beats(yk, zk, yi, zi) else LEAVE
    if zk == i:
        if zi == i or zi < 0:
            return LEAVE
        if zi == k:
            return RESET
        return RESET if gi > 0 else LEAVE
    if zk < 0:
        if zi == k:
            return UPDATE
        if zi < 0 or zi == i:
            return LEAVE
        return UPDATE if gi > 0 else LEAVE
    if zi == i:
        return UPDATE if gk > 0 and _beats(yk, zk, yi, zi) else LEAVE
    if zi == k:
        return UPDATE if gk > 0 else RESET
    if zi == zk or zi < 0:
        return UPDATE if gk > 0 else LEAVE
    if gk > 0 and gi > 0:
        return UPDATE
    if gk > 0 and _beats(yk, zk, yi, zi):
        return UPDATE
    if gi > 0 and gk < 0:
        return RESET
    return LEAVE


@njit(cache=True)
def same(a, b) -> bool:
    """Two 1-d arrays hold the same values (`np.array_equal`, without its fixed cost)."""
    if a.shape[0] != b.shape[0]:
        return False
    for n in range(a.shape[0]):
        if a[n] != b[n]:
            return False
    return True


@njit(cache=True)
def merge(i: int, k: int, zk, yk, zi, yi, open_, sk, si, fleet_sorted, fleet_pos) -> bool:
    """Table I on every row where the views differ and `open_` (in the auction, not final):
    the receiver's `zi`, `yi` are updated in place. `sk`, `si`: the two stamp rows before
    this message. True when anything changed."""
    changed = False
    for c in range(zk.shape[0]):
        a, b = zk[c], zi[c]
        ya, yb = yk[c], yi[c]
        if not open_[c] or (a == b and ya == yb):
            continue
        act = action(i, k, a, ya, b, yb, _gap(a, sk, si, fleet_sorted, fleet_pos),
                     _gap(b, sk, si, fleet_sorted, fleet_pos))
        if act == UPDATE:
            zi[c] = a
            yi[c] = ya if a >= 0 else 0.0
            changed = True
        elif act == RESET and b >= 0:
            zi[c] = NONE
            yi[c] = 0.0
            changed = True
    return changed


@njit(cache=True)
def merge_all(i: int, me: int, rows, senders, sender_pos, zs, ys, ss, zi, yi, open_, si,
              fleet_sorted, fleet_pos, nows, bundle, n_bundle: int):
    """`AuctionCore.receive` of several states in turn, none of them with news of finals:
    the m-th is stacked row r = `rows[m]` (sender `senders[r]`, at stamp row
    `sender_pos[m]`, -1 if none; rows `zs[r]`, `ys[r]`, stamps `ss[r]`). It is merged by
    Table I, then its stamps (this agent's own row kept, the sender's set to when the state
    arrived, `nows[m]`), then,
    if the table changed, the bundle (its first `n_bundle` columns in `bundle`) loses its
    first item not won by `i` and everything after it. Per state the change (`Change`: 2
    the table changed, 1 the bundle lost items); and the bundle's new length."""
    flags = np.zeros(rows.shape[0], dtype=np.int64)
    for m in range(rows.shape[0]):
        r = rows[m]
        changed = merge(i, senders[r], zs[r], ys[r], zi, yi, open_, ss[r], si, fleet_sorted,
                        fleet_pos)
        own = si[me]
        for a in range(si.shape[0]):
            if ss[r, a] > si[a]:
                si[a] = ss[r, a]
        si[me] = own
        if sender_pos[m] >= 0:
            si[sender_pos[m]] = nows[m]
        if not changed:
            continue
        flags[m] = 2
        n = 0
        while n < n_bundle and zi[bundle[n]] == i:
            n += 1
        if n < n_bundle:
            for later in range(n + 1, n_bundle):
                c = bundle[later]
                if zi[c] == i:
                    zi[c] = NONE
                    yi[c] = 0.0
            n_bundle = n
            flags[m] = 3
    return flags, n_bundle


@njit(cache=True)
def _eq9(value: float, ts: float, te: float, tp: float, td: float, lam: float) -> float:
    return value * math.exp(-lam * (tp - ts)) * math.log(lam * (te - td) + 1.0)


@njit(cache=True)
def best_insertions(hope, dist, v: float, lam: float,
                    stop_rows, stop_times, p_first, pf, feasible_k, free_k, p_ustart,
                    p_tp, p_td, p_pp, p_pd, p_units, p_score,
                    c_first, c_last, c_end, m_end, late, starts, counts, c_units):
    """For each candidate in `hope`: its best marginal gain over every insertion point
    (-inf: none keeps everything on time) and that point (the first of equal gains).
    Units are rows (cp, mp, cd, md, ts, te, value); `p_ustart[n]`: the first unit of path
    item n."""
    L = p_first.shape[0]
    U = p_tp.shape[0]
    gains = np.full(hope.shape[0], -math.inf)
    where = np.zeros(hope.shape[0], dtype=np.intp)
    for h in range(hope.shape[0]):
        j = hope[h]
        best, at = -math.inf, 0
        for n in range(L + 1):
            a = stop_times[n] + dist[stop_rows[n], c_first[j]] / v
            if not a <= late[j]:
                continue
            own = 0.0
            for u in range(starts[j], starts[j] + counts[j]):
                tp = c_units[u, 0] + max(a, c_units[u, 1])
                td = c_units[u, 2] + max(a, c_units[u, 3])
                own += _eq9(c_units[u, 6], c_units[u, 4], c_units[u, 5], tp, td, lam)
            gain = own
            if n < L:
                kk = c_end[j] + max(a, m_end[j]) + dist[c_last[j], p_first[n]] / v - pf[n]
                if not kk <= feasible_k[n]:
                    continue
                if not kk <= free_k[n]:
                    if own <= best:
                        continue  # a delay only lowers the later scores: it cannot win
                    for u in range(p_ustart[n], U):
                        tp = max(p_tp[u], kk + p_pp[u])
                        td = max(p_td[u], kk + p_pd[u])
                        if tp > p_tp[u] or td > p_td[u]:
                            gain += _eq9(p_units[u, 6], p_units[u, 4], p_units[u, 5], tp, td,
                                         lam) - p_score[u]
            if gain > best:
                best, at = gain, n
        gains[h], where[h] = best, at
    return gains, where


@njit(cache=True)
def route(path, start_row: int, start_time: float, dist, v: float, lam: float,
          c_first, c_last, c_end, m_end, starts, counts, c_units):
    """The arrays of `insertion.Route` for the candidates `path` served in this order from
    the start (a table row and a time); `ok` False when a delivery is late."""
    L = path.shape[0]
    U = 0
    for k in range(L):
        U += counts[path[k]]
    stop_rows = np.empty(L + 1, dtype=np.intp)
    stop_times = np.empty(L + 1)
    first = np.empty(L, dtype=np.intp)
    pf = np.empty(L)
    ustart = np.empty(L, dtype=np.intp)
    item = np.empty(U, dtype=np.intp)
    units = np.empty((U, c_units.shape[1]))
    tp, td, pp, pd, score = (np.empty(U), np.empty(U), np.empty(U), np.empty(U),
                             np.empty(U))
    feasible_k = np.full(L, math.inf)
    free_k = np.full(L, math.inf)
    stop_rows[0], stop_times[0] = start_row, start_time
    t, p, u, ok = start_time, 0.0, 0, True
    for k in range(L):
        j = path[k]
        first[k] = c_first[j]
        leg = dist[stop_rows[k], c_first[j]] / v
        a = t + leg
        pf[k] = p + leg
        ustart[k] = u
        for q in range(starts[j], starts[j] + counts[j]):
            units[u] = c_units[q]
            item[u] = k
            tp[u] = c_units[q, 0] + max(a, c_units[q, 1])
            td[u] = c_units[q, 2] + max(a, c_units[q, 3])
            if not td[u] <= c_units[q, 5]:
                ok = False
            pp[u] = pf[k] + c_units[q, 0]
            pd[u] = pf[k] + c_units[q, 2]
            score[u] = _eq9(c_units[q, 6], c_units[q, 4], c_units[q, 5], tp[u], td[u], lam)
            feasible_k[k] = min(feasible_k[k], c_units[q, 5] - pd[u])
            free_k[k] = min(free_k[k], min(tp[u] - pp[u], td[u] - pd[u]))
            u += 1
        p = pf[k] + c_end[j]
        t = c_end[j] + max(a, m_end[j])
        stop_times[k + 1] = t
        stop_rows[k + 1] = c_last[j]
    for k in range(L - 2, -1, -1):
        feasible_k[k] = min(feasible_k[k], feasible_k[k + 1])
        free_k[k] = min(free_k[k], free_k[k + 1])
    return (ok, stop_rows, stop_times, first, pf, feasible_k, free_k, item, tp, td, pp, pd,
            units, score, ustart)


def warm_up() -> None:
    """Compile (or load) every kernel now, for the argument types robots pass (writable or
    read-only arrays: states viewed from received bytes; distance tables as views of a
    larger block), e.g. in a fork server before it forks robots, so that no robot process
    loads one on its own."""
    z = np.array([NONE], dtype=np.int64)
    y = np.zeros(1)
    fleet, at = np.array([0, 1], dtype=np.int64), np.array([0, 1], dtype=np.intp)
    for a, b in ((z, z), (_frozen(z), z), (_frozen(z), _frozen(z))):
        same(a, b)
    for zk, yk, sk in ((z, y, y), (z, y, _frozen(y)), (_frozen(z), _frozen(y), _frozen(y))):
        merge(0, 1, zk, yk, z.copy(), y.copy(), np.ones(1, dtype=np.bool_), sk, y.copy(),
              fleet, at)
    one = np.zeros(1, dtype=np.int64)
    merge_all(0, 0, np.zeros(1, dtype=np.intp), one, one, z.reshape(1, 1), y.reshape(1, 1),
              y.reshape(1, 1), z.copy(), y.copy(), np.ones(1, dtype=np.bool_), y.copy(), fleet,
              at, y.copy(), np.zeros(0, dtype=np.intp), 0)
    e = np.zeros(0, dtype=np.intp)
    f = np.zeros(0)
    units = np.zeros((0, 7))
    for dist in (np.zeros((1, 1)), np.zeros((3, 3))[:2, :2]):
        route(e, 0, 0.0, dist, 1.0, 0.1, e, e, f, f, e, e, units)
        best_insertions(e, dist, 1.0, 0.1, np.zeros(1, dtype=np.intp), np.zeros(1),
                        e, f, f, f, e, f, f, f, f, units, f, e, e, f, f, f, e, e, units)


def _frozen(a: np.ndarray) -> np.ndarray:
    b = a.copy()
    b.setflags(write=False)
    return b
