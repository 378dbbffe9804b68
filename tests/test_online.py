"""Orders that arrive over time (`gcbha swarm --online`, swarm/arrivals.py): each order is
announced only from its release time, robots bid on it while they work, and the report
accounts for every order and gives throughput, on-time share and pickup latency. Small
instances on the virtual clock; the Zenoh test runs a few real processes."""
from __future__ import annotations

import argparse

from pathlib import Path

import numpy as np
import pytest

from gcbha.scenarios.generate import generate_instance
from gcbha.flags import arrivals
from gcbha.swarm.arrivals import poisson_arrivals, released
from gcbha.swarm.cli import main as cli_main
from gcbha.swarm.options import SwarmOptions, ZenohOptions
from gcbha.swarm.outcome import percentile, summarize
from gcbha.swarm.report import build_report
from gcbha.swarm.run import real_tasks
from gcbha.swarm.scenario import Scenario, builtin_names

from swarms import SwarmRun, check_run, run_swarm


def _run(inst, scenario: str | None = None, seed: int = 1, online: bool = True) -> SwarmRun:
    return run_swarm(inst, seed=seed, scenario=scenario, online=online)


def _late_instance(seed: int = 3, agents: int = 6, tasks: int = 12):
    """Orders released over a long stretch, so that most arrive while robots already work."""
    inst = generate_instance(np.random.default_rng(seed), agents, tasks)
    return poisson_arrivals(inst, 0.2, np.random.default_rng(seed))


def test_each_order_is_announced_at_its_release_and_never_committed_before():
    inst = _late_instance()
    r = _run(inst)
    r.check()
    report, facts = r.report, r.facts
    start = {t.id: t.t_start for t in inst.tasks}
    assert set(facts.released) == set(start)
    for order, at in facts.released.items():  # on the virtual clock: at the release itself
        assert start[order] - 1e-6 <= at <= start[order] + 1e-6
    assert report["orders"]["mode"] == "online"
    root = {t.id: t.root for t in real_tasks(inst)}
    commits = [(t, p) for a in r.actors() for t, ps in a.executed.commits for p in ps]
    assert commits
    for t, item in commits:  # a group's id is its smallest member's plus GROUP_ID_BASE
        piece = item if item in root else item - 100_000_000
        assert t >= start[root[piece]] - 1e-6, f"{item} committed at {t} before its release"
    # robots drove before the last orders were out: they bid on those while working
    first_move = min(m[0] * s.actor.executed.tick for s in r.slots
                     for m in s.actor.executed.moves)
    assert first_move < max(start.values())


def test_online_announcements_hold_the_released_orders_not_past_their_deadline():
    inst = _late_instance(agents=4, tasks=8)
    seen: list[tuple[float, set[int]]] = []

    def spy_on(fleet) -> None:
        publish = fleet.publish

        async def spy(type: str, body: dict) -> None:
            if type == "tasks":
                seen.append((fleet.now(), {b["id"] for b in body["tasks"]}))
            await publish(type, body)

        fleet.publish = spy

    run_swarm(inst, seed=1, online=True, prepare=spy_on)
    by_id = {t.id: t for t in inst.tasks}
    assert seen
    for now, ids in seen:
        assert all(by_id[i].t_start <= now + 1e-6 <= by_id[i].t_end + 1e-6 for i in ids)
    out = set().union(*(ids for _, ids in seen))
    assert out == set(by_id)  # every order went out at some point


def test_batch_mode_announces_everything_at_once():
    inst = _late_instance(agents=4, tasks=6)
    r = _run(inst, online=False)
    r.check()
    assert set(r.facts.released.values()) == {0.0}
    assert r.report["orders"]["mode"] == "batch"


@pytest.mark.parametrize("name", builtin_names())
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_online_orders_hold_under_every_fault_scenario(name, seed):
    """Live robots agree, every piece is accounted for, none delivered twice, no executed
    moves overlap, and the dead hold only what they delivered."""
    _run(_late_instance(seed=seed, agents=6, tasks=10), name, seed=seed).check()


def test_online_robots_commit_on_a_lossy_link():
    """Orders keep arriving, so whole views are seldom equal on a lossy link: robots commit
    a bundle once every live member names them its winner (`settle="bundle"`)."""
    inst = generate_instance(np.random.default_rng(1), 10, 30)  # releases over its windows
    r = _run(inst, "lossy-30", seed=1)
    r.check()
    # (committing only on equal whole views, as in batch mode, delivers far fewer)
    assert len(r.report["execution"]["delivered"]) >= 0.6 * len(real_tasks(inst))


