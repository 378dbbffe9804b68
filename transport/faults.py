"""A seeded fault model shared by the memory bus (applied per link at send) and the Zenoh
transport (applied at receive).

Loaded from a plain dict (a parsed ``scenarios/faults/*.toml``). Times are seconds of the
swarm clock: loop time since the bus was created on the memory bus, wall seconds since the
swarm's ``epoch`` over Zenoh. Fields (all optional)::

    loss = 0.3                     # probability a copy is lost
    delay = [0.02, 0.2]            # seconds: number (fixed), [low, high] (uniform),
                                   # or {dist = "fixed"|"uniform"|"exponential"|"normal"|
                                   #     "lognormal", value | low, high | mean | mean, std | median, sigma}
    delay_ms = [20, 200]           # the same in milliseconds (not both)
    duplicate = 0.05               # probability a copy is delivered twice
    reorder = 0.1                  # fraction of copies given an extra delay ...
    reorder_delay = [0.0, 0.5]     # ... drawn from this (default uniform 0..0.5 s)
    radio = "range:25,shelves"     # who hears whom (transport/radio.py; default "full")
    requests = false               # also apply loss/delay to request/reply
    [[partitions]]                 # members in different groups cannot hear each other
    start = 5.0                    # between start (inclusive) and end (exclusive)
    end = 20.0
    groups = [[0, 1, 2], [3, 4]]   # endpoint names (ints are compared as str)

An endpoint in no group of a partition hears and is heard by everyone; an endpoint whose
position is unknown is never out of range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .radio import Radio, RadioError, Reach, SightFn

KNOWN_FIELDS = frozenset(
    {"loss", "delay", "delay_ms", "duplicate", "reorder", "reorder_delay", "radio",
     "requests", "partitions"}
)


class FaultConfigError(ValueError):
    """A fault description is invalid; the message is one line naming the field."""


def _num(d: Mapping[str, Any], key: str, where: str, *, lo: float = 0.0,
         hi: float = math.inf) -> float:
    value = d[key]
    if type(value) not in (int, float) or not math.isfinite(value) or not lo <= value <= hi:
        raise FaultConfigError(f"{where}{key}: expected a number in [{lo}, {hi}], got {value!r}")
    return float(value)


def _val(value: Any, where: str) -> float:
    if type(value) not in (int, float) or not math.isfinite(value) or value < 0:
        raise FaultConfigError(f"{where}: expected a number >= 0, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Delay:
    """A delay distribution in seconds; ``sample`` never returns a negative value."""

    dist: str = "fixed"
    a: float = 0.0
    b: float = 0.0

    DISTS = ("fixed", "uniform", "exponential", "normal", "lognormal")

    def sample(self, rng: np.random.Generator) -> float:
        if self.dist == "fixed":
            return self.a
        if self.dist == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.dist == "exponential":
            return float(rng.exponential(self.a))
        if self.dist == "normal":
            return max(0.0, float(rng.normal(self.a, self.b)))
        return float(rng.lognormal(math.log(self.a), self.b)) if self.a > 0 else 0.0

    @property
    def is_zero(self) -> bool:
        return self.dist == "fixed" and self.a == 0.0

    @classmethod
    def parse(cls, value: Any, where: str, scale: float = 1.0) -> Delay:
        """Parse a number, a ``[low, high]`` pair, or a ``{dist = ...}`` table."""
        if type(value) in (int, float):
            return cls("fixed", _val(value, where) * scale)
        if isinstance(value, (list, tuple)):
            if len(value) != 2:
                raise FaultConfigError(f"{where}: expected [low, high], got {value!r}")
            lo, hi = (_val(x, where) * scale for x in value)
            if lo > hi:
                raise FaultConfigError(f"{where}: low {lo} > high {hi}")
            return cls("uniform", lo, hi)
        if isinstance(value, Mapping):
            dist = value.get("dist", "fixed")
            if dist not in cls.DISTS:
                raise FaultConfigError(f"{where}.dist: one of {', '.join(cls.DISTS)}, got {dist!r}")
            need = {"fixed": ("value",), "uniform": ("low", "high"), "exponential": ("mean",),
                    "normal": ("mean", "std"), "lognormal": ("median", "sigma")}[dist]
            extra = set(value) - set(need) - {"dist"}
            if extra:
                raise FaultConfigError(f"{where}.{sorted(extra)[0]}: unknown for dist {dist!r}")
            for k in need:
                if k not in value:
                    raise FaultConfigError(f"{where}.{k}: required for dist {dist!r}")
            nums = [_num(value, k, f"{where}.") for k in need]
            scaled = [n * scale for n in nums]
            if dist == "lognormal":
                scaled[1] = nums[1]  # sigma is unitless
            nums = scaled
            if dist == "uniform" and nums[0] > nums[1]:
                raise FaultConfigError(f"{where}: low {nums[0]} > high {nums[1]}")
            return cls(dist, nums[0], nums[1] if len(nums) > 1 else 0.0)
        raise FaultConfigError(f"{where}: expected a number, [low, high] or a table, got {value!r}")


@dataclass(frozen=True)
class Partition:
    """Between ``start`` and ``end``, members of different groups cannot hear each other."""

    start: float
    end: float
    groups: tuple[frozenset[str], ...]

    def separates(self, a: str, b: str, t: float) -> bool:
        if not self.start <= t < self.end:
            return False
        ga = next((i for i, g in enumerate(self.groups) if a in g), None)
        gb = next((i for i, g in enumerate(self.groups) if b in g), None)
        return ga is not None and gb is not None and ga != gb

    @classmethod
    def parse(cls, d: Any, where: str) -> Partition:
        if not isinstance(d, Mapping):
            raise FaultConfigError(f"{where}: expected a table with start, end, groups")
        for k in ("start", "end", "groups"):
            if k not in d:
                raise FaultConfigError(f"{where}.{k}: required")
        extra = set(d) - {"start", "end", "groups"}
        if extra:
            raise FaultConfigError(f"{where}.{sorted(extra)[0]}: unknown field")
        start, end = _num(d, "start", f"{where}."), _num(d, "end", f"{where}.")
        if end < start:
            raise FaultConfigError(f"{where}.end: {end} is before start {start}")
        groups = d["groups"]
        if not isinstance(groups, (list, tuple)) or len(groups) < 2 or not all(
            isinstance(g, (list, tuple)) for g in groups
        ):
            raise FaultConfigError(f"{where}.groups: expected at least two lists of members")
        sets = []
        seen: set[str] = set()
        for i, g in enumerate(groups):
            names = set()
            for m in g:
                if type(m) not in (int, str):
                    raise FaultConfigError(f"{where}.groups[{i}]: members are ints or strs, got {m!r}")
                names.add(str(m))
            if names & seen:
                raise FaultConfigError(f"{where}.groups[{i}]: {sorted(names & seen)[0]} is in two groups")
            seen |= names
            sets.append(frozenset(names))
        return cls(start, end, tuple(sets))


@dataclass(frozen=True)
class Verdict:
    """What happens to one copy: delivered after each delay in ``delays``, or dropped."""

    delays: tuple[float, ...] = ()
    reason: str = ""  # "loss", "partition", "range" when dropped

    @property
    def dropped(self) -> bool:
        return not self.delays


@dataclass(frozen=True)
class FaultModel:
    """Seeded link faults. ``decide`` consumes random numbers in a fixed order per call, so
    the same seed and the same sequence of calls give the same verdicts."""

    loss: float = 0.0
    delay: Delay = field(default_factory=Delay)
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_delay: Delay = field(default_factory=lambda: Delay("uniform", 0.0, 0.5))
    radio: Radio = field(default_factory=Radio)
    requests: bool = False
    partitions: tuple[Partition, ...] = ()

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, *, strict: bool = True) -> FaultModel:
        """Build from a parsed TOML table. ``strict=False`` ignores unknown keys (so a whole
        scenario file with ``name``/``expected``/crash entries can be passed as is)."""
        if d is None:
            return cls()
        if not isinstance(d, Mapping):
            raise FaultConfigError(f"faults: expected a table, got {type(d).__name__}")
        unknown = set(d) - KNOWN_FIELDS
        if strict and unknown:
            raise FaultConfigError(f"{sorted(unknown)[0]}: unknown fault field")
        kw: dict[str, Any] = {}
        for k in ("loss", "duplicate", "reorder"):
            if k in d:
                kw[k] = _num(d, k, "", hi=1.0)
        if "delay" in d and "delay_ms" in d:
            raise FaultConfigError("delay_ms: give delay (s) or delay_ms, not both")
        if "delay" in d:
            kw["delay"] = Delay.parse(d["delay"], "delay")
        if "delay_ms" in d:
            kw["delay"] = Delay.parse(d["delay_ms"], "delay_ms", scale=1e-3)
        if "reorder_delay" in d:
            kw["reorder_delay"] = Delay.parse(d["reorder_delay"], "reorder_delay")
        if "radio" in d:
            try:
                kw["radio"] = Radio.parse(d["radio"])
            except RadioError as exc:
                raise FaultConfigError(f"radio: {exc}") from None
        if "requests" in d:
            if type(d["requests"]) is not bool:
                raise FaultConfigError(f"requests: expected true or false, got {d['requests']!r}")
            kw["requests"] = d["requests"]
        if "partitions" in d:
            parts = d["partitions"]
            if not isinstance(parts, (list, tuple)):
                raise FaultConfigError("partitions: expected a list of tables")
            kw["partitions"] = tuple(
                Partition.parse(p, f"partitions[{i}]") for i, p in enumerate(parts)
            )
        return cls(**kw)

    @property
    def is_clean(self) -> bool:
        return (self.loss == 0 and self.delay.is_zero and self.duplicate == 0
                and self.reorder == 0 and self.radio.full and not self.partitions)

    @property
    def radio_only(self) -> bool:
        """Nothing but a radio's range: the fate of a copy is where its ends stand."""
        return not self.radio.full and FaultModel(radio=self.radio) == self

    def partitioned(self, src: str | None, dst: str, t: float) -> bool:
        """Whether a partition separates ``src`` from ``dst`` at time ``t``."""
        return src is not None and any(p.separates(src, dst, t) for p in self.partitions)

    def decide(self, src: str | None, dst: str, t: float, rng: np.random.Generator,
               in_range: bool = True) -> Verdict:
        """Decide the fate of one copy from ``src`` to ``dst`` sent at time ``t``
        (``in_range``: whether the radio carries it, `Reach`)."""
        if self.partitioned(src, dst, t):
            return Verdict((), "partition")
        if not in_range:
            return Verdict((), "range")
        if self.loss and rng.random() < self.loss:
            return Verdict((), "loss")
        copies = 2 if self.duplicate and rng.random() < self.duplicate else 1
        delays = []
        for _ in range(copies):
            d = self.delay.sample(rng)
            if self.reorder and rng.random() < self.reorder:
                d += self.reorder_delay.sample(rng)
            delays.append(d)
        return Verdict(tuple(delays))


