"""How late a process's event loop wakes: on the wall clock a robot moves when its loop wakes,
and a loop woken more than half a tick late no longer keeps the plan's timing (the planner
reserved each cell for the tick the plan has the robot there). A machine that cannot keep
up with the swarm says so in the report instead of passing its late moves off as the
protocol's (`LoopLag` records; `sample` is the asyncio shell)."""
from __future__ import annotations

import asyncio
from dataclasses import dataclass

PERIOD_S = 0.05  # how often the loop is sampled
LATE_SHARE = 0.01  # more of the samples late than this: the machine did not keep up


@dataclass
class LoopLag:
    """Wake-ups of one loop: how many, how many later than `late_s`, the latest."""

    late_s: float
    samples: int = 0
    late: int = 0
    worst_s: float = 0.0

    @classmethod
    def of_swarm(cls, time_unit: float, max_speed: int) -> LoopLag:
        """Late: by more than half a tick (a tick is the fastest robot's move)."""
        return cls(late_s=0.5 * time_unit / max_speed)

    def record(self, lag_s: float) -> None:
        self.samples += 1
        self.late += lag_s > self.late_s
        self.worst_s = max(self.worst_s, lag_s)

    def as_list(self) -> list:
        """As a summary carries it: [late_s, samples, late, worst_s]."""
        return [self.late_s, self.samples, self.late, self.worst_s]


def combined(lags: list[list]) -> dict | None:
    """The report's figure from the processes' summaries ([late_s, samples, late, worst_s]
    each): samples and late wake-ups summed, the worst of them; None without samples."""
    lags = [x for x in lags if x and x[1]]
    if not lags:
        return None
    samples, late = int(sum(x[1] for x in lags)), int(sum(x[2] for x in lags))
    return {"late_s": max(x[0] for x in lags), "samples": samples, "late": late,
            "late_share": round(late / samples, 4), "worst_s": round(max(x[3] for x in lags), 3),
            "kept_up": late / samples <= LATE_SHARE}


async def sample(lag: LoopLag, period: float = PERIOD_S) -> None:
    """Record how late each wake-up of the running loop comes, until cancelled."""
    loop = asyncio.get_running_loop()
    while True:
        due = loop.time() + period
        await asyncio.sleep(period)
        lag.record(max(0.0, loop.time() - due))