def test_summary_gives_throughput_on_time_share_and_pickup_latency():
    report = _run(_late_instance()).report
    s = summarize(report)
    ex = report["execution"]
    assert s["mode"] == "online"
    assert s["throughput"] == round(s["orders_delivered"] / report["stats"]["end_time"], 3)
    assert 0 <= s["orders_on_time"] <= s["orders_delivered"]
    waits = [e["pickup"] - report["orders"]["released"][str(e["task"])]
             for e in ex["delivered"]]
    assert all(w >= 0 for w in waits)  # nobody picks up what it has not heard of
    assert s["pickup_latency_mean"] == round(sum(waits) / len(waits), 1)
    assert s["pickup_latency_p95"] == round(percentile(sorted(waits), 0.95), 1)


def test_percentile_is_the_nearest_rank():
    assert percentile([1.0, 2.0, 3.0, 4.0], 0.95) == 4.0
    assert percentile([1.0, 2.0, 3.0, 4.0], 0.5) == 2.0
    assert percentile([7.0], 0.95) == 7.0


def test_poisson_arrivals_are_seeded_keep_windows_and_stop_at_the_horizon():
    inst = generate_instance(np.random.default_rng(1), 4, 30)
    a = poisson_arrivals(inst, 0.5, np.random.default_rng(9))
    b = poisson_arrivals(inst, 0.5, np.random.default_rng(9))
    assert a.tasks == b.tasks
    length = {t.id: t.t_end - t.t_start for t in inst.tasks}
    starts = [t.t_start for t in a.tasks]
    assert starts == sorted(starts) and starts[0] > 0
    assert all(abs((t.t_end - t.t_start) - length[t.id]) < 1e-9 for t in a.tasks)
    cut = poisson_arrivals(inst, 0.5, np.random.default_rng(9), horizon=starts[9] + 1e-6)
    assert [t.id for t in cut.tasks] == [t.id for t in a.tasks[:10]]
    assert released(a.tasks, starts[4], online=True) == a.tasks[:5]
    assert released(a.tasks, 0.0, online=False) == a.tasks


@pytest.mark.parametrize("text", ["poisson", "poisson:", "poisson:-1", "poisson:nan",
                                  "uniform:2", "poisson:x", "poisson:1e308", "poisson:1e-300"])
def test_bad_arrivals_are_refused(text):
    with pytest.raises(argparse.ArgumentTypeError, match="poisson:RATE"):
        arrivals(text)


@pytest.mark.parametrize("argv, field", [
    (["--arrivals", "poisson:0"], "--arrivals"),
    (["--horizon", "50"], "--horizon"),
    (["--arrivals", "poisson:1", "--horizon", "0.0001"], "--horizon"),
])
def test_cli_refuses_bad_online_flags_in_one_line(argv, field, capsys):
    try:
        code = cli_main(["swarm", "--agents", "3", "--tasks", "4", "--quiet", *argv])
    except SystemExit as exc:  # refused by the parser
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and field in err[0]


def test_cli_online_run_prints_the_order_figures(tmp_path, capsys):
    report = tmp_path / "r.json"
    code = cli_main(["swarm", "--agents", "4", "--tasks", "6", "--arrivals", "poisson:0.3",
                     "--quiet", "--report", str(report)])
    out = capsys.readouterr().out
    assert code == 0 and "orders/time unit" in out and "pickup latency" in out
    assert report.exists()


@pytest.mark.zenoh
async def test_online_orders_over_zenoh_processes(tmp_path: Path):
    from gcbha.swarm.zenoh_fleet import run_zenoh_swarm
    from gcbha.scenarios.warehouse import Layout

    layout = Layout(x0=4, y0=2, l=6, w=9, h=4, thickness=1, columns=3, rows=4, width=32,
                    height=18)
    inst = generate_instance(np.random.default_rng(4), 4, 8, layout=layout)
    inst = poisson_arrivals(inst, 0.3, np.random.default_rng(4))
    opts = SwarmOptions(seed=4, time_unit=0.05, online=True)
    facts, extra = await run_zenoh_swarm(
        inst, opts, Scenario(),
        ZenohOptions(run_dir=str(tmp_path / "run"), startup_timeout=60.0,
                     agents_per_process=1))
    report = build_report(inst, facts, "gcbha", "clean")
    check_run(report, inst, some_delivered=True)
    assert len(report["final_views"]) == 4
    start = {t.id: t.t_start for t in inst.tasks}
    for order, at in facts.released.items():  # the wall clock: at or just after release
        assert at >= start[order] - 1e-6


