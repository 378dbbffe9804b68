"""The auction's two inner loops, compiled (numba): Table I over every row of a received
state, and the best insertion of every candidate item at every point of a path.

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


def warm_up() -> None:
    """Compile (or load) every kernel now, e.g. in a fork server before it forks robots."""
    z = np.array([NONE], dtype=np.int64)
    y = np.zeros(1)
    merge(0, 1, z, y, z.copy(), y.copy(), np.ones(1, dtype=np.bool_), y, y,
          np.array([0, 1], dtype=np.int64), np.array([0, 1], dtype=np.intp))
    e = np.zeros(0, dtype=np.intp)
    f = np.zeros(0)
    units = np.zeros((0, 7))
    best_insertions(e, np.zeros((1, 1)), 1.0, 0.1, np.zeros(1, dtype=np.intp), np.zeros(1),
                    e, f, f, f, e, f, f, f, f, units, f, e, e, f, f, f, e, e, units)
