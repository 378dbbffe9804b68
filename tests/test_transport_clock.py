"""The virtual-time loop: jumps instead of sleeping, keeps timer order, wakes from threads."""

from __future__ import annotations

import asyncio
import threading
import time

from gcbha.transport.clock import VirtualTimeLoop, run, run_realtime, run_virtual


def test_sleep_an_hour_takes_no_wall_time():
    async def main():
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualTimeLoop)
        t0 = loop.time()
        wall = time.monotonic()
        await asyncio.sleep(3600)
        return loop.time() - t0, time.monotonic() - wall

    virtual, wall = run_virtual(main())
    assert virtual == 3600 and wall < 5


def test_timer_order_is_preserved():
    async def main():
        loop = asyncio.get_running_loop()
        fired = []
        for d in (5.0, 1.0, 3.0, 0.5, 1e6, 2.0):
            loop.call_later(d, lambda d=d: fired.append((d, loop.time())))
        async def sleeper(d):
            await asyncio.sleep(d)
            fired.append((f"task{d}", loop.time()))
        await asyncio.gather(sleeper(2.5), sleeper(0.25), asyncio.sleep(1e6 + 1))
        return fired

    fired = run_virtual(main(), start=100.0)
    assert [f[0] for f in fired] == ["task0.25", 0.5, 1.0, 2.0, "task2.5", 3.0, 5.0, 1e6]
    times = [t for _, t in fired]
    assert times == sorted(times) and times[0] == 100.25 and times[-1] == 100.0 + 1e6


def test_timeouts_use_virtual_time():
    async def main():
        loop = asyncio.get_running_loop()
        try:
            await asyncio.wait_for(loop.create_future(), 30)
        except TimeoutError:
            return loop.time()

    assert run_virtual(main()) == 30


def test_call_soon_threadsafe_wakes_an_idle_loop():
    async def main():
        loop = asyncio.get_running_loop()
        fut = loop.create_future()

        def worker():
            time.sleep(0.1)
            loop.call_soon_threadsafe(fut.set_result, "from thread")

        threading.Thread(target=worker, daemon=True).start()
        return await asyncio.wait_for(fut, None), loop.time()

    assert run_virtual(main()) == ("from thread", 0.0)


def test_thread_result_while_timers_pending():
    async def main():
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        threading.Thread(target=lambda: loop.call_soon_threadsafe(fut.set_result, 1),
                         daemon=True).start()
        sleeper = asyncio.ensure_future(asyncio.sleep(50))
        value = await fut
        await sleeper
        return value, loop.time()

    assert run_virtual(main()) == (1, 50)


def test_same_code_in_real_time():
    """The same coroutine runs on the real loop and on the virtual one; only the virtual one
    tells its time exactly (the real loop's is the machine's, a figure for bench/)."""
    async def main():
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await asyncio.sleep(0.05)
        return type(loop).__name__, loop.time() - t0

    assert run_realtime(main())[0] != "VirtualTimeLoop"
    assert run(main(), virtual=True) == ("VirtualTimeLoop", 0.05)
