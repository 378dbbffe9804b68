"""What an experiment sweeps: (tasks, agents) points, algorithm variants, capacity modes, reps.

Table III fixes the full settings; `--quick` shrinks them so that CI runs the very same code
on sizes that finish in a couple of minutes. A run is identified by its job (point, capacity,
repetition) and its variant; the instance seed is `base seed + repetition`, so every variant
of a job sees the same instance and a job can be re-run alone.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

from gcbha.agents.allocators import AllocConfig

Point = tuple[int, int]  # (tasks, agents), the paper's order

EXP1_POINTS: tuple[Point, ...] = ((20, 10), (50, 10), (50, 20), (100, 20), (100, 50),
                                  (200, 50), (200, 100))
EXP2_POINTS: tuple[Point, ...] = ((50, 20), (100, 20), (200, 20), (50, 50), (100, 50),
                                  (200, 50))
EXP1_QUICK_POINTS: tuple[Point, ...] = ((20, 10), (50, 10))
EXP2_QUICK_POINTS: tuple[Point, ...] = ((8, 4), (12, 4))


@dataclass(frozen=True)
class Variant:
    """One algorithm setting as it appears in tables and legends (e.g. `gcbha-50`)."""

    label: str
    algorithm: str
    request_group: float | None = None

    def config(self, seed: int) -> AllocConfig:
        return AllocConfig(algorithm=self.algorithm, request_group=self.request_group, seed=seed)


EXP1_VARIANTS = (Variant("gcbha-50", "gcbha", 50.0), Variant("gcbha-100", "gcbha", 100.0),
                 Variant("cbga", "cbga"), Variant("ncar", "ncar"))
EXP2_VARIANTS = (Variant("central", "central"), Variant("cbga", "cbga"),
                 Variant("gcbha-50", "gcbha", 50.0), Variant("ta-priority", "ta-priority"))
VARIANTS = {v.label: v for v in (*EXP1_VARIANTS, *EXP2_VARIANTS, Variant("cbba", "cbba"),
                                 Variant("optimal", "optimal"))}


@dataclass(frozen=True)
class Job:
    """One generated instance; every variant of the experiment runs on it."""

    tasks: int
    agents: int
    capacity: bool
    rep: int
    seed: int


@dataclass(frozen=True)
class Spec:
    name: str  # "exp1" | "exp2"
    points: tuple[Point, ...]
    variants: tuple[Variant, ...]
    capacities: tuple[bool, ...] = (True,)
    reps: int = 10
    seed: int = 0
    plan_time_limit: float = 60.0  # seconds per planner call (exp2); then it falls back
    solver: str = "dsfc-hcbs"  # exp2: the lifelong planner's solver for the first legs
    quick: bool = False

    def jobs(self) -> list[Job]:
        return [Job(m, n, cap, rep, self.seed + rep)
                for cap in self.capacities for (m, n) in self.points for rep in range(self.reps)]

    @property
    def runs(self) -> int:
        return len(self.jobs()) * len(self.variants)

    def to_dict(self) -> dict:
        return asdict(self)


CAPACITY_MODES = {"both": (False, True), "on": (True,), "off": (False,)}


def exp1_spec(reps: int | None = None, seed: int = 0, quick: bool = False,
              points: tuple[Point, ...] | None = None,
              variants: tuple[Variant, ...] | None = None, capacity: str = "both") -> Spec:
    """Table III, Experiment 1: allocation only, with and without capacity (or one mode, to
    shard a sweep)."""
    if capacity not in CAPACITY_MODES:
        raise ValueError(f"--capacity: expected one of {', '.join(CAPACITY_MODES)}, "
                         f"got {capacity!r}")
    return Spec("exp1", points or (EXP1_QUICK_POINTS if quick else EXP1_POINTS),
                variants or EXP1_VARIANTS, capacities=CAPACITY_MODES[capacity],
                reps=reps if reps is not None else (1 if quick else 10), seed=seed, quick=quick)


def exp2_spec(reps: int | None = None, seed: int = 0, quick: bool = False,
              points: tuple[Point, ...] | None = None,
              variants: tuple[Variant, ...] | None = None,
              plan_time_limit: float | None = None, solver: str = "dsfc-hcbs") -> Spec:
    """Table III, Experiment 2: allocate, plan every path, execute; capacities on."""
    return Spec("exp2", points or (EXP2_QUICK_POINTS if quick else EXP2_POINTS),
                variants or EXP2_VARIANTS, capacities=(True,),
                reps=reps if reps is not None else (1 if quick else 10), seed=seed,
                plan_time_limit=plan_time_limit or (10.0 if quick else 60.0), solver=solver,
                quick=quick)


def parse_points(text: str) -> tuple[Point, ...]:
    """`"50x20,100x20"` -> ((50, 20), (100, 20)): tasks x agents."""
    out = []
    for part in text.split(","):
        try:
            m, n = part.lower().split("x")
            point = (int(m), int(n))
        except ValueError:
            raise ValueError(f"--points: expected TASKSxAGENTS[,...], got {part!r}") from None
        if point[0] < 0 or point[1] < 1:
            raise ValueError(f"--points: need tasks >= 0 and agents >= 1, got {part!r}")
        out.append(point)
    return tuple(out)


def parse_variants(text: str) -> tuple[Variant, ...]:
    """Labels like `gcbha-50,cbga`; `gcbha-N` for any group size N."""
    out = []
    for label in text.split(","):
        label = label.strip()
        if label in VARIANTS:
            out.append(VARIANTS[label])
            continue
        name, _, group = label.rpartition("-")
        if name == "gcbha":
            try:
                out.append(Variant(label, "gcbha", float(group)))
                continue
            except ValueError:
                pass
        raise ValueError(f"--algorithms: unknown {label!r}; choose from "
                         f"{', '.join(VARIANTS)} or gcbha-N")
    return tuple(out)
