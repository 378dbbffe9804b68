"""Fault scenarios (`scenarios/faults/*.toml`): link faults for the transport, robot faults
(crashes, restarts) for the launcher, and the outcome the scenario promises.

```toml
name = "crash-3"
expect = "..."                 # the outcome a run must show (checked by the tests)
[link]                         # passed to gcbha.transport.faults.FaultModel
loss = 0.3
delay_ms = [20, 200]
[[link.partitions]]
start = 3.0
end = 9.0
groups = "halves"              # or explicit [[0, 1], [2, 3]]: "halves" splits the fleet by id
[[crash]]
at = 2.0                       # time units after the start
count = 3                      # robots chosen by the run's seed, or ids = [1, 4]
restart_after = 4.0            # optional: they come back under a new incarnation
```
"""
from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from gcbha.transport.faults import Delay, FaultModel


class ScenarioError(ValueError):
    """A scenario file that cannot be used; one line naming the file and field."""


@dataclass(frozen=True)
class Crash:
    at: float
    ids: tuple[int, ...]
    restart_after: float | None = None


@dataclass
class Scenario:
    name: str = "clean"
    expect: str = "all live robots agree and every task is delivered, missed or open with a reason"
    link: dict[str, Any] = field(default_factory=dict)
    crashes: list[Crash] = field(default_factory=list)


def link_faults(link: Mapping[str, Any] | None, time_unit: float) -> FaultModel:
    """A scenario's link faults on the loop's clock: the one conversion from the swarm's
    clock (delays in thousandths of a time unit, `delay_ms`; partitions in time units) to
    loop seconds, `time_unit` per time unit, the same in one process and over Zenoh."""
    model = FaultModel.from_dict(dict(link) if link else None)

    def scale(d: Delay) -> Delay:
        return replace(d, a=d.a * time_unit, b=d.b if d.dist == "lognormal" else d.b * time_unit)

    return replace(model, delay=scale(model.delay), reorder_delay=scale(model.reorder_delay),
                   partitions=tuple(replace(p, start=p.start * time_unit, end=p.end * time_unit)
                                    for p in model.partitions))


def builtin_path(name: str) -> Path:
    return Path(str(resources.files("gcbha.scenarios") / "faults" / f"{name}.toml"))


def builtin_names() -> list[str]:
    folder = Path(str(resources.files("gcbha.scenarios") / "faults"))
    return sorted(p.stem for p in folder.glob("*.toml"))


def load_scenario(spec: str | Path, agent_ids: list[int], rng: np.random.Generator) -> Scenario:
    """`spec` is a file, or the name of a built-in scenario (`lossy-30`, ...)."""
    path = Path(spec)
    if not path.exists() and builtin_path(str(spec)).exists():
        path = builtin_path(str(spec))
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ScenarioError(f"{spec}: cannot read: {exc.strerror}; built-in scenarios: "
                            f"{', '.join(builtin_names())}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not TOML: {exc}") from None
    return scenario_from_dict(data, agent_ids, rng, str(path))


def scenario_from_dict(data: dict, agent_ids: list[int], rng: np.random.Generator,
                       source: str = "scenario") -> Scenario:
    known = {"name", "expect", "link", "crash"}
    extra = set(data) - known
    if extra:
        raise ScenarioError(f"{source}: {sorted(extra)[0]}: unknown field")
    link = dict(data.get("link", {}))
    parts = []
    for n, p in enumerate(link.get("partitions", [])):
        p = dict(p)
        if p.get("groups") == "halves":
            half = len(agent_ids) // 2
            p["groups"] = [[str(i) for i in agent_ids[:half]], [str(i) for i in agent_ids[half:]]]
        elif not isinstance(p.get("groups"), list):
            raise ScenarioError(f"{source}: link.partitions[{n}].groups: a list of lists "
                                "or \"halves\"")
        else:
            p["groups"] = [[str(x) for x in g] for g in p["groups"]]
        parts.append(p)
    if parts:
        link["partitions"] = parts
    crashes = []
    for n, c in enumerate(data.get("crash", [])):
        where = f"{source}: crash[{n}]"
        if not isinstance(c.get("at"), (int, float)) or c["at"] < 0:
            raise ScenarioError(f"{where}.at: a time >= 0 is required")
        if "ids" in c:
            ids = tuple(int(i) for i in c["ids"])
            bad = [i for i in ids if i not in agent_ids]
            if bad:
                raise ScenarioError(f"{where}.ids: no robot {bad[0]}")
        elif isinstance(c.get("count"), int) and 0 < c["count"] <= len(agent_ids):
            ids = tuple(sorted(int(i) for i in rng.choice(agent_ids, c["count"], replace=False)))
        else:
            raise ScenarioError(f"{where}: needs ids = [...] or 1 <= count <= {len(agent_ids)}")
        restart = c.get("restart_after")
        if restart is not None and (not isinstance(restart, (int, float)) or restart <= 0):
            raise ScenarioError(f"{where}.restart_after: a positive time")
        crashes.append(Crash(float(c["at"]), ids, None if restart is None else float(restart)))
    return Scenario(str(data.get("name", Path(source).stem)),
                    str(data.get("expect", Scenario.expect)), link, crashes)
