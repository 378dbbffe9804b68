"""Our `cbba` allocator side by side with the public CBBA of zehuilu/CBBA-Python, on its problem.

    python bench/cbba_peer.py --peer DIR
                              [--points 10x50,20x100,50x200,100x200] [--bundle 5,unbounded]
                              [--seeds 0] [--side 80] [--release 250] [--window open]
                              [--lam 0.1] [--value 100]

The peer is NOT part of this repository and no code of it is copied here: it is imported at
run time from `--peer DIR` (its `lib/` directory: `CBBA`, `Agent`, `Task`, `WorldInfo`).
Get it with e.g. `git clone https://github.com/zehuilu/CBBA-Python DIR`.
It needs numpy and matplotlib (both already dependencies of gcbha; matplotlib runs headless).

The problem (the peer's own kind: its `solve(..., time_window_flag=True)` with one agent type,
"quad", and one task type, "track", built with its own dataclasses and config dict):

- an open `--side`² grid (80x80, no obstacles); N agents and M point tasks on distinct integer
  cells drawn with `numpy.random.default_rng((seed, N, M))` (the peer gets the same cells as
  float x, y and z = 0; `WorldInfo([0, side-1], [0, side-1], [0, 0])`);
- every agent free at time 0 (`availability = 0`), speed 1 (peer `nom_velocity = 1.0`, ours
  `Agent.speed = 1`); distances Euclidean on both sides (ours: `estimator="euclid"`);
- task j: release time s_j ~ U(0, --release), duration 0 (our model has no service time),
  deadline e_j = s_j + W, where W = 10^6 for `--window open` (the default) or the given width;
  peer `task_value = --value`, `discount = --lam`; ours `Params(lam=--lam)`;
- ours: `Task(pickup = delivery = the cell, t_start = s_j, t_end = e_j, request = 1,
  value = --value / ln(lam·W + 1))`, so that a task served at its release time scores the same
  on both sides;
- bundle bound L (`--bundle 5` or `unbounded` = M): the peer's `max_depth = L`. Ours: with
  `trips="one"` a bundle is one trip bounded by the *capacity* (Eq. 2), while `max_trips` counts
  auctions (each later one continues from where the last trip ended), not items. So every agent
  gets `capacity = L`, every task `request = 1`, and `AllocConfig("cbba", estimator="euclid",
  trips="one", max_trips=1)`: one auction, at most L tasks per agent, as in the peer.

Both allocations are scored with the PEER's reward function: each agent's visiting order is
re-timed by the peer's own `CBBA.scoring_compute_score` (start = max(s_j, arrival), arrival =
previous start + previous duration + distance / velocity; reward = value·exp(-λ·(start - s_j)),
0 if start > e_j). Our route is taken in the order of its pickups (each delivery is at the same
cell, at once after its pickup; a route where it is not is counted in `split`).

What differs between the two objectives and algorithms (the ratio should be read with this):

- Objective. Ours is Eq. 9, value·exp(-λ(t_pick - s))·ln(λ(e - t_drop) + 1); the peer's is
  value·exp(-λ(start - s)). With `--window open` the log factor is ln(λ(10^6 - delay) + 1) over
  ln(λ·10^6 + 1): between 1 - 1e-4 and 1 for delays up to ~1000 time units, i.e. the two
  objectives are the same up to that factor (the `ours Eq9` column, our own figure, is in the
  peer's units: it should equal `R ours` to ~4 digits). Deadlines then never bind
  on either side. With a finite `--window W` they do bind, and ours also prefers service early
  in the window (the log factor falls to 0 at the deadline) where the peer is indifferent: the
  objectives differ, the score ratio then compares different targets.
- Bids. The peer bids a task's own reward at its best insertion and only inserts where the
  recorded start times of the later tasks stay as they are (the new task must fit into their
  waiting slack). Ours bids the marginal gain of the best insertion, later tasks may be delayed
  (their loss counted), and bids are warped to be non-increasing along the bundle (Johnson et al.
  2012). Our bids below 1e-6 (our units; ~1.2e-5 in the peer's) are not made; the peer bids
  anything > 0, so its unbounded bundles fill with tasks worth ~0 (see `n peer`, `n ours`).
- Route. The peer's route is its bid path. Ours, with `trips="one"`, is the won bundle unpacked
  and sorted again by Alg. 5 (greedy insertion maximising Σ value·exp(-λ(T - 0)) over pickup and
  delivery points, Eq. 10-11), which need not be the bid order; the re-timing scores that route.
- Consensus. The peer runs Table 1 synchronously on a complete graph, every agent every
  iteration, and stops N+1 iterations after the last new bid. Ours is the round runner on the
  complete graph (send on change), stopping when views agree and a round changes nothing.
  Ties: the peer takes, among equal bids, the task of earliest start time, and gives a task to
  the lower agent index; ours takes the lowest task id and gives it to the lower agent id.

The `R bidpath` column is a diagnostic: the peer's reward of our won bundles in the order our
auction's path had them, before Alg. 5 re-sorts them (recorded by wrapping
`gcbha.agents.allocators.auction.unpack_and_sort` for the duration of the call; nothing else
of ours is touched). `R ours` minus `R bidpath` is what Alg. 5's re-sorting costs or gains.

Timing: ours is the whole `allocate()` call (wall `perf_counter`, CPU `process_time`). The
peer's is from the start of `solve()` to the end of its last iteration in which any agent made a
new bid (the iterations its stopping rule idles on afterwards are left out; `peer all` has
them). Everything runs sequentially in this process (after one small warm-up row, not shown: the
first `allocate()` imports its allocator module), peer first, then ours, per row; the
1-minute load average is printed per row and the 1/5/15-minute one at the start and end.
Run it niced (`nice -n 10`) when others are measuring on the machine.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from gcbha.agents.allocators import AllocConfig, allocate
from gcbha.scenarios.grid import GridMap
from gcbha.scenarios.model import Agent, Instance, Params, Task

OPEN_WINDOW = 1e6  # `--window open`: the deadline this long after the release


# --- the problem --------------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    n: int
    m: int
    seed: int
    side: int
    agents: list[tuple[int, int]]
    cells: list[tuple[int, int]]
    release: list[float]
    deadline: list[float]
    window: float
    value: float
    lam: float


def make_problem(n: int, m: int, seed: int, side: int, release: float, window: float,
                 value: float, lam: float) -> Problem:
    if n + m > side * side:
        raise SystemExit(f"{n} agents + {m} tasks do not fit on distinct cells of {side}x{side}")
    rng = np.random.default_rng((seed, n, m))
    flat = rng.choice(side * side, size=n + m, replace=False)
    xy = [(int(c % side), int(c // side)) for c in flat]
    s = rng.uniform(0.0, release, size=m) if release > 0 else np.zeros(m)
    return Problem(n, m, seed, side, xy[:n], xy[n:], [float(v) for v in s],
                   [float(v) + window for v in s], window, value, lam)


def our_instance(p: Problem, bound: int) -> Instance:
    scale = math.log(p.lam * p.window + 1.0)  # Eq. 9's log factor when served at t_start
    agents = [Agent(i, c, capacity=float(bound), speed=1) for i, c in enumerate(p.agents)]
    tasks = [Task(j, c, c, p.release[j], p.deadline[j], 1.0, value=p.value / scale)
             for j, c in enumerate(p.cells)]
    return Instance(GridMap(np.zeros((p.side, p.side), dtype=bool)), agents, tasks,
                    Params(lam=p.lam, capacity=True))


# --- the peer -----------------------------------------------------------------------------
@dataclass
class Peer:
    CBBA: type
    Agent: type
    Task: type
    WorldInfo: type
    commit: str


def load_peer(root: str) -> Peer:
    lib = Path(root) / "lib"
    if not (lib / "CBBA.py").is_file():
        raise SystemExit(f"--peer {root}: no lib/CBBA.py there; clone zehuilu/CBBA-Python "
                         f"there (see this file's docstring)")
    os.environ.setdefault("MPLBACKEND", "Agg")  # the peer imports pyplot at import time
    sys.path.insert(0, str(lib))
    import Agent as peer_agent  # noqa: E402  (the peer's modules, by its own flat names)
    import CBBA as peer_cbba
    import Task as peer_task
    import WorldInfo as peer_world
    try:
        commit = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"],
                                capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "?"
    return Peer(timed_solver(peer_cbba.CBBA), peer_agent.Agent, peer_task.Task,
                peer_world.WorldInfo, commit)


def timed_solver(base: type) -> type:
    """The peer's CBBA, unchanged, with clocks read at the end of every iteration in which
    some agent made a new bid (its `bundle` returned True): the last one ends the solve."""

    class TimedCBBA(base):
        def solve(self, *args, **kwargs):
            self.iterations, self.last_bid_iteration, self._changed = 0, 0, False
            self.t0 = (time.perf_counter(), time.process_time())
            self.t_last = self.t0
            out = super().solve(*args, **kwargs)
            self.t_end = (time.perf_counter(), time.process_time())
            return out

        def bundle(self, idx_agent):
            flag = super().bundle(idx_agent)
            self._changed |= bool(flag)
            if idx_agent == self.num_agents - 1:  # the iteration's last bundle step
                self.iterations += 1
                if self._changed:
                    self.t_last = (time.perf_counter(), time.process_time())
                    self.last_bid_iteration = self.iterations
                self._changed = False
            return flag

    return TimedCBBA


def peer_config(p: Problem) -> dict:
    """The peer's config (its json's keys); the "car"/"rescue" entries only fill its format."""
    task = {"TASK_VALUE": p.value, "START_TIME": 0, "END_TIME": int(max(p.deadline, default=0)),
            "DURATION": 0}
    return {"AGENT_TYPES": ["quad", "car"], "TASK_TYPES": ["track", "rescue"],
            "QUAD_DEFAULT": {"NOM_VELOCITY": 1}, "CAR_DEFAULT": {"NOM_VELOCITY": 1},
            "TRACK_DEFAULT": task, "RESCUE_DEFAULT": dict(task)}


def peer_problem(peer: Peer, p: Problem):
    config = peer_config(p)
    quad, track = config["AGENT_TYPES"].index("quad"), config["TASK_TYPES"].index("track")
    agents = [peer.Agent(agent_id=i, agent_type=quad, availability=0.0, x=float(x), y=float(y),
                         z=0.0, nom_velocity=float(config["QUAD_DEFAULT"]["NOM_VELOCITY"]))
              for i, (x, y) in enumerate(p.agents)]
    tasks = [peer.Task(task_id=j, task_type=track, task_value=float(p.value),
                       start_time=p.release[j], end_time=p.deadline[j], duration=0.0,
                       discount=p.lam, x=float(x), y=float(y), z=0.0)
             for j, (x, y) in enumerate(p.cells)]
    world = peer.WorldInfo([0.0, p.side - 1.0], [0.0, p.side - 1.0], [0.0, 0.0])
    return config, agents, tasks, world


def peer_reward(solver, idx_agent: int, order: list[int]) -> tuple[float, int]:
    """Σ the peer's reward along `order` (task indices), re-timed by the peer's own
    `scoring_compute_score` from the agent's start; (reward, tasks it finds late)."""
    total, late, prev, t_prev = 0.0, 0, [], []
    for j in order:
        task = solver.TaskList[j]
        score, min_start, max_start = solver.scoring_compute_score(
            idx_agent, task, prev, t_prev, [], [])
        if min_start > max_start:
            late += 1
        else:
            total += score
        prev, t_prev = task, min_start
    return total, late