def test_bundle_settling_needs_every_live_member_to_name_the_robot_for_its_bundle():
    from dataclasses import replace

    from gcbha.agents.core import ConsensusState
    from gcbha.agents.liveness import Peer
    from gcbha.agents.member import SwarmMember

    inst = generate_instance(np.random.default_rng(5), 3, 6)
    opts = SwarmOptions(online=True)
    config = opts.swarm_config(inst)
    assert config.settle == "bundle" and SwarmOptions().swarm_config(inst).settle == "view"
    agent = inst.agents[0]
    m = SwarmMember(agent, inst.agents, opts.distance(inst), replace(config, trips="multi"))
    m.on_tasks(list(inst.tasks), 0.0)
    m.step(0.0)
    bundle = list(m.core.bundle)
    assert bundle
    others = [a.id for a in inst.agents if a.id != agent.id]
    for o in others:  # they agree on the bundle, and differ on everything else
        m.liveness.peers[o] = Peer(0, 0.0, state=ConsensusState.of(
            o, {j: (agent.id, 1.0) for j in bundle} | {-1: (o, 2.0)}, np.zeros(3)))
    assert not m.settled(0.0)  # the bundle was just seen: the quiet period starts now
    assert not m.settled(config.quiet / 2)
    assert m.settled(config.quiet + 0.01)
    m.liveness.peers[others[0]] = Peer(0, 0.0, state=ConsensusState.of(
        others[0], {j: (others[0], 9.0) for j in bundle}, np.zeros(3)))
    assert not m.settled(config.quiet + 0.02)  # one of them names another winner


def test_the_settled_head_of_a_bundle_is_committed_and_its_tail_goes_back():
    """While orders keep arriving the tail of a bundle keeps moving: a robot commits the
    head that every live member names it the winner of, and gives up the rest."""
    from dataclasses import replace

    from gcbha.agents.core import ConsensusState
    from gcbha.agents.liveness import Peer
    from gcbha.agents.member import SwarmMember

    inst = generate_instance(np.random.default_rng(5), 3, 12)
    opts = SwarmOptions(online=True)
    config = replace(opts.swarm_config(inst), trips="multi")
    agent = inst.agents[0]
    m = SwarmMember(agent, inst.agents, opts.distance(inst), config)
    m.on_tasks(list(inst.tasks), 0.0)
    m.step(0.0)
    bundle = list(m.core.bundle)
    assert len(bundle) >= 2
    others = [a.id for a in inst.agents if a.id != agent.id]
    for o in others:  # they name it the winner of the first item only
        m.liveness.peers[o] = Peer(0, 0.0, state=ConsensusState.of(
            o, {bundle[0]: (agent.id, 1.0)} | {j: (o, 9.0) for j in bundle[1:]}, np.zeros(3)))
    assert m.settled(0.0) == 0  # (the quiet period starts now)
    assert m.settled(config.quiet + 0.01) == 1
    commit = m.step(config.quiet + 0.02).commit
    assert commit is not None and commit.items == [bundle[0]]
    assert all(m.core.bids.get(j, (None,))[0] != agent.id for j in bundle[1:])
    assert m.speak(config.quiet + 0.02).send  # the tail given up is announced at once


def test_a_run_cut_short_before_the_robots_agree_says_it_went_wrong(capsys):
    """A time limit that ends the run mid-auction leaves the live robots' views apart: that
    is an error on the terminal and in the exit status, not a quiet report."""
    code = cli_main(["swarm", "--agents", "12", "--tasks", "30", "--quiet", "--time-limit",
                     "1", "--scenario", "lossy-30"])
    assert code == 3
    assert "the live robots still disagree" in capsys.readouterr().err


def test_a_run_that_ends_with_a_robot_cut_off_names_it(capsys, tmp_path):
    scenario = tmp_path / "cut-off.toml"
    scenario.write_text('name = "cut-off"\n[[link.partitions]]\nstart = 6.0\nend = 10000.0\n'
                        'groups = [[5], [0, 1, 2, 3, 4]]\n')
    code = cli_main(["swarm", "--agents", "6", "--tasks", "10", "--quiet", "--scenario",
                     str(scenario)])
    assert code == 3
    err = capsys.readouterr().err
    assert "the live robots still disagree" in err and "robot 5 still cut off" in " ".join(
        err.split())
