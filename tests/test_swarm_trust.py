"""Attacks on the in-process swarm: forged, unsigned, replayed and foreign messages change
nothing the report says; a delivery counts only when executed moves support it; no robot
dies in silence; nonsense instances are refused before any robot starts."""
from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest

from gcbha.swarm.protocol import PROTOCOL
from gcbha.agents.protocol import LAUNCHER, task_body
from gcbha.scenarios.formats import save_instance
from gcbha.scenarios.generate import generate_instance
from gcbha.swarm.run import real_tasks
from gcbha.transport.messages import Sender

from swarms import run_swarm, small_instance

KEY = "trust-test-key"


def swarm(seed=3, attack=None, key=KEY, agents=6, tasks=10):
    """One in-process run; `attack(fleet)` runs beside it (on the same loop)."""
    r = run_swarm(small_instance(seed, agents, tasks), seed=seed, swarm_key=key, beside=attack)
    return r.inst, r.fleet, r.report


def delivered(report):
    return sorted((e["piece"], e["agent"]) for e in report["execution"]["delivered"])


@pytest.fixture(scope="module")
def clean():
    return swarm()


def forged_deliveries(inst, sender):
    """A delivery claim for every piece, each by robot 0, at time 5."""
    return [sender.encode("delivery", {"task": t.id, "agent": 0, "t": 5.0, "pickup_t": 1.0},
                          5.0) for t in real_tasks(inst)]


def test_unsigned_and_wrongly_signed_deliveries_are_dropped(clean):
    """No key given: the swarm makes one all the same, so forged messages without it are
    dropped before anyone reads them, and the report is the clean run's."""
    async def attack(fleet):
        ep = fleet.bus.endpoint("intruder")
        for key in (None, "wrong"):
            sender = Sender("gcbha", 0, 0, key, fleet.options.run, protocol=PROTOCOL)
            for payload in forged_deliveries(fleet.instance, sender):
                await ep.publish("delivery", payload)
    inst, fleet, report = swarm(key=None, attack=attack)
    _, _, unkeyed_clean = swarm(key=None)
    assert delivered(report) == delivered(unkeyed_clean)
    dropped = report["stats"]["dropped"]
    assert dropped.get("unsigned", 0) > 0 and dropped.get("bad_signature", 0) > 0


def test_signed_deliveries_no_move_supports_are_not_counted(clean):
    """A key holder claims every piece for robot 0: the claims no executed move supports
    are rejected (and counted), whatever the robots came to believe."""
    async def attack(fleet):
        await asyncio.sleep(4.0)
        ep = fleet.bus.endpoint("intruder")
        sender = Sender("gcbha", 0, 0, KEY, fleet.options.run, seqs={"delivery": 10_000},
                        protocol=PROTOCOL)
        for payload in forged_deliveries(fleet.instance, sender):
            await ep.publish("delivery", payload)
    inst, fleet, report = swarm(attack=attack)
    pieces = {t.id: t for t in real_tasks(inst)}
    rejected = report["rejected"]
    assert sum(v for k, v in rejected.items() if k.startswith("delivery:")) > 0
    for e in report["execution"]["delivered"]:  # whatever is counted, its robot drove it
        slot = fleet.slots[e["agent"]]
        ends = [(m[4], m[5]) for a in (*slot.history, slot.actor) for m in a.executed.moves]
        assert any(slot.agent.covers(c, pieces[e["piece"]].delivery) for c in ends)


def test_replays_within_a_run_are_refused_and_change_no_delivery(clean):
    """Every message heard in the first 20 time units is replayed at 30: each is refused
    as a replay, and the run delivers exactly what the clean one did, robot for robot."""
    async def attack(fleet):
        tape = []
        await asyncio.sleep(0)
        tap = fleet.bus.endpoint("tap")
        for topic in ("state", "delivery", "tasks"):
            tap.subscribe(topic, lambda t, p: tape.append((t, p)))
        await asyncio.sleep(20.0)
        await asyncio.sleep(10.0)
        ep = fleet.bus.endpoint("intruder")
        for topic, payload in tape:
            await ep.publish(topic, payload)
    _, _, report = swarm(attack=attack)
    assert delivered(report) == delivered(clean[2])
    assert report["stats"]["dropped"].get("replayed", 0) > 0


