"""The multi-process swarm: real robot and planner processes through a real Zenoh router on
loopback (swarm/zenoh_fleet.py, swarm/process.py).

Small worlds (10 robots, 12 tasks on a 32×18 warehouse) and a fast clock (0.05 s per time
unit) keep each run to a few seconds. Every assertion is about behaviour (agreement, nothing
held twice or by the dead, every task accounted for, processes gone), never about timing.
Teardown kills only processes these tests started, by pid.
"""
from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gcbha.swarm.options import SwarmOptions, ZenohOptions
from gcbha.swarm.report import build_report
from gcbha.swarm.run import real_tasks
from gcbha.swarm.scenario import Scenario, scenario_from_dict
from gcbha.swarm.options import DEAD_AFTER_S, wall_dead_after
from gcbha.swarm.outcome import live_robots_agree
from gcbha.swarm.process import ProcessConfig, process_argv
from gcbha.swarm.zenoh_fleet import run_zenoh_swarm
from gcbha.scenarios.formats import save_instance
from gcbha.scenarios.warehouse import Layout
from gcbha.transport import netns
from gcbha.agents.protocol import BID_ROW
from gcbha.swarm.protocol import PROTOCOL
from gcbha.transport.messages import Sender
from gcbha.transport.zenoh import ZenohTransport, free_port, start_router

from swarms import check_run, run_swarm_in_thread, small_instance

pytestmark = pytest.mark.zenoh

LAYOUT = Layout(x0=4, y0=2, l=6, w=9, h=4, thickness=1, columns=3, rows=4, width=32, height=18)
TIME_UNIT = 0.05
KEY = "zenoh-swarm-test-key"
NO_NETNS = netns.unavailable()  # why the network-namespace tests are skipped ("" if not)
NO_LOSS = netns.loss_unavailable()


def instance(seed: int = 1, agents: int = 10, tasks: int = 12):
    return small_instance(seed, agents, tasks, layout=LAYOUT)


def options(seed: int = 1, time_unit: float = TIME_UNIT, **kw) -> SwarmOptions:
    return SwarmOptions(seed=seed, time_unit=time_unit, **kw)


def zopts(tmp_path: Path, **kw) -> ZenohOptions:
    """One robot per process (the default groups robots when they outnumber the cores
    fourfold): these tests kill and restart single robots by their process."""
    kw.setdefault("agents_per_process", 1)
    return ZenohOptions(run_dir=str(tmp_path / "run"), startup_timeout=60.0, **kw)


def check(report: dict, inst) -> None:
    """What every run over processes must show (`check_run`): the live robots agree, no
    live view credits a dead robot with an undelivered item, every piece is delivered,
    missed or open with a reason, and the executed moves never overlap. A piece delivered
    twice is ruled out by the tests that assert it, not here."""
    check_run(report, inst, none_delivered_twice=False)


def exited_cleanly(extra: dict) -> None:
    for p in extra["processes"]:
        if not p.killed:
            assert p.popen.returncode == 0, (p.ids, p.popen.returncode)


@pytest.mark.parametrize("relay, online", [("auto", False), ("on", True), ("off", False)])
def test_process_flags_carry_the_launchers_options(relay, online):
    """What the launcher passes a process (`process_argv`) parses back into its options."""
    import argparse

    from gcbha.swarm.process import add_process_arguments, config_from_args

    opts = SwarmOptions(seed=7, algorithm="cbga", request_group=80.0, quiet=2.0,
                        rebroadcast=0.5, dead_after=4.0, time_unit=0.2, relay=relay,
                        online=online)
    cfg = ProcessConfig(("tcp/127.0.0.1:7447",), "inst.json", options=opts, mode="client")
    p = argparse.ArgumentParser()
    add_process_arguments(p)
    back = config_from_args(p.parse_args(process_argv(cfg)))
    assert back.options == opts and back.mode == "client" and back.router == cfg.router


