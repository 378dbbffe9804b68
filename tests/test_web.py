"""The web view without a browser: the pace of the virtual clock, the page's models of a live
run and of a report, the commands a browser may send, and the server (tokens, its own files
only, malformed frames, a browser that does not read, a port in use)."""
from __future__ import annotations

import asyncio
import json
import socket
import subprocess
import sys
import threading

import numpy as np
import pytest
from aiohttp import ClientSession, WSMsgType, WSServerHandshakeError

from gcbha.agents.pieces import GROUP_ID_BASE, HANDED_ID_BASE
from gcbha.agents.protocol import BID_ROW
from gcbha.scenarios.generate import seeded_instance
from gcbha.scenarios.output import write_json
from gcbha.swarm.memory_fleet import run_inprocess
from gcbha.swarm.options import SwarmOptions
from gcbha.swarm.report import build_report
from gcbha.swarm.run import real_tasks
from gcbha.swarm.scenario import Scenario, load_scenario
from gcbha.transport.clock import Pace, run_virtual
from gcbha.swarm.protocol import PROTOCOL
from gcbha.transport.messages import Message, typed_body
from gcbha.web.commands import BadFrame, Pause, Seek, Select, Speed, parse
from gcbha.web.groups import group_members
from gcbha.web.live import LiveModel
from gcbha.web.replay import ReplayModel, ReportError, load_report
from gcbha.web.scene import item_pieces, shelves
from gcbha.web.server import WebError, WebServer, web_token
from gcbha.web.sources import LiveSource, ReplaySource, Session
from gcbha.web.tracks import Track


# --- the pace of the virtual clock --------------------------------------------------------
def test_pace_lets_virtual_time_run_at_its_rate_from_where_it_was_set():
    pace = Pace(2.0)
    assert pace.allowed(10.0, wall=100.0) == 10.0  # anchored at the first look
    assert pace.allowed(10.0, wall=100.25) == pytest.approx(10.5)
    assert pace.wall_until(11.0, 10.0, wall=100.25) == pytest.approx(0.25)
    pace.set(0.0)  # paused: no further, however long the wall runs
    assert pace.allowed(10.5, wall=200.0) == 10.5 == pace.allowed(10.5, wall=900.0)
    assert pace.wall_until(11.0, 10.5, wall=900.0) == float("inf")
    pace.set(None)
    assert pace.allowed(10.5, wall=901.0) == float("inf")
    with pytest.raises(ValueError):
        pace.set(float("nan"))


def test_a_pace_that_fell_behind_allows_no_burst():
    pace = Pace(10.0)
    pace.allowed(0.0, wall=0.0)
    # the loop was busy for 60 wall seconds: it may run half a wall second ahead, not 600 units
    assert pace.allowed(1.0, wall=60.0) == pytest.approx(1.0 + 10.0 * 0.5)


def test_a_paused_virtual_loop_does_not_advance_until_played():
    pace = Pace(0.0)
    seen = {}

    async def main():
        loop = asyncio.get_running_loop()

        def play():
            seen["paused_at"] = loop.time()  # read from another thread while paused
            pace.set(None)
            loop.call_soon_threadsafe(lambda: None)

        threading.Timer(0.3, play).start()
        await asyncio.sleep(5.0)
        return loop.time()

    end = run_virtual(main(), pace=pace)
    assert seen["paused_at"] == 0.0 and end == 5.0


