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
import selectors
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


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
        if not events and timeout > 0 and self.loop is not None:
            self.loop.advance_to_next_timer(timeout)
        return events


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop whose clock jumps to the next timer when idle. Starts at ``start``."""

    def __init__(self, start: float = 0.0) -> None:
        selector = _VirtualSelector()
        super().__init__(selector)
        selector.loop = self
        self._virtual_now = float(start)

    def time(self) -> float:
        return self._virtual_now

    def advance(self, seconds: float) -> None:
        """Move virtual time forward (never backwards)."""
        if seconds > 0:
            self._virtual_now += seconds

    def advance_to_next_timer(self, timeout: float) -> None:
        """Jump to the earliest live timer, or by ``timeout`` (asyncio caps it at 24 h)."""
        target = self._virtual_now + timeout
        scheduled = getattr(self, "_scheduled", None)  # the base loop's timer heap
        if scheduled:
            head = scheduled[0]
            if not head.cancelled() and head.when() <= target:
                target = head.when()
        self._virtual_now = max(self._virtual_now, target)


def new_virtual_loop(start: float = 0.0) -> VirtualTimeLoop:
    """A fresh virtual-time loop (a ``loop_factory`` for ``asyncio.Runner``)."""
    return VirtualTimeLoop(start)


def run_virtual(coro: Coroutine[Any, Any, T], *, start: float = 0.0, debug: bool | None = None) -> T:
    """Run ``coro`` to completion on a new virtual-time loop, like ``asyncio.run``."""
    with asyncio.Runner(debug=debug, loop_factory=lambda: VirtualTimeLoop(start)) as runner:
        return runner.run(coro)


def run_realtime(coro: Coroutine[Any, Any, T], *, debug: bool | None = None) -> T:
    """Run ``coro`` on an ordinary wall-clock loop: the same code, real time."""
    with asyncio.Runner(debug=debug) as runner:
        return runner.run(coro)


def run(coro: Coroutine[Any, Any, T], *, virtual: bool = True, debug: bool | None = None) -> T:
    """``run_virtual`` or ``run_realtime`` chosen by a flag (e.g. ``--realtime``)."""
    return run_virtual(coro, debug=debug) if virtual else run_realtime(coro, debug=debug)