def test_a_process_command_line_is_its_configs_schema_in_order():
    """`process_argv` writes every flag of `ProcessConfig`'s schema in its order, the
    swarm's options in their place; the swarm key and a scenario name are not passed."""
    opts = SwarmOptions(seed=7, dead_after=4.0, time_unit=0.2, relay="on", online=True,
                        swarm_key="secret")
    cfg = ProcessConfig(("tcp/127.0.0.1:7447", "tcp/10.0.0.1:7447"), "inst.json", options=opts,
                        mode="client", lease_s=2.5, summary_every=1.5, connect_timeout_s=0.0,
                        listen=("tcp/0.0.0.0:0",), liveliness=False, stop_on_eof=True,
                        scenario="lossy-30")
    assert process_argv(cfg, "faults.json") == [
        "--router=tcp/127.0.0.1:7447", "--router=tcp/10.0.0.1:7447", "--instance", "inst.json",
        "--mode", "client", "--lease", "2.5", "--dead-after-s", "0", "--summary-every", "1.5",
        "--connect-timeout", "0.0", "--swarm", "gcbha", "--algorithm", "gcbha", "--seed", "7",
        "--quiet-period", "1.5", "--rebroadcast", "1.0", "--dead-after", "4.0",
        "--time-unit", "0.2", "--relay", "on", "--online", "--faults", "faults.json",
        "--listen=tcp/0.0.0.0:0", "--no-liveliness", "--stop-on-eof"]


def test_robots_are_grouped_into_processes_only_when_they_outnumber_the_cores():
    import argparse
    import math

    from gcbha.swarm.cli import add_zenoh_arguments
    from gcbha.swarm.procs import (PEERS_PER_CORE, PROCESSES_PER_CORE,
                                          auto_agents_per_process, zenoh_mode)

    limit = PROCESSES_PER_CORE * 2
    assert [auto_agents_per_process(n, cores=2) for n in (1, limit, limit + 1)] == [1, 1, 2]
    assert auto_agents_per_process(50, cores=2) == 7  # 8 processes
    assert auto_agents_per_process(50, cores=64) == 1
    for n in range(1, 300):
        k = auto_agents_per_process(n, cores=2)
        assert math.ceil(n / k) <= limit and (k == 1 or math.ceil(n / (k - 1)) > limit)
    peers = PEERS_PER_CORE * 2
    assert [zenoh_mode("auto", n, cores=2) for n in (peers, peers + 1)] == ["peer", "client"]
    assert zenoh_mode("peer", 100, cores=2) == "peer" and zenoh_mode("client", 1) == "client"
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p)
    assert p.parse_args([]).zenoh_mode is None  # auto
    assert p.parse_args([]).agents_per_process is None  # auto
    assert p.parse_args(["--agents-per-process", "auto"]).agents_per_process is None
    assert p.parse_args(["--agents-per-process", "3"]).agents_per_process == 3
    with pytest.raises(SystemExit):
        p.parse_args(["--agents-per-process", "0"])


async def test_ten_processes_hold_what_the_inprocess_swarm_holds_on_the_same_instance(tmp_path):
    """Ten robot processes and the planner: the live robots agree, deliver, deliver nothing
    twice, lose no piece and never overlap, and every process exits cleanly; the in-process
    swarm on the same instance and seed holds the same demands. Their winners are not
    compared: bids depend on when each robot builds its bundle, and wall-clock message
    timing differs from the virtual clock's."""
    inst = instance()
    facts, extra = await run_zenoh_swarm(inst, options(), Scenario(), zopts(tmp_path))
    report = build_report(inst, facts, "gcbha", "clean")
    demands = {"none_delivered_twice": True, "some_delivered": True}
    check_run(report, inst, **demands)
    assert len(report["final_views"]) == 10
    assert report["stats"]["consensus_at"] is not None
    assert report["stats"]["loop_lag"]["samples"] > 0  # (each process sampled its loop)
    assert len(extra["processes"]) == 11  # 10 robots and the planner
    exited_cleanly(extra)
    mem = run_swarm_in_thread(inst, seed=1, time_unit=1.0)
    mem.check(**demands)
    assert mem.report["stats"]["consensus_at"] is not None


async def test_ten_processes_over_a_range_radio_agree_over_hops(tmp_path):
    """Ten robot processes whose radio reaches 10 cells (the fleet's graph connected, five
    hops across): each receiver applies the range to where the sender stood, as its
    publication says; the live robots agree, nothing is delivered twice or lost, no moves
    overlap, and copies out of reach were dropped."""
    from gcbha.transport.radio import Radio, Reach

    inst = instance()
    xy = np.array([a.pos for a in inst.agents], dtype=float)
    assert Reach(Radio(10.0)).diameter(xy) >= 3
    facts, extra = await run_zenoh_swarm(inst, options(), Scenario(link={"radio": "range:10"}),
                                         zopts(tmp_path))
    report = build_report(inst, facts, "gcbha", "radio")
    check_run(report, inst, none_delivered_twice=True, some_delivered=True)
    assert report["stats"]["out_of_range"] > 0 and report["radio"] == "range:10"
    exited_cleanly(extra)