# --- one row ------------------------------------------------------------------------------
@dataclass
class Row:
    point: str
    bundle: str
    seed: int
    peer_wall: float
    peer_cpu: float
    peer_total: float
    peer_iters: str
    ours_wall: float
    ours_cpu: float
    ours_rounds: int
    ours_converged: bool
    peer_reward: float
    peer_own: float
    ours_reward: float
    ours_bid: float | None
    ours_eq9: float
    peer_tasks: int
    ours_tasks: int
    late: int
    split: int
    load: float


def our_order(route) -> tuple[list[int], int]:
    """Task ids in the order of their pickups, and how many deliveries do not follow their
    pickup at once."""
    order, split = [], 0
    for k, pt in enumerate(route):
        if pt.kind == "pickup":
            order.append(pt.task.id)
            nxt = route[k + 1] if k + 1 < len(route) else None
            if nxt is None or nxt.kind != "delivery" or nxt.task.id != pt.task.id:
                split += 1
    return order, split


class BidPaths:
    """While open, records each agent's won bundle in its auction path order, as the one-trip
    auction hands it to Alg. 5 (`auction.unpack_and_sort`, wrapped); `paths` stays None if
    that function is not there to wrap."""

    def __enter__(self) -> "BidPaths":
        from gcbha.agents.allocators import auction
        self.module, self.paths = auction, None
        self.orig = getattr(auction, "unpack_and_sort", None)
        if self.orig is not None:
            self.paths = {}

            def recording(tasks, agent, *args, **kwargs):
                self.paths.setdefault(agent.id, []).extend(t.id for t in tasks)
                return self.orig(tasks, agent, *args, **kwargs)

            auction.unpack_and_sort = recording
        return self

    def __exit__(self, *exc) -> None:
        if self.orig is not None:
            self.module.unpack_and_sort = self.orig


