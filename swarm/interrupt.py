"""SIGINT and SIGTERM during a swarm run, heard on the run's loop (either fleet).

The first signal asks the run to stop: the watch ends at once, the fleet shuts down in
order (robots send their final summaries), and the report is marked interrupted with what
was delivered until then. A second one during the shutdown hurries it: stragglers are
killed instead of waited for, so a run never hangs on its way out. Handlers are installed
for the whole run, shutdown included, and the ones found before are put back after it; the
exit status of an interrupted run is 128 + the first signal (130 for SIGINT, 143 for
SIGTERM).
"""
from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupt:
    """What signals asked of one run: `asked` (stop), `hurry` (stop now), and `signal`."""

    def __init__(self, tell: Callable[[str], None] | None = None) -> None:
        self.signal: signal.Signals | None = None
        self.asked = asyncio.Event()
        self.hurry = asyncio.Event()
        self.tell = tell  # hears one line at each signal (the command line prints it)
        self._previous: dict[int, object] = {}
        self._sleeping: asyncio.Future | None = None  # the watch's current `pause`

    @property
    def name(self) -> str | None:
        return self.signal.name if self.signal is not None else None

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signal) if self.signal is not None else 0

    def install(self) -> None:
        """Take SIGINT and SIGTERM on the running loop (not possible off the main thread:
        then the run is left to the signals' handlers as they are)."""
        loop = asyncio.get_running_loop()
        for sig in SIGNALS:
            previous = signal.getsignal(sig)
            try:
                loop.add_signal_handler(sig, self._on, sig)
            except (ValueError, RuntimeError):  # not the main thread
                continue
            self._previous[sig] = previous

    def remove(self) -> None:
        """Put back the handlers found by `install`."""
        loop = asyncio.get_running_loop()
        for sig, previous in self._previous.items():
            loop.remove_signal_handler(sig)
            signal.signal(sig, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()

    def _on(self, sig: int) -> None:
        name = signal.Signals(sig).name
        if self.signal is None:
            self.signal = signal.Signals(sig)
            self.asked.set()
            if self._sleeping is not None:
                _resolve(self._sleeping)
            self._say(f"{name}: stopping the run (send it again to hurry)")
        elif not self.hurry.is_set():
            self.hurry.set()
            self._say(f"{name} again: hurrying the shutdown")

    def _say(self, line: str) -> None:
        if self.tell is not None:
            self.tell(line)

    async def pause(self, seconds: float) -> None:
        """Sleep `seconds`, or less when a signal asks the run to stop. The sleep is
        `asyncio.sleep`'s own (one future and one timer), so that on the virtual clock the
        swarm's events keep their order; a signal resolves the future at once."""
        if self.asked.is_set():
            return
        if seconds <= 0:
            await asyncio.sleep(0)
            return
        loop = asyncio.get_running_loop()
        self._sleeping = wake = loop.create_future()
        timer = loop.call_later(seconds, _resolve, wake)
        try:
            await wake
        finally:
            timer.cancel()
            self._sleeping = None


def _resolve(future: asyncio.Future) -> None:
    if not future.done():
        future.set_result(None)
