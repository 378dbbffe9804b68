"""The real command line given what a careless or hostile user gives it: meaningless flag
values, flags that would change nothing, outputs that cannot be written or are not files,
inputs that are not regular files, process commands pointed at nothing. Each is refused in
one line naming the flag or file (exit 2, no traceback, no hang), writes nothing, leaves no
temporary file, and never replaces a device or a pipe with a regular file.
(The files' contents are held to their bounds in test_bounds.py; signals: test_zenoh_swarm.py.)"""
from __future__ import annotations

import errno
import json
import os
import resource
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from gcbha.scenarios.formats import save_instance
from gcbha.scenarios.generate import seeded_instance
from gcbha.scenarios.output import OutputError, check_output, write_text, writing
from gcbha.transport.zenoh import free_port

MICRO = Path(__file__).parent / "data" / "movingai" / "micro"
TIMEOUT_S = 30  # far above any refusal: a run into it is a hang


def gcbha(*args: str, timeout: float = TIMEOUT_S, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcbha", *args], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, "RUST_LOG": "error",
                                                           "GCBHA_SWARM_KEY": "k"}, **kw)


def refused(out: subprocess.CompletedProcess, *words: str) -> str:
    """Exit 2, one line on stderr naming `words`, no traceback."""
    err = out.stderr.strip()
    assert out.returncode == 2, (out.returncode, err)
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert all(w in err for w in words), err
    return err


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """An instance and an allocation of it."""
    tmp = tmp_path_factory.mktemp("bad")
    save_instance(seeded_instance(1, 4, 6), tmp / "i.json")
    out = gcbha("allocate", str(tmp / "i.json"), "--quiet", "-o", str(tmp / "a.json"))
    assert out.returncode == 0, out.stderr
    return tmp


# --- flag values --------------------------------------------------------------------------
FLAG_CASES = [
    (["swarm", "--time-unit", "0", "--realtime"], "--time-unit"),
    (["swarm", "--time-unit", "1e-300"], "--time-unit"),
    (["swarm", "--radio", "range:0"], "--radio"),
    (["swarm", "--radio", "range:nan"], "--radio"),
    (["swarm", "--radio", "range:10,walls"], "--radio"),
    (["swarm", "--radio", "near"], "--radio"),
    (["swarm", "--dead-after", "-1"], "--dead-after"),
    (["swarm", "--group", "nan"], "--group"),
    (["swarm", "--time-limit", "inf"], "--time-limit"),
    (["swarm", "--loss", "1.5"], "--loss"),
    (["swarm", "--delay", "-3"], "--delay"),
    (["swarm", "--seed", "-1"], "--seed"),
    (["swarm", "--agents", "0"], "--agents"),
    (["swarm", "--tasks", "1e3"], "--tasks"),
    (["swarm", "--arrivals", "poisson:1e308"], "--arrivals"),
    (["swarm", "--arrivals", "poisson:1e-300"], "--arrivals"),
    (["swarm", "--arrivals", "uniform:2"], "--arrivals"),
    (["swarm", "--arrivals", "poisson:1", "--horizon", "nan"], "--horizon"),
    (["swarm", "--transport", "zenoh", "--startup-timeout", "-1"], "--startup-timeout"),
    (["swarm", "--transport", "zenoh", "--agents-per-process", "0"], "--agents-per-process"),
    (["swarm", "--transport", "zenoh", "--router", "localhost"], "--router"),
    (["swarm", "--transport", "zenoh", "--external-agents", "a,b"], "--external-agents"),
    (["allocate", "{i}", "--max-trips", "-1"], "--max-trips"),
    (["allocate", "{i}", "--max-rounds", "0"], "--max-rounds"),
    (["allocate", "{i}", "--group", "-inf"], "--group"),
    (["plan", "{i}", "{a}", "--time-limit", "nan", "-o", "{tmp}/p.json"], "--time-limit"),
    (["plan", "{i}", "{a}", "--node-limit", "-1", "-o", "{tmp}/p.json"], "--node-limit"),
    (["plan", "{i}", "{a}", "--w", "0.5", "-o", "{tmp}/p.json"], "--w"),
    (["distance", "{i}", "--estimator", "exact", "--pairs", "{i}", "--size", "0"], "--size"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--lambda", "0",
      "-o", "{tmp}/o.json"], "--lambda"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--small-speed", "0",
      "-o", "{tmp}/o.json"], "--small-speed"),
    (["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "--slack", "nan",
      "-o", "{tmp}/o.json"], "--slack"),
    (["mapf", str(MICRO / "rand8x8_s1.map"), str(MICRO / "rand8x8_s1.scen"), "--agents", "0"],
     "--agents"),
    (["experiment", "exp1", "--reps", "0"], "--reps"),
    (["experiment", "exp2", "--jobs", "0"], "--jobs"),
    (["experiment", "run", "{i}", "--time-limit", "0", "-o", "{tmp}/r.json"], "--time-limit"),
    (["agent", "--ids", "1", "--router", "tcp/127.0.0.1:7447", "--instance", "{i}",
      "--lease", "0"], "--lease"),
    (["agent", "--ids", "1,x", "--router", "tcp/127.0.0.1:7447", "--instance", "{i}"], "--ids"),
    (["agent", "--id", "1", "--router", "tcp/127.0.0.1:7447", "--instance", "{i}",
      "--pos", "1:3"], "--pos"),
    (["planner", "--router", "tcp/127.0.0.1:7447", "--instance", "{i}", "--time-unit", "nan"],
     "--time-unit"),
    (["planner", "--router", "tcp/127.0.0.1:99999", "--instance", "{i}"], "--router"),
    (["planner", "--router", "tcp/127.0.0.1:7447", "--instance", "{i}", "--swarm", "a/b"],
     "--swarm"),
    (["router", "--lease", "0"], "--lease"),
    (["router", "--also-listen", "garbage"], "--also-listen"),
    (["router", "--port", "70000"], "--port"),
]