# --- tracks and the scene -----------------------------------------------------------------
def test_position_and_path_ahead_follow_the_moves():
    moves = [(0, 1, 1, 2, 2, 1), (2, 2, 1, 4, 2, 1), (4, 2, 1, 6, 2, 2)]  # move, wait, move
    track = Track(moves, 0.5, (0, 0))
    assert track.position(0.5) == (1.5, 1.0, True)  # tick 1 of 0..2
    assert track.position(1.5)[2] is False  # the wait
    assert track.position(10.0) == (2.0, 2.0, False)
    assert Track([], 1.0, (4, 5)).position(3.0) == (4.0, 5.0, False)
    assert Track([(4, 1, 1, 5, 2, 1)], 1.0, (1, 1)).position(2.0) == (1.0, 1.0, False)
    assert track.cells == [[2, 1], [2, 2]]  # (the wait adds no cell)
    assert track.index(0.5) == 0 and track.index(1.5) == 0 and track.index(2.5) == 1
    assert track.index(3.0) == 2  # nothing ahead
    assert track.span() == (0.0, 3.0)


def test_shelves_are_rectangles_covering_every_blocked_cell_once():
    inst = seeded_instance(1, 2, 2)
    covered = np.zeros_like(inst.grid.blocked, dtype=int)
    for x, y, w, h in shelves(inst):
        covered[y:y + h, x:x + w] += 1
    assert (covered == inst.grid.blocked.astype(int)).all()
    assert len(shelves(inst)) == 60  # the paper's warehouse: 15 rows of 4 shelves


def test_items_name_their_pieces():
    pieces = {t.id: t for t in real_tasks(seeded_instance(1, 2, 3))}
    j = min(pieces)
    assert item_pieces(j, pieces) == [j]
    assert item_pieces(HANDED_ID_BASE + j, pieces) == [j]
    assert item_pieces(GROUP_ID_BASE + j, pieces) == [j]
    assert item_pieces(7, pieces) == []


# --- the live model -----------------------------------------------------------------------
def _msg(type, src, t, body, seq=0):
    return Message(type, "s", src, 0, seq, t, typed_body(PROTOCOL, type, body))


def _state(winners: dict[int, int], status="bidding", committed=(), carrying=()):
    rows = np.zeros(len(winners), dtype=BID_ROW)
    rows["task"], rows["winner"] = list(winners), list(winners.values())
    return {"bids": rows.tobytes(), "stamps": b"", "committed": [list(c) for c in committed],
            "delivered": [], "dead": [], "status": status, "split": [], "handed": [],
            "relayed": [], "carrying": list(carrying)}


@pytest.fixture
def live():
    inst = seeded_instance(1, 3, 4)
    pieces = {t.id: t for t in real_tasks(inst)}
    return inst, pieces, LiveModel(inst, pieces, online=False)


def test_live_model_turns_bus_messages_into_robots_and_pieces(live):
    inst, pieces, model = live
    a, b = inst.agents[0].id, inst.agents[1].id
    j, k = sorted(pieces)[:2]
    snap = model.snapshot()
    assert snap["robots"][a][:3] == [*map(float, inst.agents[0].pos), "bidding"]
    assert {s for s, _ in snap["pieces"].values()} == {"released"}
    model.on_message(_msg("state", a, 1.0, _state({j: a, k: b}, "executing", [(j, a)])))
    model.on_message(_msg("plan_ack", a, 1.0, {"agent": a, "t0": 1.0, "tick": 1.0,
                                              "moves": [[1, 5, 5, 2, 6, 5], [2, 6, 5, 3, 7, 5]]}))
    model.on_tick(1.5, {"executing": 1, "sent": 10}, {a, b}, None)
    rows = model.robot_rows()
    assert rows[a] == [5.5, 5.0, "committed", 1, 0]  # on path 1, from its first cell
    assert model.paths()[a] == [1, [[6, 5], [7, 5]]]
    assert rows[inst.agents[2].id][2] == "dead"  # not among the live
    state, why = model.piece_rows()[j]
    assert state == "won" and f"robot {a} committed" in why
    assert model.piece_rows()[k][0] == "released"  # robot a's view of b is not b's claim
    model.on_message(_msg("state", b, 1.2, _state({k: b, j: a}, "bidding")))
    assert model.piece_rows()[k] == ["won", f"robot {b} leads the bids, not final yet "
                                            f"(window [{pieces[k].t_start:g}, "
                                            f"{pieces[k].t_end:g}])"]
    model.on_message(_msg("state", a, 2.0, _state({j: a}, "executing", [(j, a)], [j]), 1))
    assert model.piece_rows()[j][0] == "picked up" and model.robot_rows()[a][2] == "carrying"
    model.on_message(_msg("delivery", a, 2.5, {"task": j, "agent": a, "t": 2.5,
                                              "pickup_t": 2.0}))
    assert model.piece_rows()[j][0] == "on time" and model.on_time() == 1
    detail = model.detail(a)
    assert detail["bundle"] == [f"piece {j} (order {pieces[j].root})"]
    assert [m[1] for m in detail["messages"]] == ["state", "plan_ack", "state", "delivery"]
    assert detail["heard"] == 4 and model.heard == 5  # (and one of robot b's)
    assert model.detail(999) is None


