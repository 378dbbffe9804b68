"""The CBBA consensus action table (Choi, Brunet, How 2009, Table 1; the paper's Table I).

The per-item rule, the reference `kernels.merge` (every row of a received state at once) is
held to. Receiver `i` handles sender `k`'s view of one task: `zk, yk` (k's believed winner
and bid), against its own `zi, yi`. `gap(m)` is `s_km - s_im`, the two timestamps of member `m` as
they were before this message: positive when k heard of m later than i, negative when
earlier, NaN when neither has (so neither is newer). `None` is "no winner", distinct from
a zero bid.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from enum import Enum

NEG_INF = float("-inf")
Gap = Callable[[int], float]


class Action(Enum):
    LEAVE = "leave"
    UPDATE = "update"
    RESET = "reset"


UPDATE, RESET, LEAVE = Action.UPDATE, Action.RESET, Action.LEAVE  # (read per row of every merge)


def beats(y1: float, z1: int | None, y2: float, z2: int | None) -> bool:
    """Bid (y1 by z1) is better than (y2 by z2); ties go to the lower agent id."""
    if z1 is None:
        return False
    if z2 is None:
        return True
    return y1 > y2 or (y1 == y2 and z1 < z2)


def action(i: int, k: int, zk: int | None, yk: float, zi: int | None, yi: float,
           gap: Gap) -> Action:
    # "newer(m)", s_km > s_im, is written gap(m) > 0 below
    up, reset, leave = UPDATE, RESET, LEAVE
    if zk == k:
        if zi == i:
            return up if beats(yk, zk, yi, zi) else leave
        if zi == k or zi is None:
            return up
        return up if gap(zi) > 0 or beats(yk, zk, yi, zi) else leave  # zi = m
    if zk == i:
        if zi == i or zi is None:
            return leave
        if zi == k:
            return reset
        return reset if gap(zi) > 0 else leave  # zi = m
    if zk is None:
        if zi == k:
            return up
        if zi is None or zi == i:
            return leave
        return up if gap(zi) > 0 else leave  # zi = m
    m = zk  # the sender believes a third agent m wins
    if zi == i:
        return up if gap(m) > 0 and beats(yk, zk, yi, zi) else leave
    if zi == k:
        return up if gap(m) > 0 else reset
    if zi == m:
        return up if gap(m) > 0 else leave
    if zi is None:
        return up if gap(m) > 0 else leave
    n = zi  # the receiver believes a fourth agent n wins
    if gap(m) > 0 and gap(n) > 0:
        return up
    if gap(m) > 0 and beats(yk, zk, yi, zi):
        return up
    if gap(n) > 0 and gap(m) < 0:  # s_kn > s_in and s_im > s_km
        return reset
    return leave


def actors(i: int, k: int, newer: Iterable[int]) -> set[int]:
    """The members whose naming lets a row act: receiver `i`, sender `k`, and those the
    sender heard of later than the receiver (`newer`, gap > 0). A row whose two winners are
    neither (nor "no winner" on both sides) is LEAVE in every branch of the table, so a
    receiver passes such rows over unread."""
    named = {i, k}
    named.update(newer)
    return named


def gap_of(sk: Mapping[int, float], si: Mapping[int, float]) -> Gap:
    """`gap` from two timestamp maps (absent: never heard of)."""
    return lambda m: sk.get(m, NEG_INF) - si.get(m, NEG_INF)