def run_row(peer: Peer, p: Problem, bundle: str) -> Row:
    bound = p.m if bundle == "unbounded" else int(bundle)
    config, agents, tasks, world = peer_problem(peer, p)
    solver = peer.CBBA(config)
    paths, _times = solver.solve(agents, tasks, world, bound, time_window_flag=True)
    peer_wall = solver.t_last[0] - solver.t0[0]
    peer_cpu = solver.t_last[1] - solver.t0[1]
    peer_total = solver.t_end[0] - solver.t0[0]
    peer_own = sum(s for row in solver.scores_list for s in row)

    inst = our_instance(p, bound)
    cfg = AllocConfig("cbba", estimator="euclid", trips="one", max_trips=1, seed=p.seed)
    with BidPaths() as bid_paths:
        w0, c0 = time.perf_counter(), time.process_time()
        alloc = allocate(inst, cfg)
        ours_cpu, ours_wall = time.process_time() - c0, time.perf_counter() - w0

    # both allocations scored by the peer's reward function (its solver, after its solve)
    peer_r = sum(peer_reward(solver, i, path)[0] for i, path in enumerate(paths))
    ours_r, late, split, n_ours = 0.0, 0, 0, 0
    for a in alloc.agents:
        order, s = our_order(a.route)
        r, lt = peer_reward(solver, a.id, order)
        ours_r, late, split, n_ours = ours_r + r, late + lt, split + s, n_ours + len(order)
    ours_bid = None
    if bid_paths.paths is not None:
        ours_bid = sum(peer_reward(solver, i, order)[0] for i, order in bid_paths.paths.items())
    return Row(f"{p.n}x{p.m}", bundle if bundle == "unbounded" else f"L={bound}", p.seed,
               peer_wall, peer_cpu, peer_total,
               f"{solver.last_bid_iteration}/{solver.iterations}", ours_wall, ours_cpu,
               int(alloc.stats["rounds"]), bool(alloc.stats["converged"]), peer_r, peer_own,
               ours_r, ours_bid, alloc.total_score, sum(len(x) for x in paths), n_ours, late,
               split, os.getloadavg()[0])