@pytest.mark.parametrize("argv, flag", FLAG_CASES, ids=[" ".join(c[0][:3]) + " " + c[1]
                                                        for c in FLAG_CASES])
def test_a_meaningless_flag_value_is_refused_before_any_work(files, argv, flag):
    args = [a.format(i=files / "i.json", a=files / "a.json", tmp=files) for a in argv]
    before = sorted(p.name for p in files.iterdir())
    err = refused(gcbha(*args), f"argument {flag}", "(see gcbha ")
    assert err.startswith(f"gcbha {args[0]}") and err.endswith("--help)")
    assert sorted(p.name for p in files.iterdir()) == before  # nothing written


@pytest.mark.parametrize("argv, flag, why", [
    (["swarm", "--instance", "{i}", "--agents", "5"], "--agents", "not with --instance"),
    (["swarm", "--instance", "{i}", "--tasks", "0"], "--tasks", "not with --instance"),
    (["swarm", "--horizon", "5"], "--horizon", "only with --arrivals"),
    (["swarm", "--router", "tcp/127.0.0.1:7447"], "--router", "only with --transport zenoh"),
    (["swarm", "--run-dir", "{tmp}/run"], "--run-dir", "only with --transport zenoh"),
    (["swarm", "--transport", "zenoh", "--realtime"], "--realtime", "not with --transport"),
    (["experiment", "run", "{i}", "--allocate-only", "--solver", "cbs", "-o", "{tmp}/x.json"],
     "--solver", "not with --allocate-only"),
])
def test_a_flag_that_would_change_nothing_is_refused(files, argv, flag, why):
    args = [a.format(i=files / "i.json", tmp=files) for a in argv]
    refused(gcbha(*args), f"argument {flag}", why)
    assert not (files / "run").exists() and not (files / "x.json").exists()


@pytest.mark.parametrize("argv, words", [
    (["swarm", "--bogus"], ["unrecognized arguments: --bogus", "gcbha swarm --help"]),
    (["plan"], ["required", "gcbha plan --help"]),
    (["experiment"], ["required", "gcbha experiment --help"]),
    (["render", "x.json", "--kind", "movie", "-o", "x.png"], ["--kind", "invalid choice"]),
    (["frobnicate"], ["invalid choice", "gcbha --help"]),
])
def test_argparse_errors_are_one_line_with_a_hint(argv, words):
    out = gcbha(*argv)
    refused(out, *words)
    assert "usage:" not in out.stderr


# --- outputs ------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["allocate", "{i}", "--quiet", "-o", "{out}"],
    ["instance", "--seed", "1", "--agents", "3", "--tasks", "3", "-o", "{out}"],
    ["plan", "{i}", "{a}", "-o", "{out}"],
    ["experiment", "run", "{i}", "--allocate-only", "-o", "{out}"],
    ["render", "{a}", "--instance", "{i}", "-o", "{out}"],
    ["swarm", "--agents", "3", "--tasks", "3", "--quiet", "--report", "{out}"],
    ["swarm", "--agents", "3", "--tasks", "3", "--quiet", "--save-instance", "{out}"],
    ["mapf", str(MICRO / "rand8x8_s1.map"), str(MICRO / "rand8x8_s1.scen"), "--agents", "2",
     "--paths", "{out}"],
])
def test_an_output_nobody_could_write_is_refused_before_any_work(files, argv):
    output_refused(files, argv, "missing folder")


