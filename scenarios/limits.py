"""The bounds every input file is held to before any work starts.

Without them a file can ask for work that never ends (a request of 1e12 decomposes into 1e10
pieces; capacities of 0 into infinitely many; a speed of 10**6 makes a tick a millionth of a
time unit) or for ids the rest of the program cannot carry. One object, so that each bound is
stated once and `describe()` can say them all in one line.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Limits:
    max_id: int = 2**31 - 1  # ids and ticks: 0 <= id <= max_id
    max_agents: int = 10_000
    max_tasks: int = 100_000
    max_pieces: int = 20_000  # pieces all tasks decompose into together (Alg. 2)
    max_side: int = 4096  # map width and height
    max_cells: int = 4096 * 1024
    max_speed: int = 64  # cells per time unit
    max_size: int = 16  # footprint side
    max_capacity: float = 1e9
    max_request: float = 1e9
    max_time: float = 1e7  # time units (t_start, t_end, ETAs)
    max_value: float = 1e12
    max_cargo_types: int = 64
    max_text: int = 256  # characters of a name (cargo type, algorithm, ...)

    def describe(self) -> str:
        """All bounds in one line (for the documentation and `--help`)."""
        return (f"ids 0..{self.max_id}; 1..{self.max_agents} agents; at most {self.max_tasks} "
                f"tasks and {self.max_pieces} pieces; maps up to {self.max_side}x{self.max_side} "
                f"({self.max_cells} cells); speeds 1..{self.max_speed}; sizes 1..{self.max_size}; "
                f"capacities and requests positive, at most {self.max_capacity:g} and "
                f"{self.max_request:g}; times 0..{self.max_time:g}; values 0..{self.max_value:g}; "
                f"names up to {self.max_text} characters; every number finite")


LIMITS = Limits()