def test_messages_of_another_run_are_foreign():
    """Recorded in one run (same key), replayed into another: all foreign."""
    tape = []

    async def record(fleet):
        tap = fleet.bus.endpoint("tap")
        for topic in ("state", "delivery", "tasks"):
            tap.subscribe(topic, lambda t, p: tape.append((t, p)))

    swarm(seed=5, attack=record)
    assert tape

    async def replay(fleet):
        await asyncio.sleep(3.0)
        ep = fleet.bus.endpoint("intruder")
        for topic, payload in tape:
            await ep.publish(topic, payload)
    _, _, report = swarm(seed=3, attack=replay)
    _, _, clean = swarm(seed=3)
    assert delivered(report) == delivered(clean)
    assert report["stats"]["dropped"].get("foreign_run", 0) > 0


def test_orders_come_from_the_launcher_alone():
    """A key holder announcing orders as a robot is ignored: nobody bids on them."""
    async def attack(fleet):
        ep = fleet.bus.endpoint("intruder")
        fake = [task_body(t) for t in generate_instance(np.random.default_rng(99), 2, 4).tasks]
        for t in fake:
            t["id"] += 500
        for src in (0, "planner", "observer"):
            sender = Sender("gcbha", src, 0, KEY, fleet.options.run, protocol=PROTOCOL)
            await ep.publish("tasks", sender.encode("tasks", {"tasks": fake}, 0.5))
    inst, fleet, report = swarm(attack=attack)
    known = {t.id for t in real_tasks(inst)}
    for s in fleet.slots.values():
        assert set(s.actor.member.items.tasks) <= known
    launcher = Sender("gcbha", LAUNCHER, 0, KEY, fleet.options.run, protocol=PROTOCOL)
    assert launcher.src == "launcher"


def _heard_of_deaths() -> tuple[list[str], dict]:
    """A small in-process run: the deaths it told of as they happened, and its report."""
    heard: list[str] = []
    r = run_swarm(small_instance(3, 5, 6), seed=3, notify=heard.append)
    return heard, r.report


def _fail(monkeypatch, cls, name: str, when, exc: Exception) -> None:
    """`cls.name(self, arg)` raises `exc` whenever `when(self, arg)`, else runs as it did."""
    original = getattr(cls, name)

    def failing(self, arg):
        if when(self, arg):
            raise exc
        return original(self, arg)

    monkeypatch.setattr(cls, name, failing)


def test_a_robot_that_dies_of_an_exception_is_reported_at_once(monkeypatch):
    from gcbha.agents.member import SwarmMember

    _fail(monkeypatch, SwarmMember, "step", lambda m, now: m.id == 2 and now > 3.0,
          RuntimeError("boom"))
    heard, report = _heard_of_deaths()
    assert heard == ["robot 2 died: RuntimeError: boom"]
    assert report["deaths"] == heard
    assert [f["robot"] for f in report["faults"] if f["event"] == "died"] == [2]
    assert 2 not in {v["agent"] for v in report["final_views"]}


@pytest.mark.parametrize("field,value", [
    ("id", 10**30), ("id", -3), ("task_id", 10**30), ("speed", 10**6), ("request", 1e12),
])
def test_the_cli_refuses_nonsense_ids_and_sizes_in_one_line(tmp_path, capsys, field, value):
    from gcbha.main import main

    inst = generate_instance(np.random.default_rng(1), 3, 3)
    path = tmp_path / "inst.json"
    save_instance(inst, path)
    doc = json.loads(path.read_text())
    if field == "task_id":
        doc["tasks"][0]["id"] = value
    elif field == "request":
        doc["tasks"][0]["request"] = value
    else:
        doc["agents"][0][field] = value
    doc.pop("fingerprint", None)
    path.write_text(json.dumps(doc))
    code = main(["swarm", "--instance", str(path), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "Traceback" not in err and str(path) in err


def test_a_robot_whose_driving_fails_is_reported_dead_not_left_standing(monkeypatch):
    """Driving runs in a task of its own: an exception there ends the actor, said at once,
    rather than leaving a robot that stands still while its states say it executes."""
    from gcbha.agents.trip import Trip

    _fail(monkeypatch, Trip, "segment", lambda trip, pos: trip.agent.id == 1,
          ValueError("no such point"))
    heard, report = _heard_of_deaths()
    assert heard == ["robot 1 died: ValueError: no such point"]
    assert report["deaths"] == heard
