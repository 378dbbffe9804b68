"""Refresh the `--help` blocks of docs/cli.md from the commands themselves.

    python docs/cli_help.py           rewrite every block that differs
    python docs/cli_help.py --check   list the stale blocks, exit 1 if there are any

Each section `## COMMAND [SUB]` of docs/cli.md ends with one fenced block holding
`gcbha COMMAND [SUB] --help` as printed at `COLUMNS` columns; the prose above it is written
by hand and left alone.
"""
from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

COLUMNS = "96"
CLI_MD = Path(__file__).resolve().parent / "cli.md"
SECTION = re.compile(r"^## (?P<name>[a-z][a-z0-9 -]*)\n(?P<body>.*?)(?=^## |\Z)", re.M | re.S)
BLOCK = re.compile(r"```\n(?P<help>usage: gcbha .*?)\n```", re.S)


def command_help(name: str) -> str:
    """`gcbha NAME --help` (NAME: `swarm`, `experiment exp1`, ...) as the command prints it."""
    from gcbha.main import build_parser

    words = name.split()
    parser = build_parser(words[0])
    for word in words:
        sub = next(a for a in parser._actions  # noqa: SLF001 - argparse has no public walk
                   if isinstance(a, argparse._SubParsersAction))  # noqa: SLF001
        parser = sub.choices[word]
    before = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = COLUMNS  # argparse wraps to the terminal's width
    try:
        return parser.format_help().rstrip()
    finally:
        if before is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = before


def refreshed(text: str) -> tuple[str, list[str]]:
    """`text` with every section's help block replaced by its command's help, and the
    names of the sections whose block changed."""
    stale: list[str] = []

    def section(m: re.Match) -> str:
        name, body = m["name"].strip(), m["body"]
        block = BLOCK.search(body)
        if block is None:
            return m[0]
        now = command_help(name)
        if block["help"] == now:
            return m[0]
        stale.append(name)
        return (f"## {m['name']}\n" + body[:block.start("help")] + now
                + body[block.end("help"):])

    return SECTION.sub(section, text), stale


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--check", action="store_true", help="only list stale blocks (exit 1)")
    args = p.parse_args(argv)
    text, stale = refreshed(CLI_MD.read_text(encoding="utf-8"))
    if args.check:
        for name in stale:
            print(f"{CLI_MD}: the help of '{name}' is stale", file=sys.stderr)
        return 1 if stale else 0
    if stale:
        CLI_MD.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