# a dropped copy's reason -> the `TransportStats` counter it is counted in
DROP_COUNTERS = {"loss": "lost", "partition": "partitioned", "range": "out_of_range"}


@dataclass
class LinkFaults:
    """One transport's fault injection: its `FaultModel`, the seeded generator its draws
    come from, and the radio's reach over the map (`sight`: see `Reach`). Both transports
    ask it alike: the memory bus of each link when a message is sent (one generator for the
    bus), Zenoh of each copy when it is received (one generator per endpoint); times are the
    caller's, seconds of the swarm clock, and whether the radio carries a copy is the
    caller's to tell (`reach`), from where it knows the two ends stand."""

    model: FaultModel = field(default_factory=FaultModel)
    rng: np.random.Generator | None = None
    sight: SightFn | None = None
    reach: Reach = field(init=False)

    def __post_init__(self) -> None:
        if not self.model.is_clean and self.rng is None:
            raise ValueError("rng: a numpy Generator is required when faults are set")
        self.reach = Reach(self.model.radio, self.sight)

    @classmethod
    def of(cls, faults: FaultModel | Mapping[str, Any] | None,
           rng: np.random.Generator | None, sight: SightFn | None = None) -> LinkFaults:
        """From a `FaultModel` or a table for `FaultModel.from_dict`."""
        model = faults if isinstance(faults, FaultModel) else FaultModel.from_dict(faults)
        return cls(model, rng, sight)

    @property
    def clean(self) -> bool:
        return self.model.is_clean

    def message(self, src: str | None, dst: str, t: float, *stats: Any,
                in_range: bool = True) -> Verdict:
        """The fate of one message from `src` to `dst` at time `t` (`in_range`: the radio
        carries it); a drop and the extra copies of a duplicate are counted in each of
        `stats` (`TransportStats`)."""
        if self.model.is_clean:
            return Verdict((0.0,))
        verdict = self.model.decide(src, dst, t, self.rng, in_range)
        if verdict.dropped:
            counter = DROP_COUNTERS[verdict.reason]
            for s in stats:
                setattr(s, counter, getattr(s, counter) + 1)
        else:
            for s in stats:
                s.duplicated += len(verdict.delays) - 1
        return verdict

    def request(self, src: str | None, dst: str, t: float) -> float | None:
        """The delay of a request (or its reply) from `src` to `dst` at time `t`, None when
        it is lost: faults reach requests only when the model says so (`requests`), and
        only the first copy of one is delivered. The radio does not: requests go to
        services, which stand nowhere on the map."""
        if self.model.is_clean or not self.model.requests:
            return 0.0
        verdict = self.model.decide(src, dst, t, self.rng)
        return None if verdict.dropped else verdict.delays[0]
