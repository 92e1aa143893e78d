"""The package's layers, read from its own imports (docs/architecture.md draws them).

Every module sits on one floor; a module imports only modules on its floor or below, and no
chain of imports (those inside functions included) comes back to where it started.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Floors, lowest first. A module belongs to the floor of the longest prefix that names it.
FLOORS = [
    ["ik_toolkit.errors", "ik_toolkit._index", "ik_toolkit.files", "ik_toolkit._core"],
    ["ik_toolkit.robot_spec"],
    ["ik_toolkit.robots"],
    ["ik_toolkit.catalog", "ik_toolkit.dh", "ik_toolkit.obstacles"],
    ["ik_toolkit.robot"],
    ["ik_toolkit.support_polygon", "ik_toolkit.analysis", "ik_toolkit.profiles"],
    ["ik_toolkit.tasks"],
    ["ik_toolkit.constraints"],
    ["ik_toolkit.solvers"],
    ["ik_toolkit.collision"],
    ["ik_toolkit.global_ik", "ik_toolkit.interpolation"],
    ["ik_toolkit.trajectory"],
    ["ik_toolkit.planning"],
    ["ik_toolkit.viz"],
    ["ik_toolkit.demos", "ik_toolkit.experiments"],
    ["ik_toolkit.cli"],
    ["ik_toolkit"],
]


# Compiled extension modules (C++ in src/, built at install): leaves that import nothing of the package
EXTENSIONS = ["ik_toolkit._core"]


def _modules() -> dict[str, Path]:
    """Module name -> file, for the package and the catalog (installed as ik_toolkit.robots)."""
    found = {}
    for base, prefix in ((ROOT / "ik_toolkit", "ik_toolkit"), (ROOT / "robots", "ik_toolkit.robots")):
        for path in base.rglob("*.py"):
            parts = list(path.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            found[".".join([prefix, *parts])] = path
    for name in EXTENSIONS:
        found[name] = None
    return found


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The package modules that module `name` imports, anywhere in its file."""
    package = name if _is_package(path) else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                origin = ".".join(base + ([node.module] if node.module else []))
            else:
                origin = node.module or ""
            # `from X import y`: the module X.y when y is one, else X
            targets = [f"{origin}.{a.name}" if f"{origin}.{a.name}" in modules else origin for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in modules:  # (an attribute path: its module)
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def _floor(name: str) -> int:
    best, floor = -1, None
    for i, prefixes in enumerate(FLOORS):
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and len(prefix) > best:
                best, floor = len(prefix), i
    return floor


MODULES = _modules()
GRAPH = {name: set() if path is None else _imports(name, path, MODULES) for name, path in MODULES.items()}


def test_every_module_has_a_floor():
    assert [m for m in MODULES if _floor(m) is None] == []


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_import_runs_up_a_floor(name):
    up = sorted(t for t in GRAPH[name] if _floor(t) > _floor(name))
    assert up == [], f"{name} (floor {_floor(name)}) imports higher floors: {up}"


def test_no_import_loop():
    """Tarjan's strongly connected components: every one is a single module."""
    index, low, stack, on_stack, loops = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                loops.append(sorted(component))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert loops == []


def test_the_reader_finds_a_loop_and_an_upward_import(tmp_path):
    """The checks above can fail: two modules importing each other, one of them from below."""
    pkg = tmp_path / "ik_toolkit"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "robot.py").write_text("def f():\n    from .collision import thing\n")
    (pkg / "collision.py").write_text("from .robot import f\nthing = 1\n")
    modules = {"ik_toolkit": pkg / "__init__.py", "ik_toolkit.robot": pkg / "robot.py",
               "ik_toolkit.collision": pkg / "collision.py"}
    graph = {n: _imports(n, p, modules) for n, p in modules.items()}
    assert graph["ik_toolkit.robot"] == {"ik_toolkit.collision"}
    assert graph["ik_toolkit.collision"] == {"ik_toolkit.robot"}
    assert _floor("ik_toolkit.collision") > _floor("ik_toolkit.robot")
