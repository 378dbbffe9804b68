"""A virtual-time asyncio loop: the in-process swarm's clock (ARCHITECTURE.md, "One clock
per swarm").

``loop.time()`` is virtual. When nothing is ready, the selector polls the real file
descriptors without waiting and, if nothing is there either, jumps virtual time straight to
the next timer instead of sleeping. It only blocks for real when no timer is scheduled at
all (then only another thread or a real fd can wake the loop, e.g.
``call_soon_threadsafe``). So ``await asyncio.sleep(3600)`` returns at once with
``loop.time()`` advanced by 3600, timers keep their order, and a run is as deterministic as
the code it runs.

Caveat: work done outside the loop (threads, executors, subprocesses) takes no virtual
time, so a virtual ``wait_for(..., timeout)`` around real IO expires at once whenever any
timer is pending. Use ``run_realtime`` (the wall clock) for such code.
"""

from __future__ import annotations

import asyncio
import math
import selectors
import threading
import time
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")

MAX_WAIT_S = 0.25  # a paced loop waits for the wall this long at most before it looks again
BEHIND_S = 0.5  # a paced loop that fell further behind the wall starts again from now


class Pace:
    """How fast a virtual clock may run against the wall: `rate` virtual seconds per wall
    second (None: as fast as the CPU allows; 0: paused). Set from any thread (a viewer's
    play, pause and speed); the loop reads it whenever it would jump its clock."""

    def __init__(self, rate: float | None = None) -> None:
        self._lock = threading.Lock()
        self._rate = rate
        self._anchor: tuple[float, float] | None = None  # (wall, virtual) the rate runs from

    @property
    def rate(self) -> float | None:
        return self._rate

    def set(self, rate: float | None) -> None:
        if rate is not None and not (math.isfinite(rate) and rate >= 0):
            raise ValueError(f"pace: rate {rate!r} is not a finite number >= 0")
        with self._lock:
            self._rate, self._anchor = rate, None  # (anchored again at the loop's next look)

    def allowed(self, virtual_now: float, wall: float) -> float:
        """The latest virtual time the clock may show at wall time `wall`."""
        with self._lock:
            if self._rate is None:
                return math.inf
            if self._anchor is None:
                self._anchor = (wall, virtual_now)
            w, v = self._anchor
            limit = v + (wall - w) * self._rate
            if limit - virtual_now > BEHIND_S * self._rate:  # the CPU fell behind: no burst
                self._anchor = (wall - BEHIND_S, virtual_now)
                limit = virtual_now + BEHIND_S * self._rate
            return limit

    def wall_until(self, target: float, virtual_now: float, wall: float) -> float:
        """Wall seconds until the clock may reach `target` (inf while paused)."""
        rate = self._rate
        if rate is None:
            return 0.0
        if rate == 0:
            return math.inf
        return max(0.0, (target - self.allowed(virtual_now, wall)) / rate)


class _VirtualSelector(selectors.BaseSelector):
    """Wraps a real selector; turns timed waits into jumps of the owning loop's clock."""

    def __init__(self) -> None:
        self._real = selectors.DefaultSelector()
        self.loop: VirtualTimeLoop | None = None

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def get_map(self) -> Any:
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout: float | None = None) -> list:
        if timeout is None:
            return self._real.select(None)
        events = self._real.select(0)
        if events or timeout <= 0 or self.loop is None:
            return events
        pace = self.loop.pace
        if pace is None or pace.rate is None:
            self.loop.advance_to_next_timer(timeout)
            return events
        # paced: jump no further than the wall allows, and wait for the wall (awake to real
        # file descriptors and other threads' calls) for the rest
        now = self.loop.time()
        target = self.loop.next_timer(timeout)
        wait = pace.wall_until(target, now, time.monotonic())
        if wait > 0:
            events = self._real.select(min(wait, MAX_WAIT_S))
        self.loop.advance_to(min(target, pace.allowed(now, time.monotonic())))
        return events


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop whose clock jumps to the next timer when idle. Starts at ``start``."""

    def __init__(self, start: float = 0.0, pace: Pace | None = None) -> None:
        selector = _VirtualSelector()
        super().__init__(selector)
        selector.loop = self
        self._virtual_now = float(start)
        self.pace = pace  # None: the clock jumps as fast as the CPU allows

    def time(self) -> float:
        return self._virtual_now

    def advance(self, seconds: float) -> None:
        """Move virtual time forward (never backwards)."""
        if seconds > 0:
            self._virtual_now += seconds

    def next_timer(self, timeout: float) -> float:
        """When the earliest live timer is due, or ``timeout`` from now if sooner."""
        target = self._virtual_now + timeout
        scheduled = getattr(self, "_scheduled", None)  # the base loop's timer heap
        if scheduled:
            head = scheduled[0]
            if not head.cancelled() and head.when() <= target:
                target = head.when()
        return target

    def advance_to(self, target: float) -> None:
        """Set the clock to ``target`` (never backwards)."""
        self._virtual_now = max(self._virtual_now, target)

    def advance_to_next_timer(self, timeout: float) -> None:
        """Jump to the earliest live timer, or by ``timeout`` (asyncio caps it at 24 h)."""
        self.advance_to(self.next_timer(timeout))


def new_virtual_loop(start: float = 0.0) -> VirtualTimeLoop:
    """A fresh virtual-time loop (a ``loop_factory`` for ``asyncio.Runner``)."""
    return VirtualTimeLoop(start)


def run_virtual(coro: Coroutine[Any, Any, T], *, start: float = 0.0, debug: bool | None = None,
                pace: Pace | None = None) -> T:
    """Run ``coro`` to completion on a new virtual-time loop, like ``asyncio.run``; with
    ``pace``, its clock runs no faster against the wall than the pace says."""
    with asyncio.Runner(debug=debug,
                        loop_factory=lambda: VirtualTimeLoop(start, pace)) as runner:
        return runner.run(coro)


def run_realtime(coro: Coroutine[Any, Any, T], *, debug: bool | None = None) -> T:
    """Run ``coro`` on an ordinary wall-clock loop: the same code, real time."""
    with asyncio.Runner(debug=debug) as runner:
        return runner.run(coro)


def run(coro: Coroutine[Any, Any, T], *, virtual: bool = True, debug: bool | None = None) -> T:
    """``run_virtual`` or ``run_realtime`` chosen by a flag (e.g. ``--realtime``)."""
    return run_virtual(coro, debug=debug) if virtual else run_realtime(coro, debug=debug)
