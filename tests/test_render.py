"""Pictures of a run: route map, Gantt schedule, animation (GIF and HTML), `gcbha render`,
and the sweep figures."""
from __future__ import annotations

import json

import numpy as np
import pytest

from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.experiments import plots
from gcbha.experiments.animate import frame_times, positions
from gcbha.experiments.render import (gantt, path_of_moves, path_through, place_labels, render,
                                      routes)
from gcbha.experiments.runview import RunFileError, load_run, view_from_objects
from gcbha.main import main
from gcbha.scenarios.formats import instance_to_dict, save_instance
from gcbha.scenarios.simulate import simulate


def _walk(start, cells, period, t=0):
    """Moves through `cells` one step at a time, `period` ticks per cell."""
    moves, here = [], start
    for c in cells:
        moves.append([t, *here, t + period, *c])
        here, t = c, t + period
    return moves


@pytest.fixture
def hand_report(tiny_hand_instance, tmp_path):
    """A real allocation of the hand-made instance with a hand-made plan that reaches its
    targets, executed by the simulator: the parts of a `gcbha.report/1`."""
    inst = tiny_hand_instance
    alloc = allocate(inst, AllocConfig(algorithm="cbga", seed=0))
    # walk each agent along an L-shaped path to every target of its route, in order
    moves = {}
    for a in inst.agents:
        period = 2 // a.speed  # tick = 1 / max speed = 0.5
        here, cells = a.pos, []
        for p in alloc.route_of(a.id).route:
            path = _path_to(inst, a, here, p.pos)
            cells += path
            here = path[-1] if path else here
        moves[a.id] = _walk(a.pos, cells, period)
    stops = {a.id: [(p.task.id, p.kind, p.pos) for p in a.route] for a in alloc.agents}
    execution = simulate(inst, moves, stops, tick=0.5,
                         tasks=[t for a in alloc.agents for t in a.tasks])
    plan = {"format": "gcbha.plan/1", "tick": 0.5,
            "agents": [{"id": aid, "moves": m} for aid, m in moves.items()]}
    report = {"format": "gcbha.report/1", "allocation": alloc.to_dict(), "plan": plan,
              "execution": execution.to_dict(), "instance": instance_to_dict(inst)}
    path = tmp_path / "report.json"
    path.write_text(json.dumps(report))
    return path, inst, alloc, plan, execution


def _path_to(inst, agent, a, target):
    """A shortest free path of anchors until the footprint covers `target` (BFS)."""
    from collections import deque
    fits = inst.grid.fits(agent.size)
    prev = {a: None}
    q = deque([a])
    b = None
    while q:
        c = q.popleft()
        if agent.covers(c, target):
            b = c
            break
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (c[0] + dx, c[1] + dy)
            if 0 <= n[0] < inst.grid.width and 0 <= n[1] < inst.grid.height \
                    and fits[n[1], n[0]] and n not in prev:
                prev[n] = c
                q.append(n)
    out, c = [], b
    while c != a:
        out.append(c)
        c = prev[c]
    return out[::-1]