# --- the table ----------------------------------------------------------------------------
def parse_points(text: str) -> list[tuple[int, int]]:
    out = []
    for part in text.split(","):
        a, _, t = part.strip().lower().partition("x")
        if not a.isdigit() or not t.isdigit():
            raise SystemExit(f"--points: {part!r} is not AGENTSxTASKS")
        out.append((int(a), int(t)))
    return out


def parse_bundles(text: str) -> list[str]:
    out = []
    for part in text.split(","):
        part = part.strip().lower()
        if part != "unbounded" and not (part.isdigit() and int(part) > 0):
            raise SystemExit(f"--bundle: {part!r} is neither a positive length nor unbounded")
        out.append(part)
    return out


def parse_seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, dash, hi = part.strip().partition("-")
        out.extend(range(int(lo), int(hi) + 1) if dash else [int(lo)])
    return out


COLUMNS = (
    ("point", "agents x tasks"),
    ("bundle", "bundle length bound L (unbounded: L = M)"),
    ("seed", "problem seed"),
    ("peer s", "peer wall time, solve() start to the end of its last iteration with a new bid"),
    ("peer cpu", "the same in process time"),
    ("peer all", "peer wall time of the whole solve(), idle iterations included"),
    ("iters", "peer iterations: the last with a new bid / all run"),
    ("ours s", "our allocate() call, wall"),
    ("ours cpu", "the same in process time"),
    ("o/p wall", "ours s / peer s"),
    ("o/p cpu", "ours cpu / peer cpu"),
    ("rounds", "our consensus rounds"),
    ("R peer", "peer reward (its scoring_compute_score, re-timed) of the peer's allocation"),
    ("R ours", "peer reward of our allocation (our routes, after Alg. 5)"),
    ("R o/p", "R ours / R peer"),
    ("R bidpath", "peer reward of our won bundles in our auction's path order (before Alg. 5)"),
    ("peer own", "the peer's own Σ scores_list (its bid-time starts; check on R peer)"),
    ("ours Eq9", "our own Eq. 9 total, in the peer's units (check on R ours)"),
    ("n peer", "tasks the peer assigned"),
    ("n ours", "tasks we assigned"),
    ("late", "tasks of ours the peer's rules find late (reward 0)"),
    ("split", "our deliveries not straight after their pickup"),
    ("load", "1-minute load average after the row"),
)


