"""The documents a newcomer reads: README's commands are the ones CI runs, every link leads
to a file, and docs/cli.md has a section for every command naming each of its flags."""
from __future__ import annotations

import argparse
import importlib.util
import re
from pathlib import Path

import pytest

from gcbha.main import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]
README_LINES = 100
LINK = re.compile(r"\]\(([^)#\s]+)[^)]*\)")


def _read(name: str) -> str:
    return (ROOT / name).read_text(encoding="utf-8")


def test_readme_is_short():
    assert len(_read("README.md").splitlines()) <= README_LINES


def test_readme_test_command_is_what_ci_runs():
    ci = [line for line in _read(".ci/run").splitlines() if line.strip()]
    assert ci[-1] == "python -m pytest"
    assert "pip install '.[test]' && python -m pytest" in _read("README.md").splitlines()


@pytest.mark.parametrize("name", ["README.md", "RESULTS.md", "ARCHITECTURE.md",
                                  *sorted(str(p.relative_to(ROOT))
                                          for p in (ROOT / "docs").rglob("*.md"))])
def test_every_relative_link_leads_to_a_file(name):
    here = (ROOT / name).parent
    missing = [target for target in LINK.findall(_read(name))
               if "://" not in target and not (here / target).exists()]
    assert missing == []


def _commands() -> list[tuple[str, argparse.ArgumentParser]]:
    """(`swarm`, `experiment exp1`, ...) with their parsers: the leaves of the command tree."""
    found = []
    for command in sorted(COMMANDS):
        sub = next(a for a in build_parser(command)._actions  # noqa: SLF001
                   if isinstance(a, argparse._SubParsersAction))  # noqa: SLF001
        todo = [(command, sub.choices[command])]
        while todo:
            name, parser = todo.pop()
            nested = [a for a in parser._actions  # noqa: SLF001
                      if isinstance(a, argparse._SubParsersAction)]  # noqa: SLF001
            if not nested:
                found.append((name, parser))
            for action in nested:
                todo += [(f"{name} {child}", p) for child, p in action.choices.items()]
    return found


@pytest.mark.parametrize("name,parser", _commands(), ids=lambda x: x if isinstance(x, str)
                         else "")
def test_cli_reference_names_every_flag_of_every_command(name, parser):
    sections = re.split(r"^## ", _read("docs/cli.md"), flags=re.M)
    section = next((s for s in sections if s.split("\n", 1)[0].strip() == name), None)
    assert section is not None, f"docs/cli.md has no section '## {name}'"
    flags = {o for a in parser._actions for o in a.option_strings}  # noqa: SLF001
    missing = sorted(f for f in flags if not re.search(rf"(?<![\w-]){re.escape(f)}(?![\w-])",
                                                       section))
    assert missing == []


def test_cli_reference_shows_each_commands_current_help():
    spec = importlib.util.spec_from_file_location("cli_help", ROOT / "docs" / "cli_help.py")
    cli_help = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli_help)
    _, stale = cli_help.refreshed(_read("docs/cli.md"))
    assert stale == [], "run `python docs/cli_help.py` to refresh docs/cli.md"


def test_the_protocol_table_is_the_protocol_in_code():
    """docs/protocol.md names every message type of `swarm.protocol.MESSAGES` (and no other)
    with its topic and sender; the code joins exactly the bodies their owners register."""
    from gcbha.agents.protocol import BODIES as ROBOTS
    from gcbha.swarm.protocol import MESSAGES, PROTOCOL
    from gcbha.swarm.summary import BODIES as PROCESSES

    assert dict(PROTOCOL) == {**ROBOTS, **PROCESSES}
    rows = {}
    for line in _read("docs/protocol.md").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 6 and cells[0].startswith("`"):
            rows[cells[0].strip("`")] = (cells[1].split("`")[1], cells[2])
    assert set(rows) == set(PROTOCOL)
    for m in MESSAGES:
        topic, sender = rows[m.name]
        assert topic == m.topic, m.name
        assert m.sender.value in sender, m.name