def test_live_frames_carry_only_what_changed(live):
    inst, pieces, model = live
    a = inst.agents[0].id
    model.on_tick(0.5, {"sent": 0}, {r.id for r in inst.agents}, None)
    first = model.frame(0.1)
    assert set(first["robots"]) == set(first["paths"]) == {r.id for r in inst.agents}
    # nothing changed: the frame still goes out, with only the wall time it was made at
    assert model.frame(0.2) == {"kind": "delta", "wall": 0.2}
    model.on_message(_msg("plan_ack", a, 1.0, {"agent": a, "t0": 1.0, "tick": 1.0,
                                              "moves": [[1, 5, 5, 3, 6, 5]]}))
    model.on_tick(2.0, {"sent": 40}, {r.id for r in inst.agents}, 1.5)
    frame = model.frame(0.3)
    assert set(frame["robots"]) == {a} and frame["counts"]["consensus_at"] == 1.5
    assert frame["counts"]["heard"] == 1
    assert frame["paths"] == {a: [1, [[6, 5]]]}  # its new path, once
    model.now = 2.5
    assert "paths" not in model.frame(0.4)
    assert frame["series"] == [[2.0, 0, 40]]
    assert model.snapshot()["wall"] == 0.4


def test_every_piece_of_a_group_shows_the_group_state():
    inst = seeded_instance(1, 4, 6)
    pieces = {t.id: t for t in real_tasks(inst)}
    groups = group_members(inst, SwarmOptions(seed=1))
    gid, members = max(groups.items(), key=lambda g: len(g[1]))
    assert len(members) > 1 and set(members) <= set(pieces)
    model = LiveModel(inst, pieces, online=False, groups=groups)
    a = inst.agents[0].id
    model.on_message(_msg("state", a, 1.0, _state({gid: a}, "executing", [(gid, a)])))
    model.on_tick(1.0, {}, {r.id for r in inst.agents}, None)
    rows = model.piece_rows()
    for j in members:  # not only the piece the group is named after
        assert rows[j][0] == "won" and f"robot {a} committed" in rows[j][1], (j, rows[j])
    assert all(rows[j][0] == "released" for j in pieces if j not in members)


def test_frames_carry_the_links_drops_that_changed(live):
    inst, pieces, model = live
    a, b = inst.agents[0].id, inst.agents[1].id
    model.on_drops({a: (3, 0, 0), b: (0, 0, 0)})
    assert model.frame(0.1)["links"] == {a: [3, 0, 0], b: [0, 0, 0]}
    model.on_drops({a: (3, 0, 0), b: (1, 2, 0)})
    assert model.frame(0.2)["links"] == {b: [1, 2, 0]}  # only what changed
    assert "links" not in model.frame(0.3)
    assert model.snapshot()["links"] == {a: [3, 0, 0], b: [1, 2, 0]}
    assert model.detail(b)["dropped"] == [1, 2, 0]