@pytest.mark.parametrize("where", ["a folder", "through a file"])
def test_an_output_that_is_a_folder_or_under_a_file_is_refused(files, where):
    output_refused(files, ["allocate", "{i}", "--quiet", "-o", "{out}"], where)


def output_refused(files: Path, argv: list[str], where: str) -> None:
    out = {"missing folder": files / "no" / "such" / "a.json", "a folder": files,
           "through a file": files / "i.json" / "a.json"}[where]
    args = [a.format(i=files / "i.json", a=files / "a.json", out=out) for a in argv]
    flag = next(a for a, b in zip(args, args[1:]) if b == str(out))
    err = refused(gcbha(*args), flag, str(out), "cannot write")
    assert "Traceback" not in err and not (files / "no").exists() and not leftovers(files)


def test_a_character_device_is_written_in_place_never_replaced(files):
    for device in ("/dev/null", "/dev/full"):
        before = os.stat(device)
        assert stat.S_ISCHR(before.st_mode)
        out = gcbha("allocate", str(files / "i.json"), "--quiet", "-o", device)
        if device == "/dev/null":
            assert out.returncode == 0, out.stderr
        else:  # a write that fails on the device itself: one line, the device untouched
            refused(out, "/dev/full: cannot write: No space left on device")
        after = os.stat(device)
        assert stat.S_ISCHR(after.st_mode) and after.st_rdev == before.st_rdev
        assert after.st_ino == before.st_ino
    assert not leftovers(Path("/dev"))


def test_a_named_pipe_is_written_in_place_or_refused_never_replaced(files, tmp_path):
    fifo = tmp_path / "out.json"
    os.mkfifo(fifo)
    refused(gcbha("allocate", str(files / "i.json"), "--quiet", "-o", str(fifo)),
            str(fifo), "a named pipe nobody reads")
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and not leftovers(tmp_path)
    got: list[bytes] = []

    def read() -> None:
        with open(fifo, "rb") as f:  # blocks until the writer opens it
            got.append(f.read())

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 10
    out = None
    while time.monotonic() < deadline:  # the reader must have opened its end first
        out = gcbha("allocate", str(files / "i.json"), "--quiet", "-o", str(fifo))
        if out.returncode == 0:
            break
        time.sleep(0.1)
    assert out is not None and out.returncode == 0, out.stderr
    reader.join(10)
    assert json.loads(got[0])["format"] == "gcbha.allocation/1"
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and not leftovers(tmp_path)


def test_dash_is_standard_output(files):
    out = gcbha("allocate", str(files / "i.json"), "--quiet", "-o", "-")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["format"] == "gcbha.allocation/1"
    assert not (files / "-").exists() and not Path("-").exists()


def _file_size_limit(limit: int):
    def apply() -> None:  # in the child: writes beyond `limit` bytes fail with EFBIG
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return apply


def test_a_write_that_fails_midway_leaves_the_old_file_and_no_temporary(tmp_path, files):
    """A full disk (here: a file-size limit, EFBIG) in the middle of the atomic write."""
    target = tmp_path / "inst.json"
    target.write_text("the old file\n")
    out = gcbha("instance", "--seed", "1", "--agents", "20", "--tasks", "40", "-o", str(target),
                preexec_fn=_file_size_limit(4096))
    refused(out, str(target), "cannot write", "File too large")
    assert target.read_text() == "the old file\n" and not leftovers(tmp_path)
    out = gcbha("allocate", str(files / "i.json"), "--quiet", "-o", str(tmp_path / "new.json"),
                preexec_fn=_file_size_limit(1024))
    refused(out, "new.json", "File too large")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["inst.json"]


def test_the_writer_keeps_the_old_file_whatever_fails(tmp_path, monkeypatch):
    target = tmp_path / "t.txt"
    target.write_text("old")
    os.chmod(target, 0o640)
    with pytest.raises(ZeroDivisionError):
        with writing(target) as f:
            f.write(b"half")
            1 / 0
    assert target.read_text() == "old" and not leftovers(tmp_path)

    def no_space(*_):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with monkeypatch.context() as m:
        m.setattr(os, "replace", no_space)
        with pytest.raises(OutputError, match="t.txt: cannot write: No space left on device"):
            write_text(target, "new")
    assert target.read_text() == "old" and not leftovers(tmp_path)
    write_text(target, "new")
    assert target.read_text() == "new" and stat.S_IMODE(os.stat(target).st_mode) == 0o640
    link = tmp_path / "link.txt"
    link.symlink_to(target)
    write_text(link, "through the link")
    assert link.is_symlink() and target.read_text() == "through the link"


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_an_unwritable_folder_is_refused(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="is not writable"):
            check_output(folder / "x.json")
    finally:
        folder.chmod(0o755)


