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
    # ids the program gives pieces of decomposed orders (in allocation files): any integer
    # JSON carries exactly
    max_piece_id: int = 2**53 - 1
    max_agents: int = 1_000
    max_tasks: int = 5_000
    # pieces all tasks decompose into together (Alg. 2); grouping (Alg. 3) holds a distance
    # matrix of 2 x pieces squared entries: 5,000 pieces are 800 MB
    max_pieces: int = 5_000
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
                f"and {self.max_cells} cells; speeds 1..{self.max_speed}; sizes "
                f"1..{self.max_size}; capacities and requests positive, at most "
                f"{_e(self.max_capacity)} and {_e(self.max_request)}; times "
                f"0..{_e(self.max_time)}; values 0..{_e(self.max_value)}; names up to "
                f"{self.max_text} characters; every number finite")


def _e(x: float) -> str:
    return f"{x:g}".replace("e+0", "e").replace("e+", "e")


LIMITS = Limits()
