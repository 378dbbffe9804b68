"""One run as the pictures need it, read from an allocation, a plan or a report file.

Files name tasks by id only; the map, the agents and the time windows come from the instance
(`--instance`, or an `instance` object inside a report). Pieces of decomposed tasks are not in
the instance: their window is their parent's (Alg. 2 keeps it).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcbha.scenarios.formats import (FormatError, check_made_for, fingerprint,
                                     instance_from_dict, load_instance)
from gcbha.scenarios.jsonio import InputFileError, read_json
from gcbha.scenarios.grid import Cell
from gcbha.scenarios.model import Instance

ALLOCATION = "gcbha.allocation/1"
PLAN = "gcbha.plan/1"
REPORT = "gcbha.report/1"

Move = tuple[int, int, int, int, int, int]


class RunFileError(ValueError):
    """A file the pictures cannot use; `str()` is one line `file: field: what is wrong`."""


@dataclass(frozen=True)
class StopView:
    task: int
    parent: int
    kind: str  # pickup | delivery
    pos: Cell
    eta: float | None  # planned (allocation)
    actual: float | None = None  # executed (report), None if never reached or not known


@dataclass
class RunView:
    instance: Instance
    algorithm: str | None = None
    stops: dict[int, list[StopView]] = field(default_factory=dict)
    moves: dict[int, list[Move]] | None = None
    tick: float = 1.0
    missed: dict[int, str] = field(default_factory=dict)  # task id -> reason (report)
    source: str = ""

    def window(self, parent: int) -> tuple[float, float] | None:
        try:
            t = self.instance.task(parent)
        except KeyError:
            return None
        return t.t_start, t.t_end

    @property
    def horizon(self) -> float:
        """The last time anything happens: last planned/actual stop or last move."""
        times = [s.eta or 0.0 for ss in self.stops.values() for s in ss]
        times += [s.actual or 0.0 for ss in self.stops.values() for s in ss]
        if self.moves:
            times += [m[3] * self.tick for ms in self.moves.values() for m in ms]
        return max(times, default=0.0)


def load_run(path: str | Path, instance_path: str | Path | None = None) -> RunView:
    """Read an allocation, plan or report file (format tag decides) with its instance."""
    source = str(path)
    data = _read_json(source)
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt not in (ALLOCATION, PLAN, REPORT):
        raise RunFileError(f"{source}: format: expected one of {ALLOCATION}, {PLAN}, {REPORT}; "
                           f"got {fmt!r}")
    instance = _instance(source, data, instance_path)
    view = RunView(instance=instance, source=source)
    try:
        if fmt == ALLOCATION:
            _read_allocation(view, data)
        elif fmt == PLAN:
            _read_plan(view, data)
        else:
            for key in ("allocation", "plan"):
                if not isinstance(data.get(key), dict):
                    raise RunFileError(f"{source}: {key}: missing or not an object")
            _read_allocation(view, data["allocation"])
            _read_plan(view, data["plan"])
            if isinstance(data.get("execution"), dict):
                _read_execution(view, data["execution"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        if isinstance(exc, RunFileError):
            raise
        raise RunFileError(f"{source}: {fmt}: malformed ({type(exc).__name__}: {exc})") from None
    return view


def view_from_objects(instance: Instance, allocation: dict, plan: dict | None = None,
                      execution: dict | None = None) -> RunView:
    """The same view from in-memory documents (what the experiment pipeline holds)."""
    view = RunView(instance=instance, source="<memory>")
    _read_allocation(view, allocation)
    if plan is not None:
        _read_plan(view, plan)
    if execution is not None:
        _read_execution(view, execution)
    return view


# --- parts -----------------------------------------------------------------------------------
def _read_json(source: str) -> Any:
    try:
        return read_json(source)
    except InputFileError as exc:
        raise RunFileError(str(exc)) from None


def _instance(source: str, data: dict, instance_path: str | Path | None) -> Instance:
    """The instance the file is drawn against: `--instance` (refused when the file says it was
    made for another one) or the one a report holds."""
    try:
        held = (instance_from_dict(data["instance"], f"{source}: instance")
                if isinstance(data.get("instance"), dict) else None)
        if instance_path is not None:
            instance = load_instance(instance_path)
            for doc in (data, data.get("allocation"), data.get("plan")):
                check_made_for(doc, instance, source, str(instance_path))
            if held is not None and fingerprint(held) != fingerprint(instance):
                raise RunFileError(f"{source}: holds instance {fingerprint(held)[:12]}..., not "
                                   f"{instance_path} ({fingerprint(instance)[:12]}...)")
            return instance
        if held is not None:
            return held
    except (FormatError, InputFileError) as exc:
        raise RunFileError(str(exc)) from None
    raise RunFileError(f"{source}: instance: the file does not hold its instance; "
                       "pass --instance INSTANCE")


def _read_allocation(view: RunView, doc: dict) -> None:
    view.algorithm = doc.get("algorithm")
    known = {a.id for a in view.instance.agents}
    for entry in doc["agents"]:
        aid = int(entry["id"])
        if aid not in known:
            raise RunFileError(f"{view.source}: agents: agent {aid} is not in the instance")
        parents = {int(t["id"]): int(t.get("parent", t["id"])) for t in entry.get("tasks", [])}
        view.stops[aid] = [
            StopView(task=int(p["task"]), parent=parents.get(int(p["task"]), int(p["task"])),
                     kind=str(p["kind"]), pos=(int(p["pos"][0]), int(p["pos"][1])),
                     eta=float(p["eta"]) if p.get("eta") is not None else None)
            for p in entry.get("route", [])]


def _read_plan(view: RunView, doc: dict) -> None:
    view.tick = float(doc.get("tick", 1.0 / view.instance.max_speed))
    agents = doc["agents"]
    entries = agents.items() if isinstance(agents, dict) else ((a["id"], a) for a in agents)
    view.moves = {}
    for aid, entry in entries:
        moves = entry["moves"] if isinstance(entry, dict) else entry
        view.moves[int(aid)] = [tuple(int(v) for v in m) for m in moves]  # type: ignore[misc]


def _read_execution(view: RunView, doc: dict) -> None:
    actual: dict[tuple[int, str], float] = {}
    for rec in [*doc.get("delivered", []), *doc.get("missed", [])]:
        task = int(rec["task"])
        for kind in ("pickup", "delivery"):
            if rec.get(kind) is not None:
                actual[(task, kind)] = float(rec[kind])
    for rec in doc.get("missed", []):
        view.missed[int(rec["task"])] = str(rec.get("reason", "missed"))
    for aid, stops in view.stops.items():
        view.stops[aid] = [StopView(s.task, s.parent, s.kind, s.pos, s.eta,
                                    actual.get((s.task, s.kind))) for s in stops]