def _png(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 1000


def test_routes_and_gantt_from_an_allocation_file(tiny_instance, tmp_path):
    alloc = allocate(tiny_instance, AllocConfig(algorithm="gcbha", seed=0))
    assert any(a.route for a in alloc.agents)
    alloc.save(tmp_path / "alloc.json")
    save_instance(tiny_instance, tmp_path / "inst.json")
    for kind in ("routes", "gantt"):
        out = tmp_path / f"{kind}.png"
        assert main(["render", str(tmp_path / "alloc.json"), "--instance",
                     str(tmp_path / "inst.json"), "--kind", kind, "-o", str(out)]) == 0
        _png(out)


def test_report_holds_executed_times_and_renders_everything(hand_report, tmp_path):
    path, inst, alloc, plan, execution = hand_report
    assert execution.delivered  # the hand plan really delivers something
    view = load_run(path)
    delivered = {d["task"]: d["delivery"] for d in execution.to_dict()["delivered"]}
    got = {s.task: s.actual for ss in view.stops.values() for s in ss if s.kind == "delivery"}
    assert {t: got[t] for t in delivered} == delivered
    for name, kind in (("r.png", "routes"), ("g.png", "gantt"), ("a.gif", "animation"),
                       ("a.html", "animation")):
        out = tmp_path / name
        assert main(["render", str(path), "--kind", kind, "-o", str(out)]) == 0
        assert out.stat().st_size > 500
    assert (tmp_path / "a.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")
    # a bare plan file animates too, with its instance
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    save_instance(inst, tmp_path / "inst.json")
    assert main(["render", str(tmp_path / "plan.json"), "--instance", str(tmp_path / "inst.json"),
                 "-o", str(tmp_path / "p.html")]) == 0
    assert main(["render", str(tmp_path / "plan.json"), "--instance", str(tmp_path / "inst.json"),
                 "-o", str(tmp_path / "p.png")]) == 2  # a plan has no routes to draw
    html = (tmp_path / "a.html").read_text()
    assert "<svg" in html and "<script>" in html and "http://" not in html.replace(
        "http://www.w3.org/2000/svg", "")


def test_positions_follow_the_moves(hand_report):
    _, inst, alloc, plan, execution = hand_report
    view = view_from_objects(inst, alloc.to_dict(), plan)
    entry = next(e for e in plan["agents"] if e["moves"])
    a = inst.agent(entry["id"])
    first = entry["moves"][0]  # [t_dep, x0, y0, t_arr, x1, y1] in ticks
    times = np.array([0.0, (first[0] + first[3]) / 2 * 0.5, first[3] * 0.5])
    xy = positions(view, times)[a.id]
    assert tuple(xy[0]) == a.pos
    assert tuple(xy[1]) == pytest.approx(((first[1] + first[4]) / 2, (first[2] + first[5]) / 2))
    assert tuple(xy[2]) == (first[4], first[5])


def test_render_refuses_bad_input_with_one_line(tiny_instance, tmp_path, capsys):
    alloc = allocate(tiny_instance, AllocConfig(algorithm="cbga", seed=0))
    alloc.save(tmp_path / "alloc.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "gcbha.nothing/1"}')
    cases = [
        [str(bad), "-o", str(tmp_path / "x.png")],  # unknown format
        [str(tmp_path / "alloc.json"), "-o", str(tmp_path / "x.png")],  # no instance
        [str(tmp_path / "missing.json"), "-o", str(tmp_path / "x.png")],
        [str(tmp_path / "alloc.json"), "--kind", "gantt", "-o", str(tmp_path / "x.gif")],
    ]
    cases.append([str(tmp_path / "alloc.json"), "--instance", str(tmp_path / "inst.json"),
                  "-o", str(tmp_path / "x.jpg")])  # not a format routes are drawn in
    save_instance(tiny_instance, tmp_path / "inst.json")
    for argv in cases:
        assert main(["render", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err and "\n" not in err and "Traceback" not in err
    assert main(["render", str(tmp_path / "alloc.json"), "--instance", str(tmp_path / "inst.json"),
                 "-o", str(tmp_path / "x.gif")]) == 2  # an allocation has no moves
    with pytest.raises(RunFileError):
        load_run(bad)


def test_a_real_run_renders_as_animation(tiny_instance, tmp_path):
    """`gcbha experiment run` (allocate, plan, execute) writes a report every picture takes."""
    save_instance(tiny_instance, tmp_path / "inst.json")
    report = tmp_path / "report.json"
    assert main(["experiment", "run", str(tmp_path / "inst.json"), "--algorithm", "gcbha-50",
                 "--time-limit", "20", "-o", str(report)]) == 0
    doc = json.loads(report.read_text())
    assert doc["format"] == "gcbha.report/1"
    assert {"allocation", "plan", "execution", "instance"} <= set(doc)
    view = load_run(report)
    assert view.moves and any(view.moves.values())
    assert any(s.actual is not None for ss in view.stops.values() for s in ss)
    for name in ("r.png", "g.png", "a.gif", "a.html"):
        out = tmp_path / name
        kind = {"r": "routes", "g": "gantt", "a": "animation"}[name[0]]
        assert main(["render", str(report), "--kind", kind, "-o", str(out)]) == 0
        assert out.stat().st_size > 500


# --- what the pictures show -------------------------------------------------------------------
def _cells_free(inst, size, anchors):
    return all(inst.grid.footprint_free(c, size) for c in anchors)


def test_routes_follow_paths_around_shelves(tiny_instance, tiny_hand_instance, hand_report):
    """Without a plan a route is a shortest footprint path through the targets in order; with
    one it is the plan's own path: either way one cell a step, never through a shelf."""
    inst = tiny_instance
    alloc = allocate(inst, AllocConfig(algorithm="gcbha", seed=0))
    for a in alloc.agents:
        if not a.route:
            continue
        agent = inst.agent(a.id)
        anchors = path_through(inst.grid, agent.size, agent.pos, [p.pos for p in a.route])
        assert _cells_free(inst, agent.size, anchors)
        assert all(abs(p[0] - q[0]) + abs(p[1] - q[1]) == 1 for p, q in zip(anchors, anchors[1:]))
        left = iter(anchors)  # every target is covered, in route order
        for p in a.route:
            assert any(agent.covers(c, p.pos) for c in left)
    _, hand, _, plan, _ = hand_report
    for entry in plan["agents"]:
        agent = hand.agent(entry["id"])
        anchors = path_of_moves(agent.pos, entry["moves"])
        assert anchors[0] == agent.pos and _cells_free(hand, agent.size, anchors)
        assert all(abs(p[0] - q[0]) + abs(p[1] - q[1]) == 1 for p, q in zip(anchors, anchors[1:]))


def test_labels_never_overlap_and_crowded_ones_are_left_out():
    plt = plots.pyplot()
    fig, ax = plt.subplots(figsize=(3, 3))
    ax.set_xlim(0, 10)
    ax.set_ylim(0, 10)
    items = [(5, 5, f"{100 + k}", "black") for k in range(30)]  # thirty labels on one point
    placed = place_labels(fig, ax, items, [(5, 5)], fontsize=7)
    boxes = [t.get_window_extent(fig.canvas.get_renderer()) for t in ax.texts]
    assert 1 < placed == len(boxes) < len(items)
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    plt.close(fig)


def test_gantt_legend_shows_the_marks_the_bars_use(hand_report, tmp_path, monkeypatch):
    """Every patch in the legend (late or missed included) looks like bars that are drawn."""
    from matplotlib.colors import to_rgba

    path, *_ = hand_report
    view = load_run(path)
    view.missed.setdefault(next(s.task for ss in view.stops.values() for s in ss), "late")
    seen = []
    monkeypatch.setattr("gcbha.experiments.render.save_figure",
                        lambda fig, p: seen.append(fig) or p)
    gantt(view, tmp_path / "g.png")
    fig = seen[0]
    ax = fig.axes[0]
    bars = {(to_rgba(b.get_edgecolor())[:3], b.get_hatch()) for b in ax.patches}
    legend = fig.legends[0]
    patches = [h for h in legend.legend_handles if hasattr(h, "get_hatch")]
    assert any(h.get_hatch() for h in patches)  # the late/missed entry is there
    for h in patches:
        assert (to_rgba(h.get_edgecolor())[:3], h.get_hatch()) in bars
    assert fig.texts == [] and not ax.get_title() and not getattr(fig, "_suptitle", None)
    _legend_clear_of_axes(fig)
    plots.pyplot().close(fig)


def test_routes_and_gantt_in_every_format(hand_report, tmp_path):
    path, *_ = hand_report
    for fmt, magic in (("png", b"\x89PNG"), ("pdf", b"%PDF"), ("svg", b"<?xml")):
        for kind in ("routes", "gantt"):
            out = tmp_path / f"{kind}.{fmt}"
            assert main(["render", str(path), "--kind", kind, "-o", str(out)]) == 0
            assert out.read_bytes()[:len(magic)] == magic
    svg = (tmp_path / "routes.svg").read_text()
    assert "pickup" in svg and "delivery" in svg and ">A1<" in svg  # text stays text


def test_animation_is_smooth_has_ids_and_reports_progress(hand_report, tmp_path):
    from PIL import Image

    path, *_ = hand_report
    view = load_run(path)
    times = frame_times(view)
    assert len(times) == min(400, int(np.ceil(view.horizon / view.tick)) * 2 + 1)
    seen = []
    render(view, "animation", tmp_path / "a.gif", progress=lambda d, t: seen.append((d, t)))
    assert seen[-1] == (len(times), len(times)) and len(seen) == len(times)
    with Image.open(tmp_path / "a.gif") as im:
        assert im.n_frames == len(times)
        first = np.asarray(im.convert("RGB")).copy()
        im.seek(im.n_frames - 1)
        assert not np.array_equal(first, np.asarray(im.convert("RGB")))  # the agents moved
    render(view, "animation", tmp_path / "a.html")
    page = (tmp_path / "a.html").read_text()
    assert "A0" in page and "pickup" in page and "textContent = a.id" in page


# --- the sweep figures ------------------------------------------------------------------------
def test_spread_is_median_and_quartiles_inside_the_data():
    s = plots.spread([0.01, 0.02, 0.03, 5.0, None, float("nan"), True])
    assert (s.median, s.n) == (pytest.approx(0.025), 4)
    assert 0.01 <= s.q1 <= s.median <= s.q3 <= 5.0
    assert plots.spread([]).n == 0
    assert plots.runs_per_point([10, 10]) == "n = 10"
    assert plots.runs_per_point([8, 10]) == "n = 8–10"


def _exp1_rows():
    from gcbha.experiments import exp1

    rows = []
    rng = np.random.default_rng(0)
    for cap in (False, True):
        for tasks, agents in ((20, 10), (50, 10)):
            for alg in ("gcbha-50", "cbga"):
                for seed in range(3):
                    rows.append({c: None for c in exp1.COLUMNS} | {
                        "experiment": "exp1", "algorithm": alg, "base_algorithm": alg,
                        "capacity": cap, "tasks": tasks, "agents": agents, "rep": 0,
                        "seed": seed, "status": "ok",
                        "runtime_s": float(10 ** rng.uniform(-3, 1)),  # spread over decades
                        "total_score": float(rng.uniform(100, 1000))})
    rows[0]["status"] = "error: boom"  # a failed run is left out of n
    return rows


def test_sweep_figures_redrawn_from_csv_in_every_format(tmp_path):
    from gcbha.experiments import exp1
    from gcbha.experiments.tables import write_csv

    write_csv(tmp_path / "runs.csv", _exp1_rows(), exp1.COLUMNS)
    for fmt in ("svg", "pdf", "png"):
        out = tmp_path / fmt
        assert main(["experiment", "exp1", "--from-csv", str(tmp_path / "runs.csv"),
                     "--out", str(out), "--format", fmt]) == 0
        assert (out / f"exp1_fig8.{fmt}").stat().st_size > 1000
    svg = (tmp_path / "svg" / "exp1_fig8.svg").read_text()
    assert "interquartile range" in svg and "n = 2–3 runs per point" in svg
    assert "Fig. 8" not in svg  # no title baked in
    # the merged shards each number their repetition 0: n is counted per point
    assert "(n = 2–3; seeds 0, 1, 2)" in (tmp_path / "svg" / "exp1_summary.md").read_text()


def test_runtime_axes_are_logarithmic_and_bars_stay_above_zero(monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, p: seen.append(fig) or p)
    plots.plot_experiment("exp1", [], _exp1_rows(), tmp_path)
    fig = seen[0]
    runtime_axes = [ax for ax in fig.axes if ax.get_ylabel().startswith("runtime")]
    assert len(runtime_axes) == 2 and all(ax.get_yscale() == "log" for ax in runtime_axes)
    for ax in fig.axes:
        for coll in ax.collections:  # the error bars: segments from q1 to q3
            for seg in coll.get_segments():
                assert seg[:, 1].min() > 0
    _legend_clear_of_axes(fig)
    plots.pyplot().close(fig)


def _legend_clear_of_axes(fig):
    """The legend sits beside the data, never over a bar."""
    renderer = fig.canvas.get_renderer()
    fig.canvas.draw()
    legend = fig.legends[0].get_window_extent(renderer)
    for ax in fig.axes:
        assert not legend.overlaps(ax.get_window_extent(renderer))


_PLAYER_STUB = """
const els = {};
function el(id) { return els[id] || (els[id] = {attrs: {}, children: [],
  setAttribute(k, v) { this.attrs[k] = v; }, appendChild(c) { this.children.push(c); }}); }
let calls = 0, now = 0;
global.document = {getElementById: el, createElementNS: () => ({attrs: {},
  setAttribute(k, v) { this.attrs[k] = v; }})};
global.requestAnimationFrame = cb => { if (calls++ < 40) { now += 37; cb(now); } };
eval(require("fs").readFileSync(process.argv[1], "utf8"));
const g = el("agents");
console.log(JSON.stringify({t: el("t").textContent, n: g.children.length,
  xy: g.children.filter((c, i) => i % 2 === 0).map(c => [c.attrs.x, c.attrs.y])}));
"""


@pytest.mark.skipif(__import__("shutil").which("node") is None, reason="needs node")
def test_html_player_moves_agents_between_frames(hand_report, tmp_path):
    """The page's script runs in a bare DOM: after 1.4 s of playing every agent has a
    footprint and an id placed, and the clock has moved."""
    import subprocess

    path, inst, *_ = hand_report
    render(load_run(path), "animation", tmp_path / "a.html")
    page = (tmp_path / "a.html").read_text()
    (tmp_path / "player.js").write_text(page[page.index("<script>") + 8:
                                             page.index("</script>")])
    out = subprocess.run(["node", "-e", _PLAYER_STUB, str(tmp_path / "player.js")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout)
    assert seen["n"] == 2 * len(inst.agents)  # a footprint and an id per agent
    assert seen["t"] != "t = 0.0"
    assert all(isinstance(v, (int, float)) for xy in seen["xy"] for v in xy)


def test_render_refuses_a_file_made_for_another_instance(tiny_instance, hand_report, tmp_path,
                                                         capsys):
    from conftest import TINY_LAYOUT

    from gcbha.agents.allocation import save_allocation
    from gcbha.scenarios.generate import generate_instance

    other = generate_instance(np.random.default_rng(99), 4, 8, layout=TINY_LAYOUT)
    save_instance(tiny_instance, tmp_path / "inst.json")
    save_instance(other, tmp_path / "other.json")
    save_allocation(allocate(tiny_instance, AllocConfig(algorithm="gcbha", seed=0)),
                    tmp_path / "alloc.json", tiny_instance)
    report, *_ = hand_report  # holds its own instance, the hand-made one
    for doc in (tmp_path / "alloc.json", report):
        assert main(["render", str(doc), "--instance", str(tmp_path / "other.json"),
                     "-o", str(tmp_path / "x.png")]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and str(doc) in err and "other.json" in err
        assert not (tmp_path / "x.png").exists()
    assert main(["render", str(tmp_path / "alloc.json"), "--instance", str(tmp_path / "inst.json"),
                 "-o", str(tmp_path / "x.png")]) == 0