# --- inputs that are not regular files -----------------------------------------------------
@pytest.mark.parametrize("argv, name", [
    (["mapf", str(MICRO / "rand8x8_s1.map"), "{p}", "--agents", "1"], "in.scen"),
    (["swarm", "--agents", "3", "--tasks", "3", "--quiet", "--scenario", "{p}"], "in.toml"),
    (["agent", "--ids", "1", "--router", "tcp/127.0.0.1:7447", "--instance", "{i}",
      "--faults", "{p}"], "in.json"),
    (["planner", "--router", "tcp/127.0.0.1:7447", "--instance", "{i}", "--scenario", "{p}"],
     "in.toml"),
    (["experiment", "exp1", "--from-csv", "{p}", "--out", "{tmp}/exp"], "in.csv"),
    (["mapf", "{p}", str(MICRO / "rand8x8_s1.scen"), "--agents", "1"], "in.map"),
])
def test_an_input_that_is_a_named_pipe_is_refused_at_once(files, tmp_path, argv, name):
    not_a_file_refused(files, tmp_path, argv, name, "fifo")


@pytest.mark.parametrize("argv, name", [
    (["mapf", str(MICRO / "rand8x8_s1.map"), "{p}", "--agents", "1"], "in.scen"),
    (["swarm", "--agents", "3", "--tasks", "3", "--quiet", "--scenario", "{p}"], "in.toml"),
])
def test_an_input_that_is_a_folder_is_refused(files, tmp_path, argv, name):
    not_a_file_refused(files, tmp_path, argv, name, "folder")


def not_a_file_refused(files: Path, tmp_path: Path, argv: list[str], name: str,
                       kind: str) -> None:
    path = tmp_path / name
    os.mkfifo(path) if kind == "fifo" else path.mkdir()
    args = [a.format(p=path, i=files / "i.json", tmp=tmp_path) for a in argv]
    began = time.monotonic()
    refused(gcbha(*args), name, "is not a regular file" if kind == "fifo" else "directory")
    assert time.monotonic() - began < 10


# --- the process commands -----------------------------------------------------------------
@pytest.mark.parametrize("argv, words", [
    (["agent", "--ids", "1", "--instance", "{bad}"], ["gcbha agent: ", "bad.json: line 1"]),
    (["planner", "--instance", "{bad}"], ["gcbha planner: ", "bad.json: line 1"]),
    (["agent", "--ids", "1", "--instance", "{missing}"], ["missing.json: file: cannot read"]),
    (["agent", "--ids", "99", "--instance", "{i}"], ["no robot 99"]),
    (["agent", "--ids", "1", "--instance", "{i}", "--scenario", "nosuch"],
     ["nosuch: no such file or built-in scenario"]),
    (["planner", "--instance", "{i}", "--faults", "{bad}"], ["bad.json: line 1"]),
])
def test_the_process_commands_refuse_bad_inputs_in_one_line(files, tmp_path, argv, words):
    (tmp_path / "bad.json").write_text("{nope")
    args = [a.format(bad=tmp_path / "bad.json", missing=tmp_path / "missing.json",
                     i=files / "i.json") for a in argv]
    refused(gcbha(*args[:1], "--router", "tcp/127.0.0.1:7447", *args[1:]), *words)


@pytest.mark.zenoh
@pytest.mark.parametrize("role", ["agent", "planner"])
def test_a_process_pointed_at_no_router_fails_within_seconds(files, role):
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    ids = ["--ids", "1"] if role == "agent" else []
    began = time.monotonic()
    out = gcbha(role, *ids, "--router", endpoint, "--instance", str(files / "i.json"))
    assert time.monotonic() - began < 15
    err = out.stderr.strip()
    assert out.returncode == 1 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert f"no router answered at {endpoint}" in err and "READY" not in out.stdout


@pytest.mark.zenoh
def test_the_router_refuses_an_address_it_cannot_listen_on_in_one_line():
    out = gcbha("router", "--also-listen", "tcp/192.0.2.1:7447")  # TEST-NET-1: not ours
    refused(out, "router: ", "192.0.2.1")
