"""What the benches that measure an older checkout alongside (`--old DIR`) share."""
from __future__ import annotations


def argv_without_old(argv: list[str]) -> list[str]:
    """The command line with `--old DIR` / `--old=DIR` taken out: the child that measures
    the older checkout runs the same bench without it."""
    rest, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--old":
            skip = True
        elif not a.startswith("--old="):
            rest.append(a)
    return rest
