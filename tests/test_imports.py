"""The import graph of the packages: no cycle between modules, and no edge against the
one-way rule of ARCHITECTURE.md (`scenarios` <- `planner` <- `agents` <- `swarm`, `web`;
`experiments` uses `agents` and `planner`; `transport` stands apart). Imports are read with
`ast` from every module, at module level and inside functions alike."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# gcbha.<name> -> its folder (pyproject's package-dir; gcbha itself is bin/)
FOLDERS = {"scenarios": "scenarios", "planner": "planner", "agents": "agents",
           "transport": "transport", "swarm": "swarm", "experiments": "experiments", "web": "web"}
# what each package may import besides itself; `flags` is bin/flags.py, the one module of
# bin/ every package may use (the type and range of every flag); `main` assembles them all
ALLOWED = {
    "scenarios": {"flags"},
    "planner": {"scenarios", "flags"},
    "agents": {"scenarios", "planner", "transport", "flags"},  # transport: protocol's `Body`
    "transport": {"flags"},
    # web is the swarm's browser shell: the swarm's command line starts it, and it reads the
    # run loop's events (the module graph stays free of cycles)
    "swarm": {"scenarios", "planner", "agents", "transport", "web", "flags"},
    "web": {"scenarios", "planner", "agents", "transport", "swarm", "flags"},
    "experiments": {"scenarios", "planner", "agents", "flags"},
    "flags": {"scenarios"},
    "main": {"scenarios", "planner", "agents", "transport", "swarm", "experiments", "web",
             "flags"},
}
# edges against the rule that are known and being removed: (module, package it imports)
KNOWN_EXCEPTIONS: set[tuple[str, str]] = set()


def module_files() -> dict[str, Path]:
    """Every module of the project by its dotted name."""
    out: dict[str, Path] = {}
    for pkg, folder in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = path.relative_to(ROOT / folder).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(("gcbha", pkg, *parts))] = path
    for path in sorted((ROOT / "bin").glob("*.py")):
        name = path.stem
        out["gcbha" if name == "__init__" else f"gcbha.{name}"] = path
    return out


def imports_of(name: str, path: Path, modules: set[str]) -> set[str]:
    """The project's modules `name` imports anywhere in its file (`from pkg import mod`
    names the module `pkg.mod`; `from mod import obj` names `mod`)."""
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                if not is_package:
                    base = base[:-1]
                base = base[:len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in modules else source
                       for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:  # `import a.b.c` of a module a.b
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def layer(module: str) -> str:
    """The package of the rule a module belongs to."""
    parts = module.split(".")
    if len(parts) == 1 or parts[1] not in FOLDERS:
        return "flags" if module == "gcbha.flags" else "main"
    return parts[1]


def graph() -> dict[str, set[str]]:
    files = module_files()
    names = set(files)
    return {name: imports_of(name, path, names) for name, path in files.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def against_rule(edges: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Edges from one package to another that the rule does not allow."""
    bad = []
    for src, targets in sorted(edges.items()):
        for dst in sorted(targets):
            a, b = layer(src), layer(dst)
            if a != b and b not in ALLOWED[a] and (src, b) not in KNOWN_EXCEPTIONS:
                bad.append((src, dst))
    return bad


def test_the_checker_finds_a_cycle_and_an_upward_edge():
    edges = {"gcbha.swarm.a": {"gcbha.swarm.b"}, "gcbha.swarm.b": {"gcbha.swarm.c"},
             "gcbha.swarm.c": {"gcbha.swarm.a"}, "gcbha.agents.x": {"gcbha.swarm.a"},
             "gcbha.scenarios.y": set()}
    assert cycles(edges) == [["gcbha.swarm.a", "gcbha.swarm.b", "gcbha.swarm.c"]]
    assert against_rule(edges) == [("gcbha.agents.x", "gcbha.swarm.a")]


def test_the_checker_reads_imports_inside_functions(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("import os\n\ndef f():\n    from . import other\n"
                    "    from gcbha.agents.member import SwarmMember\n")
    modules = {"gcbha.swarm.m", "gcbha.swarm.other", "gcbha.agents.member", "gcbha.agents"}
    assert imports_of("gcbha.swarm.m", path, modules) == {"gcbha.swarm.other",
                                                           "gcbha.agents.member"}


@pytest.fixture(scope="module")
def edges() -> dict[str, set[str]]:
    return graph()


def test_the_graph_covers_every_package(edges):
    assert {layer(m) for m in edges} == set(ALLOWED)
    assert "gcbha.swarm.actor" in edges["gcbha.swarm.memory_fleet"]


def test_no_import_cycle(edges):
    assert cycles(edges) == []


def test_no_edge_against_the_one_way_rule(edges):
    assert against_rule(edges) == []


def test_the_known_exceptions_still_exist(edges):
    """An exception that no longer occurs is taken off the list."""
    gone = [(m, pkg) for m, pkg in KNOWN_EXCEPTIONS
            if pkg not in {layer(d) for d in edges.get(m, set())}]
    assert gone == []