def table(rows: list[Row]) -> Table:
    t = Table(title="cbba (ours) vs zehuilu/CBBA-Python (peer); R = reward by the peer's function")
    for name, _ in COLUMNS:
        t.add_column(name, justify="left" if name in ("point", "bundle") else "right")
    for r in rows:
        t.add_row(r.point, r.bundle, str(r.seed), f"{r.peer_wall:.3f}", f"{r.peer_cpu:.3f}",
                  f"{r.peer_total:.3f}", r.peer_iters, f"{r.ours_wall:.3f}",
                  f"{r.ours_cpu:.3f}", f"{r.ours_wall / r.peer_wall:.3f}",
                  f"{r.ours_cpu / r.peer_cpu:.3f}",
                  f"{r.ours_rounds}" + ("" if r.ours_converged else " (not converged)"),
                  f"{r.peer_reward:.2f}", f"{r.ours_reward:.2f}",
                  f"{r.ours_reward / r.peer_reward:.4f}" if r.peer_reward else "-",
                  "-" if r.ours_bid is None else f"{r.ours_bid:.2f}", f"{r.peer_own:.2f}",
                  f"{r.ours_eq9:.2f}", str(r.peer_tasks), str(r.ours_tasks), str(r.late),
                  str(r.split), f"{r.load:.2f}")
    return t


def ours_source() -> str:
    """Where gcbha is imported from, its commit, and its uncommitted changes (the figures
    measure that tree)."""
    import gcbha.agents
    root = Path(gcbha.agents.__file__).resolve().parent.parent
    try:
        git = ["git", "-C", str(root)]
        head = subprocess.run(git + ["rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(git + ["status", "--short"],
                               capture_output=True, text=True, check=True).stdout.split("\n")
        dirty = [line[3:] for line in dirty if line.strip()]
    except (OSError, subprocess.CalledProcessError):
        return f"{root} (not a git checkout)"
    return f"{root} at {head}" + (f", uncommitted: {' '.join(dirty)}" if dirty else ", clean")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--peer", required=True, metavar="DIR",
                    help="a checkout of zehuilu/CBBA-Python, imported from DIR/lib at run time")
    ap.add_argument("--points", default="10x50,20x100,50x200,100x200", help="AGENTSxTASKS,...")
    ap.add_argument("--bundle", default="5,unbounded", help="bundle length bounds L, or unbounded")
    ap.add_argument("--seeds", default="0", help="e.g. 0, 0-4 or 0,3")
    ap.add_argument("--side", type=int, default=80, help="the open grid's side")
    ap.add_argument("--release", type=float, default=250.0,
                    help="release times s_j ~ U(0, RELEASE) (0: every task at time 0)")
    ap.add_argument("--window", default="open",
                    help="deadline = release + WINDOW; open = 1e6 (objectives agree)")
    ap.add_argument("--lam", type=float, default=0.1, help="discount λ on both sides")
    ap.add_argument("--value", type=float, default=100.0, help="the peer's task value")
    args = ap.parse_args()
    window = OPEN_WINDOW if args.window == "open" else float(args.window)
    if not window > 0:
        raise SystemExit("--window: must be open or > 0")
    peer = load_peer(args.peer)
    console = Console(width=260)
    console.print(f"gcbha from {ours_source()}")
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    console.print(f"peer {args.peer} at {peer.commit}; grid {args.side}x{args.side}, releases "
                  f"U(0, {args.release:g}), window {args.window}, λ {args.lam:g}, speed 1, "
                  f"value {args.value:g}; nice {os.nice(0)}; load average (1, 5, 15 min) {load}")
    # warm-up, not shown: the first allocate() imports its allocator module, numpy warms up
    run_row(peer, make_problem(3, 6, 0, args.side, args.release, window, args.value, args.lam),
            "unbounded")
    rows = []
    for n, m in parse_points(args.points):
        for bundle in parse_bundles(args.bundle):
            for seed in parse_seeds(args.seeds):
                p = make_problem(n, m, seed, args.side, args.release, window, args.value,
                                 args.lam)
                row = run_row(peer, p, bundle)
                rows.append(row)
                console.print(f"  {row.point} {row.bundle} seed {seed}: peer "
                              f"{row.peer_wall:.3f} s, ours {row.ours_wall:.3f} s, "
                              f"score ratio {row.ours_reward / row.peer_reward:.4f}"
                              if row.peer_reward else f"  {row.point} {row.bundle}: done")
    console.print(table(rows))
    for name, text in COLUMNS:
        console.print(f"  {name:>9}: {text}")
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    console.print(f"load average (1, 5, 15 min) at the end: {load}; {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