async def test_sigkill_of_two_robots_mid_auction_reauctions_their_tasks(tmp_path):
    inst = instance()
    ids = [a.id for a in inst.agents]
    sc = scenario_from_dict({"name": "kill-2", "crash": [
        {"at": 1.0, "ids": [2]},
        {"at": 1.0, "ids": [7], "restart_after": 3.0},  # comes back with incarnation 1
    ]}, ids, np.random.default_rng(0))
    facts, extra = await run_zenoh_swarm(inst, options(), sc, zopts(tmp_path))
    report = build_report(inst, facts, "gcbha", sc.name)
    check(report, inst)
    crashes = [f for f in report["faults"] if f["event"] == "crash"]
    assert sorted(f["robot"] for f in crashes) == [2, 7]
    assert [(f["robot"], f["inc"]) for f in report["faults"] if f["event"] == "restart"] \
        == [(7, 1)]
    killed = [p for p in extra["processes"] if p.killed]
    assert sorted(p.ids for p in killed) == [(2,), (7,)]
    assert all(p.popen.returncode == -signal.SIGKILL for p in killed)
    live = {v["agent"] for v in report["final_views"]}
    assert 2 not in live and 7 in live and len(live) == 9
    exited_cleanly(extra)


async def test_robots_killed_on_their_way_are_driven_around(tmp_path):
    """SIGKILL of two robot processes while their robots drive: the bodies stay where they
    stopped (the record holds them there to the end), the planner holds them and has the
    robots whose paths crossed them re-plan, and nobody drives over them (`check`)."""
    inst = instance(seed=2)
    ids = [a.id for a in inst.agents]
    sc = scenario_from_dict({"name": "kill-walking", "crash": [{"at": 30.0, "ids": [3, 8]}]},
                            ids, np.random.default_rng(0))
    # (settled robots beat only every third of dead-after, and a token lost after a beat's
    # silence waits that long for evidence: 2 s instead of 10 keeps the verdict, about 0.7 s
    # after the kill, within these short task windows)
    facts, extra = await run_zenoh_swarm(inst, options(seed=2), sc,
                                         zopts(tmp_path, dead_after_s=2.0))
    report = build_report(inst, facts, "gcbha", sc.name)
    check(report, inst)
    assert sorted(f["robot"] for f in report["faults"] if f["event"] == "crash") == [3, 8]
    moved = [a for a in report["plan"]["agents"] if a["id"] in (3, 8) and a["moves"]]
    assert moved, "the killed robots never drove"
    exited_cleanly(extra)


def router_process(port: int) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "gcbha.transport.router", "--port", str(port)],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                         env={**os.environ, "RUST_LOG": "error"})
    assert p.stdout.readline().startswith("tcp/127.0.0.1:")
    return p


async def test_swarm_recovers_from_a_router_restart(tmp_path):
    """The router dies mid-run and comes back on its port: robots (peers) keep their mesh,
    and a robot restarted after the router came back joins through the new router."""
    inst = instance()
    ids = [a.id for a in inst.agents]
    port = free_port()
    routers = [router_process(port)]
    sc = scenario_from_dict({"name": "router-restart", "crash": [
        {"at": 50.0, "ids": [4], "restart_after": 5.0}]}, ids, np.random.default_rng(0))
    try:
        run = asyncio.create_task(run_zenoh_swarm(
            inst, options(), sc, zopts(tmp_path, router=f"tcp/127.0.0.1:{port}")))
        deadline = time.monotonic() + 60
        while not list((tmp_path / "run").glob("robots-*.log")) and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        await asyncio.sleep(4.0)  # the processes have joined and the auction is on
        routers[0].kill()
        routers[0].wait(10)
        await asyncio.sleep(1.0)
        routers.append(router_process(port))
        facts, extra = await asyncio.wait_for(run, 120)
    finally:
        for r in routers:
            if r.poll() is None:
                r.kill()
            r.wait(10)
            r.stdout.close()
    report = build_report(inst, facts, "gcbha", sc.name)
    check(report, inst)
    assert [(f["robot"], f["inc"]) for f in report["faults"] if f["event"] == "restart"] \
        == [(4, 1)]
    assert 4 in {v["agent"] for v in report["final_views"]}
    assert not report["duplicates"]
    assert len(report["final_views"]) == 10
    assert report["execution"]["delivered"]
    exited_cleanly(extra)


