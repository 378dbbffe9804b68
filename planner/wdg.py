"""The WDG heuristic's combinatorial half: the minimum edge-weighted vertex cover.

Why: in the weighted pairwise dependency graph (Li, Felner, Boyarski, Ma, Koenig et al.,
"Improved heuristics for multi-agent path finding with conflict-based search", IJCAI 2019) an
edge (i, j) weighs how much the pair's optimal joint cost exceeds the sum of their individual
costs. Any solution pays at least x_i extra for agent i with x_i + x_j >= w_ij on every edge, so
the least sum of such x (integers >= 0) is an admissible heuristic for the CBS node.

Components of up to `EXACT_MAX` vertices are solved exactly (depth-first branch and bound); a
larger one gets a greedy weighted matching, a weaker but still admissible bound (disjoint edges
each need their own weight).
"""
from __future__ import annotations

EXACT_MAX = 12


def components(edges: dict[tuple[int, int], int]) -> list[list[int]]:
    adj: dict[int, list[int]] = {}
    for (i, j), w in edges.items():
        if w > 0:
            adj.setdefault(i, []).append(j)
            adj.setdefault(j, []).append(i)
    seen: set[int] = set()
    out = []
    for v in adj:
        if v in seen:
            continue
        comp, stack = [], [v]
        seen.add(v)
        while stack:
            u = stack.pop()
            comp.append(u)
            for x in adj[u]:
                if x not in seen:
                    seen.add(x)
                    stack.append(x)
        out.append(comp)
    return out


def matching_bound(edges: list[tuple[int, int, int]]) -> int:
    """Greedy weighted matching: heaviest edges first, endpoints used once."""
    used: set[int] = set()
    total = 0
    for w, i, j in sorted(((w, i, j) for i, j, w in edges), reverse=True):
        if i not in used and j not in used:
            used.add(i)
            used.add(j)
            total += w
    return total


def _exact(comp: list[int], w: dict[tuple[int, int], int]) -> int:
    idx = {v: k for k, v in enumerate(sorted(comp, key=lambda v: -sum(
        1 for (a, b) in w if v in (a, b))))}
    n = len(comp)
    nb: list[list[tuple[int, int]]] = [[] for _ in range(n)]  # (earlier vertex, weight)
    maxw = [0] * n
    for (a, b), x in w.items():
        if x <= 0 or a not in idx or b not in idx:
            continue
        ia, ib = idx[a], idx[b]
        if ia > ib:
            ia, ib = ib, ia
        nb[ib].append((ia, x))
        maxw[ia] = max(maxw[ia], x)
        maxw[ib] = max(maxw[ib], x)
    # residual bound for vertices k.. : a matching over edges among them
    later = [[(a, b, x) for (a, b), x in ((k2, v2) for k2, v2 in w.items()
                                           if v2 > 0 and k2[0] in idx and k2[1] in idx)
              if idx[a] >= k and idx[b] >= k] for k in range(n + 1)]
    rest = [matching_bound(later[k]) for k in range(n + 1)]
    best = sum(maxw)  # every vertex at its heaviest edge covers everything
    x = [0] * n

    def dfs(k: int, cost: int) -> None:
        nonlocal best
        if cost + rest[k] >= best:
            return
        if k == n:
            best = cost
            return
        need = 0
        for u, wt in nb[k]:
            r = wt - x[u]
            if r > need:
                need = r
        for val in range(need, maxw[k] + 1):
            x[k] = val
            dfs(k + 1, cost + val)
        x[k] = 0

    dfs(0, 0)
    return best


def min_vertex_cover(w: dict[tuple[int, int], int]) -> int:
    """Least sum of integer vertex weights covering every edge weight (admissible always,
    exact on components of up to EXACT_MAX vertices)."""
    total = 0
    for comp in components(w):
        if len(comp) == 2:
            a, b = comp
            total += w.get((a, b), 0) or w.get((b, a), 0)
        elif len(comp) <= EXACT_MAX:
            total += _exact(comp, {k: v for k, v in w.items() if k[0] in comp})
        else:
            cs = set(comp)
            total += matching_bound([(a, b, x) for (a, b), x in w.items() if a in cs])
    return total