def test_the_page_hears_what_each_robots_links_dropped():
    inst = seeded_instance(2, 4, 4)
    ids = [a.id for a in inst.agents]
    scenario = load_scenario("lossy-30", ids, np.random.default_rng(1))
    options = SwarmOptions(seed=2, time_limit=6.0)
    source = LiveSource(LiveModel(inst, {t.id: t for t in real_tasks(inst)}, False))
    _, extra = run_virtual(run_inprocess(inst, options, scenario, watch=source))
    drops = source.model.drops
    assert set(drops) == set(ids) and sum(d[0] for d in drops.values()) > 0
    for rid, (lost, cut, far) in drops.items():  # (as of the last watch period)
        stats = extra["slots"][rid].endpoint.stats
        assert lost <= stats.lost and cut == stats.partitioned and far == stats.out_of_range


def test_a_missed_piece_says_why(live):
    inst, pieces, model = live
    j = min(pieces)
    late = pieces[j].t_end + 1
    model.on_tick(late, {}, {r.id for r in inst.agents}, None)
    state, why = model.piece_rows()[j]
    assert state == "missed" and "nobody won it" in why


# --- a run's report, and the live source fed by the run itself ----------------------------
@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A small in-process run watched by a live source, and its report."""
    inst = seeded_instance(1, 4, 6)  # (two Alg. 3 groups)
    pieces = {t.id: t for t in real_tasks(inst)}
    options = SwarmOptions(seed=3)
    groups = group_members(inst, options)
    source = LiveSource(LiveModel(inst, pieces, online=False, groups=groups))
    facts, extra = run_virtual(run_inprocess(inst, options, Scenario(), watch=source))
    formed = {j: tuple(m.id for m in t.members) for s in extra["slots"].values()
              for got in (s.actor.member.core.items, s.actor.member.items.split_groups,
                          s.actor.member.items.dropped)
              for j, t in got.items() if t.members}  # (auctioned, split or expired)
    assert groups and formed == groups  # the page's groups are the robots' own
    report = build_report(inst, facts, "gcbha", "none")
    path = tmp_path_factory.mktemp("web") / "report.json"
    write_json(str(path), report)
    return source, report, path


def test_the_live_source_saw_what_the_report_holds(finished):
    source, report, _ = finished
    model = source.model
    delivered = {d["piece"] for d in report["execution"]["delivered"]}
    assert delivered and set(model.deliveries) == delivered
    moved = {a["id"] for a in report["plan"]["agents"] if a["moves"]}
    assert moved and {r for r, seen in model.robots.items() if seen.track.moves} == moved
    assert model.consensus_at == report["stats"]["consensus_at"]
    held = {t["id"] for a in report["allocation"]["agents"] for t in a["tasks"]}
    assert held and all(model.piece_rows()[j][0] != "released" for j in held)


def test_replay_scrubs_a_report(finished):
    _, report, path = finished
    model = load_report(str(path))
    start, end = model.snapshot(0.0), model.snapshot(model.end)
    on_time = sum(not d["late"] for d in report["execution"]["delivered"])
    assert start["counts"]["on_time"] == 0 and end["counts"]["on_time"] == on_time
    assert start["robots"] != end["robots"]
    assert model.snapshot(-5.0)["counts"]["t"] == 0.0  # held to the run
    rid = report["allocation"]["agents"][0]["id"]
    held = report["allocation"]["agents"][0]["tasks"]
    assert len(model.detail(rid, model.end)["bundle"]) == len(held)
    # every piece held, of a group or not, shows its own state once the swarm agreed
    settled = model.snapshot(report["stats"]["consensus_at"])["pieces"]
    pieces = {t["id"] for a in report["allocation"]["agents"] for t in a["tasks"]}
    groups = group_members(model.instance, SwarmOptions(seed=3))
    assert any(set(m) <= pieces for m in groups.values())
    assert all(settled[j][0] != "released" for j in pieces)


@pytest.mark.parametrize("text, why", [
    ("{", "invalid JSON"),
    ('{"format": "gcbha.plan/1"}', "format: expected gcbha.report/1"),
    ('{"format": "gcbha.report/1"}', "instance"),
    ("[1, 2]", "format: expected"),
])
def test_a_file_that_is_not_a_report_is_one_line(tmp_path, text, why):
    bad = tmp_path / "bad.json"
    bad.write_text(text)
    with pytest.raises(ReportError) as exc:
        load_report(str(bad))
    assert why in str(exc.value) and "\n" not in str(exc.value) and str(bad) in str(exc.value)


def test_a_report_with_a_broken_plan_names_the_section(finished):
    _, report, _ = finished
    broken = json.loads(json.dumps(report))
    broken["plan"]["agents"][0]["moves"] = [[1, 2, 3]]
    with pytest.raises(ReportError, match="plan"):
        ReplayModel(broken, "r.json")


def test_gcbha_view_refuses_a_bad_file_in_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "gcbha.instance/1"}')
    out = subprocess.run([sys.executable, "-m", "gcbha", "view", str(bad), "--web", "0"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and str(bad) in out.stderr


# --- commands -----------------------------------------------------------------------------
def test_commands_parse_and_malformed_frames_are_refused_with_a_reason():
    assert parse('{"robot": 3}') == Select(3)
    assert parse('{"speed": 20}') == Speed(20.0) and parse('{"speed": "max"}') == Speed(None)
    assert parse('{"pause": true}') == Pause(True) and parse('{"seek": 4.5}') == Seek(4.5)
    for text, why in [("nope", "not JSON"), ("[]", "not an object"),
                      ('{"robot": 1, "seek": 2}', "not an object"),
                      ('{"robot": "1"}', "robot"), ('{"robot": true}', "robot"),
                      ('{"speed": 0}', "speed"), ('{"speed": NaN}', "speed"),
                      ('{"pause": 1}', "pause"), ('{"seek": Infinity}', "seek"),
                      ('{"stop": true}', "unknown command"), ("x" * 5000, "too long")]:
        with pytest.raises(BadFrame, match=why):
            parse(text)


def test_live_source_sets_the_pace_and_nothing_else(live):
    inst, pieces, model = live
    pace = Pace(10.0)
    src = LiveSource(model, pace)
    src.command(Pause(True), Session())
    assert pace.rate == 0
    src.command(Speed(50.0), Session())
    assert pace.rate == 0  # still paused, resumes at the new speed
    reply = src.command(Pause(False), Session())
    assert pace.rate == 50.0 and reply["clock"] == {"virtual": True, "speed": 50.0,
                                                   "paused": False}
    with pytest.raises(BadFrame):
        src.command(Seek(3.0), Session())
    with pytest.raises(BadFrame, match="wall clock"):
        LiveSource(model, None).command(Pause(True), Session())


# --- the server ---------------------------------------------------------------------------
async def _read(ws):
    msg = await asyncio.wait_for(ws.receive(), 10)
    assert msg.type == WSMsgType.TEXT
    return json.loads(msg.data)


def _serve(source, **kw) -> WebServer:
    server = WebServer(source, "127.0.0.1", 0, **kw)
    server.start()
    return server


async def test_server_streams_a_report_and_drops_malformed_frames(finished):
    _, _, path = finished
    server = _serve(ReplaySource(load_report(str(path))))
    base = f"http://127.0.0.1:{server.port}"
    try:
        async with ClientSession() as http:
            async with http.get(base + "/") as r:
                assert r.status == 200 and "view.js" in await r.text()
                assert "default-src 'none'" in r.headers["Content-Security-Policy"]
            for path_ in ("/static/view.js", "/static/view.css"):
                async with http.get(base + path_) as r:
                    assert r.status == 200
            for path_ in ("/static/../server.py", "/static/index.html", "/web/server.py",
                          "/static/%2e%2e/live.py"):
                async with http.get(base + path_) as r:
                    assert r.status == 404
            async with http.ws_connect(base + "/ws") as ws:
                hello = await _read(ws)
                assert hello["mode"] == "report" and hello["scene"]["width"] == 80
                assert (await _read(ws))["counts"]["t"] == 0.0
                await ws.send_str("not json")
                await ws.send_bytes(b"\x00\x01")
                await ws.send_str('{"pause": true}')  # a report has no clock
                await ws.send_str(json.dumps({"seek": hello["end"] / 2}))
                snap = await _read(ws)  # the malformed ones got no answer
                assert snap["counts"]["t"] == round(hello["end"] / 2, 2)
            with pytest.raises(WSServerHandshakeError) as refused:  # another site's page
                await http.ws_connect(base + "/ws", headers={"Origin": "http://evil.example"})
            assert refused.value.status == 403
    finally:
        server.stop()
    assert server.stats.refused["not JSON"] == 1
    assert server.stats.refused["binary frame"] == 1
    assert server.stats.refused["pace: a finished run has no clock to set"] == 1
    assert server.stats.refused["a page of another origin"] == 1


async def test_a_token_is_asked_for_before_anything_streams(finished):
    _, _, path = finished
    token = web_token("secret")
    server = _serve(ReplaySource(load_report(str(path))), token=token)
    base = f"http://127.0.0.1:{server.port}"
    try:
        assert server.url.endswith(f"?token={token}") and "secret" not in server.url
        async with ClientSession() as http:
            for url in (base + "/", base + "/?token=wrong", base + "/ws"):
                async with http.get(url) as r:
                    assert r.status == 403
            async with http.ws_connect(f"{base}/ws?token={token}") as ws:
                assert (await _read(ws))["kind"] == "hello"
    finally:
        server.stop()


class _Busy:
    """A live source whose every frame is new and large."""

    live = True

    def __init__(self):
        self.frames = 0

    def hello(self):
        return {"kind": "hello"}

    def snapshot(self, session):
        return {"kind": "snapshot"}

    def frame(self):
        self.frames += 1
        return {"kind": "delta", "n": self.frames, "pad": "x" * 200_000}

    def command(self, cmd, session):
        return None


async def test_a_browser_that_does_not_read_loses_frames_and_holds_up_nothing():
    source = _Busy()
    server = _serve(source, fps=100, queue=2)
    try:
        async with ClientSession() as http:
            async with http.ws_connect(f"http://127.0.0.1:{server.port}/ws") as ws:
                await _read(ws)
                for _ in range(200):  # not reading: the socket's buffers fill up
                    await asyncio.sleep(0.05)
                    if server.stats.dropped > 10:
                        break
                before = source.frames
                await asyncio.sleep(0.3)
                assert source.frames > before  # frames are still made for everyone else
                # once it reads again (past what the socket's buffers held) it gets a
                # whole state before any frame that comes after the ones it lost
                kinds = []
                while "snapshot" not in kinds and len(kinds) < 1000:
                    kinds.append((await _read(ws))["kind"])
    finally:
        server.stop()
    assert server.stats.dropped > 10
    assert "snapshot" in kinds


def test_a_port_in_use_is_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(WebError) as exc:
            WebServer(_Busy(), "127.0.0.1", port).start()
        assert str(exc.value).startswith(f"--web 127.0.0.1:{port}: cannot listen")
        out = subprocess.run([sys.executable, "-m", "gcbha", "swarm", "--agents", "2",
                              "--tasks", "2", "--quiet", "--web", str(port)],
                             capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert f"--web 127.0.0.1:{port}: cannot listen" in out.stderr


def test_web_flags_are_held_to_their_rules():
    for argv, why in [(["--web", "99999"], "--web"), (["--web-speed", "5"], "only with --web"),
                      (["--web", "0", "--web-speed", "0"], "--web-speed"),
                      (["--web", "0", "--realtime", "--web-speed", "5"], "virtual clock")]:
        out = subprocess.run([sys.executable, "-m", "gcbha", "swarm", *argv],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 2 and why in out.stderr and out.stderr.count("\n") == 1