async def test_a_foreign_publisher_without_the_key_is_dropped_and_none_of_its_forgeries_holds(
        tmp_path):
    """An intruder on the router claims every task for robot 0 at a huge bid, announces a
    task of its own and tells everyone to stop, all unsigned or signed with a wrong key:
    copies are dropped and counted, nobody stops, nobody wins the forged task, robot 0 does
    not take everything, and the swarm runs to its end holding `check`'s demands."""
    inst = instance()
    router, ep = start_router()
    intruder = None
    try:
        run = asyncio.create_task(run_zenoh_swarm(
            inst, options(swarm_key=KEY), Scenario(), zopts(tmp_path, router=ep)))
        intruder = await ZenohTransport.open("intruder", "gcbha", router=ep)
        items = [t.id for t in real_tasks(inst)]
        forged = {"bids": np.array([(j, 0, 1e9) for j in items], dtype=BID_ROW).tobytes(), "stamps": np.full(len(inst.agents), 1e9).tobytes(),
                  "committed": [[j, 0] for j in items], "delivered": items, "dead": [],
                  "status": "executing"}
        fake_task = {"id": 999, "pickup": [1, 1], "delivery": [2, 2], "t_start": 0.0,
                     "t_end": 1e6, "request": 10.0, "cargo": "general", "value": 1e6,
                     "parent": None}
        senders = [Sender("gcbha", 0, 99, protocol=PROTOCOL),
                   Sender("gcbha", 0, 99, key="wrong", protocol=PROTOCOL)]
        observers = [Sender("gcbha", "launcher", 0, protocol=PROTOCOL),
                     Sender("gcbha", "launcher", 0, "wrong", protocol=PROTOCOL)]
        sent = 0
        # for the whole run (bounded): on a busy machine the robot processes may take
        # longer to come up than any fixed burst would last
        deadline = time.monotonic() + 120
        while not run.done() and time.monotonic() < deadline:
            for s, o in zip(senders, observers):
                await intruder.publish("state", s.encode("state", forged, 0.0))
                await intruder.publish("tasks", o.encode("tasks", {"tasks": [fake_task]}, 0.0))
                await intruder.publish("stop", o.encode("stop", {"reason": "forged"}, 0.0))
                sent += 3
            await asyncio.sleep(0.1)
        facts, extra = await asyncio.wait_for(run, 120)
    finally:
        if intruder is not None:
            await intruder.close()
        router.close()
    report = build_report(inst, facts, "gcbha", "intruder")
    check(report, inst)
    assert len(report["final_views"]) == 10  # the forged stop stopped nobody
    dropped = report["stats"]["dropped"]
    assert dropped.get("unsigned", 0) > 0  # (signed with a wrong key, and of no run:)
    assert dropped.get("bad_signature", 0) + dropped.get("foreign_run", 0) > 0
    assert all("999" not in v["winners"] for v in report["final_views"])
    mine = [w for w in report["final_views"][0]["winners"].values()]
    assert mine.count(0) < len(mine) or len(mine) <= 1  # robot 0 did not take everything
    assert not report["duplicates"]
    assert report["execution"]["delivered"]
    exited_cleanly(extra)


def _descendants(run_dir: Path, launcher: int) -> list[int]:
    """Pids of live processes started for this run (their argv names its run folder)."""
    pids = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            argv = (proc / "cmdline").read_bytes().split(b"\0")
            state = (proc / "stat").read_text().split(") ")[-1].split()[0]
        except OSError:
            continue
        if state != "Z" and int(proc.name) != launcher \
                and any(str(run_dir).encode() in a for a in argv):
            pids.append(int(proc.name))
    return pids


