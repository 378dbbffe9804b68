"""Record and replay over Zenoh with a raw session: what one run said (a signed `stop`,
deliveries, states) replayed into the next run with the same key is foreign; deliveries a
key holder forges for the current run are not believed without executed moves."""
from __future__ import annotations

import asyncio
import time

import msgpack
import numpy as np
import pytest
import zenoh

from gcbha.swarm.protocol import PROTOCOL
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.warehouse import Layout
from gcbha.swarm.options import SwarmOptions, ZenohOptions
from gcbha.swarm.report import build_report
from gcbha.swarm.run import real_tasks
from gcbha.swarm.scenario import Scenario
from gcbha.swarm.zenoh_fleet import run_zenoh_swarm
from gcbha.transport.messages import Sender
from gcbha.transport.zenoh import start_router, zenoh_config

pytestmark = pytest.mark.zenoh

LAYOUT = Layout(x0=4, y0=2, l=6, w=9, h=4, thickness=1, columns=3, rows=4, width=32, height=18)
KEY = "zenoh-trust-test-key"


def setup(tmp_path, name, ep):
    inst = generate_instance(np.random.default_rng(1), 6, 8, layout=LAYOUT)
    opts = SwarmOptions(seed=1, time_unit=0.05, swarm_key=KEY)
    z = ZenohOptions(run_dir=str(tmp_path / name), startup_timeout=60.0, agents_per_process=1,
                     router=ep)
    return inst, opts, z


def raw_session(ep):
    return zenoh.open(zenoh_config("client", connect=[ep]))


def no_deaths_and_all_live(report, n):
    assert report["deaths"] == [], report["deaths"]
    assert len(report["final_views"]) == n  # a replayed stop stopped nobody
    views = report["final_views"]
    assert all(v["winners"] == views[0]["winners"] for v in views)


async def test_a_run_recorded_and_replayed_into_the_next_is_foreign_and_stops_nobody(tmp_path):
    """Every `stop`, state and delivery of one run, replayed into the next (same key) for
    its whole length: they count as another run's, and the second run ends with no death,
    every robot live and agreeing, every process exiting 0."""
    router, ep = start_router()
    tape: list[tuple[str, bytes]] = []
    session = await asyncio.to_thread(raw_session, ep)
    try:
        sub = session.declare_subscriber(
            "gcbha/gcbha/**", lambda s: tape.append((str(s.key_expr), s.payload.to_bytes())))
        inst, opts, z = setup(tmp_path, "a", ep)
        await run_zenoh_swarm(inst, opts, Scenario(), z)
        sub.undeclare()
        stops = [(k, p) for k, p in tape if k.endswith("/stop")]
        others = [(k, p) for k, p in tape if k.rsplit("/", 1)[1] in ("delivery", "state")]
        assert stops and others
        inst, opts, z = setup(tmp_path, "b", ep)
        run = asyncio.create_task(run_zenoh_swarm(inst, opts, Scenario(), z))
        deadline = time.monotonic() + 120
        while not run.done() and time.monotonic() < deadline:
            for k, p in stops + others[-200:]:
                session.put(k, p)
            await asyncio.sleep(0.5)
        facts, extra = await asyncio.wait_for(run, 120)
    finally:
        await asyncio.to_thread(session.close)
        router.close()
    report = build_report(inst, facts, "gcbha", "replay")
    no_deaths_and_all_live(report, 6)
    assert report["stats"]["dropped"].get("foreign_run", 0) > 0
    assert all(p.popen.returncode == 0 for p in extra["processes"])


async def test_deliveries_forged_by_a_key_holder_are_not_believed(tmp_path):
    """The intruder holds the key and reads the run id off the wire; it claims every piece
    for robot 0. The report counts only what robots' executed moves carried."""
    router, ep = start_router()
    session = await asyncio.to_thread(raw_session, ep)
    runs: list[str] = []
    try:
        sub = session.declare_subscriber(
            "gcbha/gcbha/state",
            lambda s: runs.append(msgpack.unpackb(s.payload.to_bytes())["run"]))
        inst, opts, z = setup(tmp_path, "c", ep)
        run = asyncio.create_task(run_zenoh_swarm(inst, opts, Scenario(), z))
        deadline = time.monotonic() + 120
        forged = 0
        while not run.done() and time.monotonic() < deadline:
            if runs:
                sender = Sender("gcbha", 0, 0, KEY, runs[-1], seqs={"delivery": 10**6 + forged},
                                protocol=PROTOCOL)
                for t in real_tasks(inst):
                    session.put("gcbha/gcbha/delivery", sender.encode(
                        "delivery", {"task": t.id, "agent": 0, "t": 3.0, "pickup_t": 1.0}, 3.0))
                    forged += 1
            await asyncio.sleep(0.5)
        facts, _ = await asyncio.wait_for(run, 120)
        sub.undeclare()
    finally:
        await asyncio.to_thread(session.close)
        router.close()
    assert forged
    report = build_report(inst, facts, "gcbha", "forged")
    rejected = sum(v for k, v in report["rejected"].items() if k.startswith("delivery:"))
    assert rejected > 0
    moves = {a["id"]: a["moves"] for a in report["plan"]["agents"]}
    pieces = {t.id: t for t in real_tasks(inst)}
    for e in report["execution"]["delivered"]:  # each counted one was driven there
        cell = pieces[e["piece"]].delivery
        robot = inst.agent(e["agent"])
        assert any(robot.covers((m[4], m[5]), cell) for m in moves[e["agent"]])
