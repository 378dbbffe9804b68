"""Orders that arrive over time (`gcbha swarm --online`): when each order is released, and
an arrival process that spreads a generated instance's orders over a longer horizon.

In online mode the launcher announces an order only from its release time (`t_start`) on,
so robots learn of it while they work; what they hold, drive and commit is unchanged. The
release is the order's own `t_start`; `--arrivals poisson:RATE` (its range:
`gcbha.flags.RATE`) first moves each order's window (its length kept, so every order stays
as feasible as generated) to the arrival times of a Poisson process.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from gcbha.scenarios.model import Instance, Task

EPS = 1e-9  # a release this close to the clock is due (the loop wakes at float precision)


def poisson_arrivals(instance: Instance, rate: float, rng: np.random.Generator,
                     horizon: float | None = None) -> Instance:
    """`instance` with its orders (in id order) released at the arrival times of a Poisson
    process of `rate` per time unit from time 0, each window shifted to its arrival; with
    `horizon`, the orders that would arrive after it are left out."""
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"arrivals: rate {rate!r} is not positive")
    if horizon is not None and not (math.isfinite(horizon) and horizon > 0):
        raise ValueError(f"--horizon: {horizon!r} is not a positive number of time units")
    tasks = sorted(instance.tasks, key=lambda t: t.id)
    times = np.cumsum(rng.exponential(1.0 / rate, len(tasks)))
    out = [replace(t, t_start=float(at), t_end=float(at) + (t.t_end - t.t_start))
           for t, at in zip(tasks, times) if horizon is None or at < horizon]
    if not out:
        raise ValueError(f"--horizon: no order arrives before {horizon} at rate {rate}")
    generator = {**(instance.generator or {}), "arrivals": {"poisson": rate,
                                                            "horizon": horizon}}
    return replace(instance, tasks=out, generator=generator)


def released(tasks: list[Task], now: float, online: bool) -> list[Task]:
    """The orders announced at `now`: every one in batch mode, those whose release time has
    come online."""
    return list(tasks) if not online else [t for t in tasks if t.t_start <= now + EPS]


def next_release(tasks: list[Task], now: float) -> float | None:
    """The next release after `now` (None: every order is out)."""
    return min((t.t_start for t in tasks if t.t_start > now + EPS), default=None)
