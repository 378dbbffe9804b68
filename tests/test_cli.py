"""The `gcbha` program itself: quick help, every flag explained, version, logging, router."""
from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import subprocess
import sys

import pytest

from gcbha.main import COMMANDS, build_parser, main

HEAVY = ("matplotlib", "scipy")


def _modules_after(argv: list[str]) -> dict:
    """Run `gcbha ARGV` in a fresh interpreter; the exit code, stdout and heavy imports."""
    probe = ("import json, sys\n"
             "from gcbha.main import main\n"
             "try:\n    code = main(sys.argv[1:])\nexcept SystemExit as e:\n    code = e.code\n"
             f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
             "print(json.dumps({'code': code, 'heavy': heavy}), file=sys.stderr)\n")
    out = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True,
                         timeout=60)
    return {**json.loads(out.stderr.strip().splitlines()[-1]), "stdout": out.stdout}


@pytest.mark.parametrize("argv", [["--help"], ["instance", "--help"], ["router", "--help"]])
def test_help_imports_neither_matplotlib_nor_scipy(argv):
    seen = _modules_after(argv)
    assert seen["code"] == 0
    assert "usage: gcbha" in seen["stdout"]
    assert seen["heavy"] == []


def test_top_level_help_lists_every_command_with_its_summary():
    text = build_parser().format_help()
    for name, (_, summary) in COMMANDS.items():
        assert f"{name} " in text and summary in text


def test_the_summaries_listed_are_the_commands_own():
    """`gcbha --help` lists commands without importing them; what it lists must be what the
    command's module registers."""
    for name, (module, summary) in COMMANDS.items():
        parser = argparse.ArgumentParser()
        sub = parser.add_subparsers()
        importlib.import_module(module).register(sub)
        own = {a.dest: a.help for a in sub._choices_actions}  # noqa: SLF001
        assert own.get(name) == summary, name


def _parsers(parser: argparse.ArgumentParser, prefix: str):
    yield prefix, parser
    for action in parser._actions:  # noqa: SLF001
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            for name, child in action.choices.items():
                yield from _parsers(child, f"{prefix} {name}")


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_flag_of_every_command_has_help(command):
    sub = next(a for a in build_parser(command)._actions  # noqa: SLF001
               if isinstance(a, argparse._SubParsersAction))  # noqa: SLF001
    missing = [f"{where}: {action.option_strings or action.dest}"
               for where, parser in _parsers(sub.choices[command], command)
               for action in parser._actions  # noqa: SLF001
               if not isinstance(action, argparse._SubParsersAction)  # noqa: SLF001
               and not action.help]
    assert missing == []


def test_help_shows_defaults(capsys):
    assert main(["instance", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 0.1)" in text          # --large-agents
    assert "(default: None)" not in text     # unset options say nothing


def test_version_and_python_dash_m():
    from importlib.metadata import version

    for cmd in (["gcbha"], [sys.executable, "-m", "gcbha"]):
        out = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0
        assert out.stdout.strip() == f"gcbha {version('gcbha')}"


@pytest.mark.parametrize("argv, level", [
    ([], "WARNING"), (["-v"], "INFO"), (["-vv"], "DEBUG"), (["--log-level", "error"], "ERROR"),
    (["-vv", "--log-level", "warning"], "WARNING"),
    (["@show", "--log-level", "debug"], "DEBUG"),   # after the command as well
    (["-v", "@show", "--log-level", "error"], "ERROR"),
])
def test_log_level(argv, level, tmp_path):
    """Logging is configured once, from -v/--log-level, before or after the command."""
    argv = [("show" if a == "@show" else a) for a in argv]
    if "show" not in argv:
        argv.append("show")
    argv.append(str(tmp_path / "none.json"))
    probe = ("import logging, sys\n"
             "from gcbha.main import build_parser, configure_logging, _command_of\n"
             "argv = sys.argv[1:]\n"
             "configure_logging(build_parser(_command_of(argv)).parse_args(argv))\n"
             "print(logging.getLevelName(logging.getLogger().level))\n")
    out = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == level


def test_bad_command_and_bad_log_level_are_one_error_each(capsys):
    for argv in (["frobnicate"], ["--log-level", "loud", "show", "x.json"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and "error:" in err and len(err.splitlines()) == 1
        assert err.rstrip().endswith("--help)")


@pytest.mark.zenoh
def test_router_command_serves_and_stops_on_sigterm():
    proc = subprocess.Popen(["gcbha", "router", "--port", "0"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        endpoint = proc.stdout.readline().strip()
        assert endpoint.startswith("tcp/127.0.0.1:")
        assert int(endpoint.rsplit(":", 1)[1]) > 0
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.zenoh
def test_router_on_a_taken_port_or_a_bad_one_is_one_line():
    first = subprocess.Popen(["gcbha", "router"], stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        port = first.stdout.readline().strip().rsplit(":", 1)[1]
        for argv in (["--port", port], ["--port", "70000"]):
            out = subprocess.run(["gcbha", "router", *argv], capture_output=True, text=True,
                                 timeout=60)
            assert out.returncode == 2
            assert "Traceback" not in out.stderr and out.stderr.strip()
            assert len(out.stderr.strip().splitlines()) == 1 and argv[1] in out.stderr
    finally:
        first.send_signal(signal.SIGTERM)
        first.wait(timeout=30)


def test_no_machine_paths_in_the_repository():
    """Docs, benches and code run from any checkout: no absolute path of one machine."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True)
    if listed.returncode == 0:
        names = listed.stdout.decode().split("\0")
    else:  # an unpacked source tree: every file but the environment and caches
        skip = {".venv", ".git", "__pycache__", ".pytest_cache", ".hypothesis", "build", "dist"}
        names = [str(p.relative_to(root)) for p in root.rglob("*")
                 if p.is_file() and not skip & set(p.relative_to(root).parts)
                 and not any(part.endswith(".egg-info") for part in p.parts)]
    marks = ("/" + "work/", "/" + "root/", "/" + "home/")  # spelt apart: this file is listed
    found = []
    for name in names:
        path = root / name
        if not name or not path.is_file() or path.stat().st_size > 2_000_000:
            continue
        text = path.read_bytes()
        if b"\0" in text[:1024]:
            continue  # binary
        found += [f"{name}: {m}" for m in marks if m.encode() in text]
    assert found == []
