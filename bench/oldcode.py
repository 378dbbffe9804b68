"""What the benches that measure an older checkout alongside (`--old DIR`) share."""
from __future__ import annotations

from pathlib import Path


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


def package_of(checkout: str, into: Path) -> Path:
    """The checkout's folders under the package names of pyproject.toml's package-dir."""
    root = into / "gcbha"
    root.mkdir(parents=True)
    for sub in ("scenarios", "planner", "agents", "transport", "swarm", "experiments"):
        (root / sub).symlink_to(Path(checkout).resolve() / sub)
    for f in (Path(checkout).resolve() / "bin").glob("*.py"):
        (root / f.name).symlink_to(f)
    return into