async def test_ctrl_c_stops_every_process_and_still_reports(tmp_path):
    """`gcbha swarm --transport zenoh` interrupted mid-run: every process it started is gone
    (no orphans), it exits with 130, and the report names the tasks left open."""
    inst = instance()
    inst_path, run_dir, report_path = tmp_path / "inst.json", tmp_path / "run", tmp_path / "r.json"
    save_instance(inst, inst_path)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "gcbha.swarm.cli", "swarm", "--transport", "zenoh",
         "--instance", str(inst_path), "--time-unit", str(TIME_UNIT), "--run-dir",
         str(run_dir), "--report", str(report_path), "--quiet", "--agents-per-process", "2"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "RUST_LOG": "error"})
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and launcher.poll() is None:
            logs = [p for p in run_dir.glob("*.log") if p.name != "forkserver.log"]
            if len(logs) == 6 and all("READY" in p.read_text() for p in logs):
                break
            await asyncio.sleep(0.2)
        children = _descendants(run_dir, launcher.pid)
        # 5 processes of 2 robots, the planner, and the fork server the robots came from
        assert len(children) == 7, children
        await asyncio.sleep(1.0)  # mid-run
        launcher.send_signal(signal.SIGINT)
        out, err = launcher.communicate(timeout=60)
        assert launcher.returncode == 130, err
        assert _descendants(run_dir, launcher.pid) == []
        report = json.loads(report_path.read_text())
        assert {"t", "event"} <= set(report["faults"][-1]) and \
            report["faults"][-1]["event"] == "interrupted"
        ex = report["execution"]
        accounted = sorted(e["piece"] for e in ex["delivered"] + ex["missed"] + ex["open"])
        assert accounted == sorted(t.id for t in real_tasks(inst))
        assert ex["open"] and all(e["reason"] for e in ex["open"])
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.communicate(timeout=10)
        for pid in _descendants(run_dir, launcher.pid):  # only processes of this run
            os.kill(pid, signal.SIGKILL)


