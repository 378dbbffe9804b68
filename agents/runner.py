"""The synchronous round runner: moves the cores' states over a communication graph G(τ).

Each round every agent first builds its bundle, then every agent whose `y, z` changed since it
last spoke sends its state to its current neighbours (send on change, as the swarm does), and
receivers apply Table I. A receiver whose only change was to adopt a sender's view has nothing
to tell the neighbours that sender reached in the same round, so it speaks only when one of
its neighbours is out of the sender's reach (in a complete graph, never: the originator's own
broadcast was the news). The run ends when every agent holds the same winners and a round
passed with no change anywhere; should views still differ then, everyone speaks again.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .core import AuctionCore, Change, Stack

Graph = dict[int, set[int]]  # agent id -> neighbours it can send to this round
Topology = Callable[[int], Graph]


@dataclass
class RunStats:
    rounds: int = 0
    messages: int = 0
    converged: bool = False


def make_topology(spec: str, positions: dict[int, tuple[int, int]],
                  rng: np.random.Generator) -> Topology:
    """`full`, `ring`, `line`, `geometric:R` (within radius R of the start cells), or
    `dynamic:P` (every round a fresh random graph, each edge present with probability P,
    over a ring so that information still flows)."""
    ids = sorted(positions)
    n = len(ids)

    def fixed(edges: list[tuple[int, int]]) -> Topology:
        g: Graph = {i: set() for i in ids}
        for a, b in edges:
            g[a].add(b)
            g[b].add(a)
        return lambda _r: g

    kind, _, arg = spec.partition(":")
    if kind == "full":
        return fixed([(a, b) for x, a in enumerate(ids) for b in ids[x + 1:]])
    if kind == "line":
        return fixed(list(zip(ids, ids[1:])))
    if kind == "ring":
        return fixed(list(zip(ids, ids[1:])) + ([(ids[-1], ids[0])] if n > 2 else []))
    if kind == "geometric":
        r = float(arg)
        pts = {i: np.array(positions[i], dtype=float) for i in ids}
        return fixed([(a, b) for x, a in enumerate(ids) for b in ids[x + 1:]
                      if np.linalg.norm(pts[a] - pts[b]) <= r])
    if kind == "dynamic":
        p = float(arg)
        seeds = rng.integers(0, 2**63 - 1, size=1)[0]

        def graph(r: int) -> Graph:
            local = np.random.default_rng([int(seeds), r])
            g: Graph = {i: set() for i in ids}
            edges = [(ids[x], ids[(x + 1) % n]) for x in range(n - (n <= 2))] if r % 2 else []
            edges += [(a, b) for x, a in enumerate(ids) for b in ids[x + 1:]
                      if local.random() < p]
            for a, b in edges:
                g[a].add(b)
                g[b].add(a)
            return g
        return graph
    raise ValueError(f"topology: unknown {spec!r} (full, ring, line, geometric:R, dynamic:P)")


def agreed(cores: list[AuctionCore]) -> bool:
    first = cores[0].z
    return all(c.z == first for c in cores[1:])


def run_rounds(cores: list[AuctionCore], topology: Topology, max_rounds: int) -> RunStats:
    stats = RunStats()
    by_id = {c.id: c for c in cores}
    dirty = {c.id for c in cores}  # agents whose state has not been sent since it changed
    quiet = 0
    for r in range(1, max_rounds + 1):
        stats.rounds = r
        changed = False
        for c in cores:
            if c.build_bundle(float(r)):
                dirty.add(c.id)
                changed = True
        graph = topology(r)
        outgoing = [(c.id, c.outbox()) for c in cores if c.id in dirty]
        dirty.clear()
        inbox: dict[int, list[int]] = {}  # receiver -> the senders it hears, in order
        for sender, _ in outgoing:
            for receiver in sorted(graph.get(sender, set())):
                inbox.setdefault(receiver, []).append(sender)
        stack = Stack([msg for _, msg in outgoing])
        row = {sender: n for n, (sender, _) in enumerate(outgoing)}
        for receiver, senders in sorted(inbox.items()):
            stats.messages += len(senders)
            changes = by_id[receiver].receive_all(stack.heard([row[k] for k in senders]),
                                                  float(r))
            near = graph.get(receiver, set())
            for sender, change in zip(senders, changes):
                if change:
                    changed = True
                    # news for a neighbour of the receiver that the sender did not reach
                    if change & Change.OWN or not near <= graph.get(sender, set()) | {sender}:
                        dirty.add(receiver)
        quiet = 0 if changed else quiet + 1
        if quiet >= 2 and agreed(cores):
            stats.converged = True
            break
        if quiet >= 2:
            dirty.update(c.id for c in cores)  # a changing graph: speak again to new neighbours
    return stats
