"""The fork server robot processes come from (swarm/forkserver.py): a child is a `gcbha agent`
process with the stdin, log, environment and exit status a spawned one has. Each test kills
only the processes it started, by pid."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcbha.scenarios.formats import save_instance
from gcbha.scenarios.generate import generate_instance
from gcbha.scenarios.warehouse import Layout
from gcbha.swarm.forkclient import ForkServer
from gcbha.swarm.forkserver import PRELOAD, main as server_main

pytestmark = pytest.mark.zenoh

LAYOUT = Layout(x0=4, y0=2, l=6, w=9, h=4, thickness=1, columns=3, rows=4, width=32, height=18)


@pytest.fixture
def server(tmp_path):
    log = open(tmp_path / "forkserver.log", "w")
    srv = ForkServer(sys.executable, dict(os.environ), log, str(tmp_path))
    yield srv
    srv.close()
    log.close()


def _spawn(server: ForkServer, tmp_path: Path, name: str, argv: list[str], env=None):
    log = open(tmp_path / f"{name}.log", "w")
    r, w = os.pipe()
    try:
        child = server.spawn(argv, env or dict(os.environ), r, log)
    finally:
        os.close(r)
    child.stdin = os.fdopen(w, "wb")
    return child, log


def test_a_child_exits_with_its_status_and_writes_its_log(server, tmp_path):
    child, log = _spawn(server, tmp_path, "bad", ["agent"])  # no router: refused, exit 2
    assert child.wait(60) == 2
    log.close()
    assert "the following arguments are required" in (tmp_path / "bad.log").read_text()


def test_a_killed_child_reports_the_signal_and_its_sibling_runs_on(server, tmp_path):
    inst = tmp_path / "inst.json"
    save_instance(generate_instance(np.random.default_rng(1), 2, 2, layout=LAYOUT), inst)
    # (no router answers there: each keeps trying to reach it, until killed)
    argv = ["agent", "--ids", "0", "--router=tcp/127.0.0.1:9", "--instance", str(inst),
            "--mode", "client", "--time-unit", "0.05"]
    env = {**os.environ, "GCBHA_SWARM_KEY": "forkserver-test-key", "RUST_LOG": "error"}
    doomed, log1 = _spawn(server, tmp_path, "doomed", argv, env)
    other, log2 = _spawn(server, tmp_path, "other", argv, env)
    try:
        assert doomed.pid != other.pid and doomed.poll() is None and other.poll() is None
        doomed.kill()
        assert doomed.wait(60) == -signal.SIGKILL
        assert other.poll() is None
        helped, log3 = _spawn(server, tmp_path, "help", ["agent", "--help"])
        assert helped.wait(60) == 0
        log3.close()
        assert "--ids" in (tmp_path / "help.log").read_text()
    finally:
        for c in (doomed, other):
            if c.poll() is None:
                os.kill(c.pid, signal.SIGKILL)
                c.wait(60)
        log1.close()
        log2.close()


def test_the_server_refuses_a_bad_command_line(capsys):
    assert server_main(["x"]) == 2
    assert "usage" in capsys.readouterr().err


def test_a_robot_process_imports_none_of_scipys_packages():
    """What the server preloads is all a robot needs, and none of scipy's packages is part
    of it (they were a third of a robot process's resident memory; breadth-first search and
    component labelling are numpy's, scenarios/grid.py). numba reads scipy's version on
    import, which loads its top level and a few private helpers, no package."""
    code = (f"import importlib, sys\nfor m in {PRELOAD!r}: importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    loaded = eval(done.stdout)
    assert not [m for m in loaded if m.split(".")[1:2] and not m.split(".")[1].startswith("_")
                and m != "scipy.version"], loaded