async def _launch_and_signal(tmp_path: Path, sig: int, second_after: float | None
                             ) -> tuple[subprocess.Popen, float, str, Path, Path]:
    """A 10-robot `gcbha swarm --transport zenoh` (run folder: a temporary one, under its
    own TMPDIR) signalled `sig` mid-run, and again `second_after` seconds later; returns
    the launcher, how long it took to end after the first signal, its stderr, the TMPDIR
    and the report path."""
    inst_path, report_path = tmp_path / "inst.json", tmp_path / "r.json"
    save_instance(instance(), inst_path)
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    launcher = subprocess.Popen(
        [sys.executable, "-m", "gcbha.swarm.cli", "swarm", "--transport", "zenoh",
         "--instance", str(inst_path), "--time-unit", str(TIME_UNIT), "--report",
         str(report_path), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env={**os.environ, "RUST_LOG": "error", "TMPDIR": str(tmpdir)})
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and launcher.poll() is None:
        logs = [p for p in tmpdir.glob("*/*.log") if p.name != "forkserver.log"]
        if len(logs) >= 4 and all("READY" in p.read_text() for p in logs):
            break
        await asyncio.sleep(0.1)
    assert _descendants(tmpdir, launcher.pid), "the run's processes did not start"
    await asyncio.sleep(0.5)  # mid-run
    began = time.monotonic()
    launcher.send_signal(sig)
    if second_after is not None:
        await asyncio.sleep(second_after)
        launcher.send_signal(sig)
    _, err = await asyncio.to_thread(launcher.communicate, timeout=30)
    return launcher, time.monotonic() - began, err, tmpdir, report_path


@pytest.mark.parametrize("sig, second_after, repeat", [
    (signal.SIGINT, 0.3, 3), (signal.SIGTERM, None, 1)])
async def test_signals_stop_a_zenoh_run_at_once_and_leave_nothing(tmp_path, sig, second_after,
                                                                   repeat):
    """Two SIGINTs 0.3 s apart (the second lands in the shutdown and hurries it), or one
    SIGTERM: the run ends (it does not hang) with 128 + the signal, says so in one line, leaves no
    process and no run folder, and its report is marked interrupted with every piece
    delivered, missed or open."""
    for n in range(repeat):
        rep = tmp_path / str(n)
        rep.mkdir()
        launcher, took, err, tmpdir, report_path = None, 0.0, "", rep / "tmp", rep / "r.json"
        try:
            launcher, took, err, tmpdir, report_path = await _launch_and_signal(
                rep, sig, second_after)
            assert launcher.returncode == 128 + sig, err  # (a hang: communicate's timeout)
            assert _descendants(tmpdir, launcher.pid) == []
            assert list(tmpdir.iterdir()) == []  # the run folder is gone
            said = [ln for ln in err.splitlines() if signal.Signals(sig).name in ln]
            assert said and said[0].startswith(f"{signal.Signals(sig).name}: stopping the run")
            report = json.loads(report_path.read_text())
            assert report["interrupted"] == signal.Signals(sig).name
            assert report["faults"][-1]["event"] == "interrupted"
            ex = report["execution"]
            accounted = sorted(e["piece"] for e in ex["delivered"] + ex["missed"] + ex["open"])
            assert accounted == sorted(t.id for t in real_tasks(instance()))
            assert all("stopped by" in e["reason"] for e in ex["open"])
        finally:
            if launcher is not None and launcher.poll() is None:
                launcher.kill()
                launcher.communicate(timeout=10)
            for pid in _descendants(tmpdir, launcher.pid if launcher else 0):
                os.kill(pid, signal.SIGKILL)


# --- a robot behind a real faulty link: its own network namespace (transport/netns.py) ----
NS_ROBOT = 5  # an ordinary small robot (robot 2 is the only one that carries special cargo)
NS_TIME_UNIT = 0.1  # a 2.5 s partition is 25 time units: tasks are left to do after it heals
CUT_AT = 1.0  # time units: mid-auction
CUT_S = 2.5  # beyond the 1 s Zenoh lease (the session drops), short of a death declaration


async def run_with_a_namespaced_robot(tmp_path: Path, *, loss: float = 0.0,
                                      cut_s: float = 0.0) -> tuple[dict, dict, dict]:
    """6 robots and 10 tasks: five spawned by the launcher on loopback (peers), and robot
    `NS_ROBOT` started by hand (`gcbha agent`) inside its own network namespace as a client
    of the router, which also listens on the host side of the namespace's veth link. The
    link loses `loss` of its packets from the start (iptables), or is cut at `CUT_AT` for
    `cut_s` wall seconds and healed. Everything it created is removed, also on failure:
    the robot process (by pid), the router, the namespace with its link and rules."""
    inst = instance(agents=6, tasks=10)
    opts = options(time_unit=NS_TIME_UNIT, swarm_key=KEY)  # (the hand-started robot's too)
    inst_path = tmp_path / "inst.json"
    save_instance(inst, inst_path)
    netns.remove_stale()  # what a killed earlier run may have left
    link = netns.Link(index=netns.free_index(start=os.getpid() % 200))
    router = robot = logf = partition = None
    facts = extra = None
    seen = {"dropped": 0}
    try:
        link.create()
        port = free_port()
        router, ep = start_router(port, also_listen=[f"tcp/{link.host_ip}:{port}"])
        pcfg = ProcessConfig((f"tcp/{link.host_ip}:{port}",), str(inst_path),
                             options=wall_dead_after(opts, True, DEAD_AFTER_S), mode="client",
                             stop_on_eof=True)
        argv = [sys.executable, "-m", "gcbha.swarm.cli", "agent", "--id", str(NS_ROBOT),
                *process_argv(pcfg)]
        logf = open(tmp_path / "namespaced-robot.log", "w")  # noqa: SIM115 - closed below
        robot = subprocess.Popen(link.command(argv), stdin=subprocess.PIPE, stdout=logf,
                                 stderr=subprocess.STDOUT,
                                 env={**os.environ, "RUST_LOG": "error", "GCBHA_SWARM_KEY": KEY})
        if loss:
            link.set_loss(loss)
        running = asyncio.Event()

        def progress(p: dict) -> None:
            if "joining" not in p and p["t"] >= CUT_AT:
                running.set()

        async def cut_and_heal() -> None:
            await running.wait()
            link.cut()
            await asyncio.sleep(cut_s)
            link.heal()

        if cut_s:
            partition = asyncio.create_task(cut_and_heal())
        facts, extra = await asyncio.wait_for(run_zenoh_swarm(
            inst, opts, Scenario(), zopts(tmp_path, router=ep, external=(NS_ROBOT,)),
            progress), 120)
        if partition is not None:
            assert partition.done(), "the run ended before the link was cut and healed"
        seen["dropped"] = link.dropped_packets()
    finally:
        if partition is not None:
            partition.cancel()
            await asyncio.gather(partition, return_exceptions=True)
        if robot is not None:
            robot.stdin.close()  # end of stdin: it stops (if it missed `stop`)
            try:
                robot.wait(15)
            except subprocess.TimeoutExpired:
                robot.kill()
                robot.wait(10)
        if router is not None:
            router.close()
        link.remove()
        if logf is not None:
            logf.close()
    seen["robot_exit"] = robot.returncode
    seen["log"] = (tmp_path / "namespaced-robot.log").read_text(errors="replace")[-2000:]
    return build_report(inst, facts, "gcbha", "namespace"), extra, seen


def stranded_items(report: dict, inst, opts: SwarmOptions) -> list[tuple[str, int]]:
    """Items on which the live views disagree only because one robot still claims an item
    that the others have dropped after its deadline passed uncommitted: `(item, holder)`
    pairs, or [] when the disagreement (if any) is of another kind."""
    from gcbha.agents.member import SwarmMember

    views = {v["agent"]: v["winners"] for v in report["final_views"]}
    items = {j for w in views.values() for j in w}
    differ = {j for j in items if len({w.get(j) for w in views.values()}) > 1}
    if not differ:
        return []
    member = SwarmMember(inst.agents[0], inst.agents, opts.distance(inst),
                         opts.swarm_config(inst))
    member.on_tasks(list(inst.tasks), 0.0)  # the items every robot derives
    end = report["stats"]["end_time"]
    out = []
    for j in sorted(differ):
        claims = {w[j] for w in views.values() if j in w}
        item = member.core.items.get(int(j))
        if item is None or item.t_end >= end or len(claims) != 1:
            return []
        holder = claims.pop()
        if views.get(holder, {}).get(j) != holder:
            return []
        out.append((j, holder))
    return out


def check_namespaced_run(report: dict, extra: dict, seen: dict, lossy: bool = False) -> None:
    """The swarm agrees at the end, holds no piece twice and loses none; or, on a `lossy`
    link that stalled for longer than dead-after up to the end (at 20 % loss TCP's
    retransmission backoff can: six losses of one segment in a row stall it 12.6 s), the
    report says that the namespaced robot was cut off, the run does not claim agreement, and
    no piece is lost or delivered twice."""
    inst = instance(agents=6, tasks=10)
    assert seen["robot_exit"] == 0, seen["log"]
    exited_cleanly(extra)
    live = {v["agent"] for v in report["final_views"]}
    assert live == set(range(6)), f"live robots at the end: {sorted(live)}"
    if lossy and report["cut_off"]:
        assert report["cut_off"] == [NS_ROBOT], report["cut_off"]
        assert not live_robots_agree(report)
        check_run(report, inst, live_robots_agree=False)
        return
    stranded = stranded_items(report, inst, options(time_unit=NS_TIME_UNIT))
    assert not stranded, f"expired item(s) still claimed by one robot: {stranded}"
    check_run(report, inst, none_held_twice=True, some_delivered=True)


@pytest.mark.skipif(bool(NO_LOSS), reason=NO_LOSS or "ok")
async def test_robot_behind_a_lossy_link_in_its_own_namespace_agrees_or_is_reported_cut_off(
        tmp_path):
    """20% of the packets to and from the robot's namespace dropped for the whole run: TCP
    turns loss into stalls. Either the swarm agrees, delivers and holds nothing twice, or
    (the link stalled past dead-after to the end) the report names the robot cut off and
    does not claim agreement; either way no piece is lost or delivered twice."""
    report, extra, seen = await run_with_a_namespaced_robot(tmp_path, loss=0.2)
    assert seen["dropped"] > 0, "the loss rules dropped nothing"
    check_namespaced_run(report, extra, seen, lossy=True)


@pytest.mark.skipif(bool(NO_NETNS), reason=NO_NETNS or "ok")
async def test_robot_behind_a_partition_that_heals_still_agrees(tmp_path):
    """The robot's link is cut mid-auction for longer than the Zenoh lease (its session to
    the router drops; the swarm sees its token go) and healed before anyone declares it
    dead: the client reconnects, and the swarm ends in agreement with it."""
    report, extra, seen = await run_with_a_namespaced_robot(tmp_path, cut_s=CUT_S)
    assert f"{NS_ROBOT}.0" in extra["collector"].token_losses, "the cut was not noticed"
    check_namespaced_run(report, extra, seen)
