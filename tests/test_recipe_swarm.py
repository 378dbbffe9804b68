"""docs/deployment.md's recipe for a swarm started by hand across machines, run as separate OS
processes on this one: a router, robots and the planner started by hand, then the launcher
that starts the remaining robots, waits for everyone and writes the report."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from gcbha.scenarios.formats import load_instance

from swarms import check_run

pytestmark = [pytest.mark.zenoh, pytest.mark.slow]

SHARED = ["--time-unit", "0.05", "--seed", "1"]  # the same in every process
# every message through the router, as across machines behind NAT (the recipe's)
CLIENT = ["--mode", "client"]
ENV = {**os.environ, "RUST_LOG": "error", "PYTHONUNBUFFERED": "1",
       "GCBHA_SWARM_KEY": "the same key on every machine, as the recipe exports it"}


def _gcbha(log, *argv: str) -> subprocess.Popen:
    """`gcbha ARGV` as its own process; stderr to `log` (a pipe nobody reads could fill)."""
    with log.open("w") as err:  # the child keeps its own copy of the descriptor
        return subprocess.Popen([sys.executable, "-m", "gcbha", *argv], stdout=subprocess.PIPE,
                                stderr=err, text=True, env=ENV)


def _first_line(proc: subprocess.Popen, timeout: float = 120.0) -> str:
    """The process's first line of stdout, or '' if none comes in time (never hangs)."""
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout)
    return got[0].strip() if got else ""


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_hand_started_router_robots_and_planner_then_the_launcher(tmp_path):
    inst, report = tmp_path / "inst.json", tmp_path / "r.json"
    made = subprocess.run([sys.executable, "-m", "gcbha", "instance", "--seed", "1",
                           "--agents", "3", "--tasks", "3", "-o", str(inst)],
                          capture_output=True, text=True, env=ENV, timeout=120)
    assert made.returncode == 0, made.stderr
    started: list[subprocess.Popen] = []
    try:
        # machine A: the router; its endpoint is the first line it prints
        router = _gcbha(tmp_path / "router.err", "router", "--port", "0")
        started.append(router)
        endpoint = _first_line(router)
        assert endpoint.startswith("tcp/"), (tmp_path / "router.err").read_text()
        # machine B: robots 1 and 2 in one process; machine C: the planner
        robots = _gcbha(tmp_path / "robots.err", "agent", "--ids", "1,2", "--router", endpoint,
                        "--instance", str(inst), *CLIENT, *SHARED)
        planner = _gcbha(tmp_path / "planner.err", "planner", "--router", endpoint,
                         "--instance", str(inst), *CLIENT, *SHARED)
        started += [robots, planner]
        for proc, name, ready in ((robots, "robots", "READY robots 1,2"),
                                  (planner, "planner", "READY planner")):
            assert _first_line(proc) == ready, (tmp_path / f"{name}.err").read_text()
        # machine A: the launcher starts robot 0, waits for 1, 2 and the planner, and runs
        launcher = subprocess.run(
            [sys.executable, "-m", "gcbha", "swarm", "--instance", str(inst), "--transport",
             "zenoh", "--router", endpoint, "--zenoh-mode", "client",
             "--external-agents", "1,2", "--external-planner",
             "--run-dir", str(tmp_path / "run"), "--report", str(report), "--quiet", *SHARED],
            capture_output=True, text=True, env=ENV, timeout=300)
        assert launcher.returncode == 0, launcher.stderr
        # the launcher's stop ends the hand-started processes too
        deadline = time.monotonic() + 30
        for proc, name in ((robots, "robots"), (planner, "planner")):
            proc.wait(timeout=max(1.0, deadline - time.monotonic()))
            assert proc.returncode == 0, (tmp_path / f"{name}.err").read_text()
    finally:
        for proc in reversed(started):
            _stop(proc)
    doc = json.loads(report.read_text())
    assert doc["format"] == "gcbha.report/1"
    assert sorted(v["agent"] for v in doc["final_views"]) == [0, 1, 2]
    assert doc["stats"]["processes"] == 1  # only robot 0 was started by the launcher
    check_run(doc, load_instance(inst), some_delivered=True)
