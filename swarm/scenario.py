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

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from gcbha.scenarios.jsonio import InputFileError, read_text
from gcbha.transport.faults import Delay, FaultConfigError, FaultModel


MAX_TOML_BYTES = 1 << 20  # a fault scenario is a few tables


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
    if not path.exists():
        raise ScenarioError(f"{spec}: no such file or built-in scenario; built-in scenarios: "
                            f"{', '.join(builtin_names())}")
    try:
        data = tomllib.loads(read_text(path, max_bytes=MAX_TOML_BYTES))
    except InputFileError as exc:
        raise ScenarioError(str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not TOML: {exc}") from None
    return scenario_from_dict(data, agent_ids, rng, str(path))


MAX_DELAY = 60.0  # time units: a link slower than this is a cut, not a delay
MAX_TIME = 1e9  # time units: crash and restart times beyond are nonsense


def _time(value: Any, where: str, positive: bool = False) -> float:
    """A finite time in time units (> 0 with `positive`, else >= 0); bools are not times."""
    if type(value) not in (int, float) or not math.isfinite(value) or value < 0 \
            or (positive and value == 0) or value > MAX_TIME:
        raise ScenarioError(f"{where}: expected a {'positive' if positive else 'non-negative'}"
                            f" finite time in time units, got {value!r}")
    return float(value)


def _partitions(parts: Any, agent_ids: list[int], where: str) -> list[dict]:
    if not isinstance(parts, list):
        raise ScenarioError(f"{where}: expected a list of tables ([[link.partitions]])")
    out = []
    known = {str(i) for i in agent_ids}
    for n, p in enumerate(parts):
        at = f"{where}[{n}]"
        if not isinstance(p, dict):
            raise ScenarioError(f"{at}: expected a table, got {p!r}")
        p = dict(p)
        groups = p.get("groups")
        if groups == "halves":
            half = len(agent_ids) // 2
            p["groups"] = [[str(i) for i in agent_ids[:half]], [str(i) for i in agent_ids[half:]]]
        elif isinstance(groups, list) and all(isinstance(g, list) for g in groups):
            if any(type(x) is not int for g in groups for x in g):
                raise ScenarioError(f"{at}.groups: robot ids are integers")
            p["groups"] = [[str(x) for x in g] for g in groups]
            bad = [x for g in p["groups"] for x in g if x not in known]
            if bad:
                raise ScenarioError(f"{at}.groups: no robot {bad[0]}")
        else:
            raise ScenarioError(f"{at}.groups: a list of lists of robot ids, or \"halves\"")
        out.append(p)
    return out


def scenario_from_dict(data: dict, agent_ids: list[int], rng: np.random.Generator,
                       source: str = "scenario") -> Scenario:
    """A scenario from its parsed TOML; every field is checked, and every error is one line
    naming `source` and the field."""
    extra = set(data) - {"name", "expect", "link", "crash"}
    if extra:
        raise ScenarioError(f"{source}: {sorted(extra)[0]}: unknown field")
    for key in ("name", "expect"):
        if key in data and type(data[key]) is not str:
            raise ScenarioError(f"{source}: {key}: expected a string, got {data[key]!r}")
    link = data.get("link", {})
    if not isinstance(link, dict):
        raise ScenarioError(f"{source}: link: expected a table ([link]), got {link!r}")
    link = dict(link)
    if "partitions" in link:
        link["partitions"] = _partitions(link["partitions"], agent_ids,
                                         f"{source}: link.partitions")
    try:
        model = FaultModel.from_dict(link)
    except FaultConfigError as exc:
        raise ScenarioError(f"{source}: link.{exc}") from None
    for name, d in (("delay", model.delay), ("reorder_delay", model.reorder_delay)):
        worst = d.a if d.dist in ("fixed", "exponential") else \
            d.b if d.dist == "uniform" else d.a + 3 * d.b if d.dist == "normal" else d.a
        if worst > MAX_DELAY:
            raise ScenarioError(f"{source}: link.{name}: at most {MAX_DELAY:g} time units "
                                f"({MAX_DELAY * 1000:g} in delay_ms)")
    crashes = data.get("crash", [])
    if not isinstance(crashes, list):
        raise ScenarioError(f"{source}: crash: expected a list of tables ([[crash]]), "
                            f"got {crashes!r}")
    out = []
    for n, c in enumerate(crashes):
        where = f"{source}: crash[{n}]"
        if not isinstance(c, dict):
            raise ScenarioError(f"{where}: expected a table, got {c!r}")
        unknown = set(c) - {"at", "ids", "count", "restart_after"}
        if unknown:
            raise ScenarioError(f"{where}.{sorted(unknown)[0]}: unknown field")
        if "at" not in c:
            raise ScenarioError(f"{where}.at: required (time units after the start)")
        at = _time(c["at"], f"{where}.at")
        if "ids" in c and "count" in c:
            raise ScenarioError(f"{where}: give ids or count, not both")
        if "ids" in c:
            ids = c["ids"]
            if not isinstance(ids, list) or not ids or any(type(i) is not int for i in ids):
                raise ScenarioError(f"{where}.ids: expected a list of robot ids (integers), "
                                    f"got {ids!r}")
            bad = [i for i in ids if i not in agent_ids]
            if bad:
                raise ScenarioError(f"{where}.ids: no robot {bad[0]}")
            chosen = tuple(sorted(set(ids)))
        elif "count" in c:
            count = c["count"]
            if type(count) is not int or not 0 < count <= len(agent_ids):
                raise ScenarioError(f"{where}.count: expected an integer in 1..{len(agent_ids)}"
                                    f", got {count!r}")
            chosen = tuple(sorted(int(i) for i in rng.choice(agent_ids, count, replace=False)))
        else:
            raise ScenarioError(f"{where}: needs ids = [...] or count = N")
        restart = c.get("restart_after")
        if restart is not None:
            restart = _time(restart, f"{where}.restart_after", positive=True)
        out.append(Crash(at, chosen, restart))
    return Scenario(data.get("name", Path(source).stem), data.get("expect", Scenario.expect),
                    link, out)
