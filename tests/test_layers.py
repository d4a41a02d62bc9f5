"""The package's layers (ARCHITECTURE.md): core < layup < planning < sim < output < app.

Every import in afpsim/, module level or inside a function, is read with ``ast``;
a module may import only its own layer or lower ones, and the import graph has
no cycle. ``afpsim/__init__.py`` is the public facade above every layer, and
``__main__`` runs the command line; neither is imported by a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "afpsim"
LAYERS = ("core", "layup", "planning", "sim", "output", "app")
FACADES = ("afpsim", "afpsim.__main__")


def module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def layer_of(module: str) -> str:
    """``afpsim.planning.manifold`` and the package ``afpsim.planning`` -> ``planning``; flat modules are ``core``."""
    parts = module.split(".")
    return parts[1] if len(parts) >= 2 and parts[1] in LAYERS else "core"


def imports_of(path: Path, module: str, modules: set[str]) -> set[str]:
    """The modules of ``modules`` that ``path`` imports, at module level or inside functions.

    ``from a import b`` counts as importing ``a.b`` where that is a module, else ``a``.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in modules else target)
    return found & modules


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports."""
    paths = {module_name(root, p): p for p in root.rglob("*.py")}
    modules = set(paths)
    return {name: imports_of(path, name, modules) - {name} for name, path in paths.items()}


def violations(graph: dict[str, set[str]]) -> list[str]:
    """Imports that go up a layer or reach the facade, and import cycles."""
    bad = []
    for module, targets in sorted(graph.items()):
        if module in FACADES or module.split(".")[-1] in FACADES:
            continue
        for target in sorted(targets):
            if target in FACADES or target.count(".") == 0:
                bad.append(f"{module} imports the facade {target}")
            elif LAYERS.index(layer_of(target)) > LAYERS.index(layer_of(module)):
                bad.append(f"{module} ({layer_of(module)}) imports {target} ({layer_of(target)})")
    bad.extend(f"cycle: {' -> '.join(c)}" for c in cycles(graph))
    return bad


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (iterative DFS)."""
    state: dict[str, int] = {}
    found: list[list[str]] = []
    for start in sorted(graph):
        if state.get(start):
            continue
        stack: list[tuple[str, list[str]]] = [(start, sorted(graph[start]))]
        path = [start]
        state[start] = 1
        while stack:
            node, todo = stack[-1]
            if not todo:
                stack.pop()
                path.pop()
                state[node] = 2
                continue
            nxt = todo.pop()
            if state.get(nxt) == 1:
                found.append([*path[path.index(nxt) :], nxt])
            elif not state.get(nxt):
                state[nxt] = 1
                path.append(nxt)
                stack.append((nxt, sorted(graph.get(nxt, ()))))
    return found


def test_the_package_keeps_its_layers_and_has_no_cycle() -> None:
    graph = import_graph(PACKAGE)
    assert "afpsim.planning.manifold" in graph and "afpsim.app.cli" in graph
    assert violations(graph) == []


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / "pkg" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root / "pkg"


@pytest.mark.parametrize(
    ("files", "expected"),
    [
        # a core module importing planning inside a function
        (
            {
                "__init__.py": "",
                "config.py": "def f():\n    from pkg.planning import planner\n",
                "planning/__init__.py": "",
                "planning/planner.py": "import pkg.config\n",
            },
            ["pkg.config (core) imports pkg.planning.planner (planning)", "cycle"],
        ),
        # sim importing output through a relative import
        (
            {
                "__init__.py": "",
                "sim/__init__.py": "",
                "sim/run.py": "from ..output import fig\n",
                "output/__init__.py": "",
                "output/fig.py": "",
            },
            ["pkg.sim.run (sim) imports pkg.output.fig (output)"],
        ),
        # two planning modules importing each other
        (
            {
                "__init__.py": "",
                "planning/__init__.py": "",
                "planning/a.py": "from pkg.planning import b\n",
                "planning/b.py": "from pkg.planning.a import x\n",
            },
            ["cycle"],
        ),
        # a module importing the public facade
        ({"__init__.py": "", "paths.py": "from pkg import thing\n"}, ["pkg.paths imports the facade pkg"]),
        # allowed: app importing core and output
        (
            {
                "__init__.py": "",
                "mandrel.py": "",
                "output/__init__.py": "",
                "output/fig.py": "import pkg.mandrel\n",
                "app/__init__.py": "",
                "app/cli.py": "from pkg.output.fig import f\nfrom pkg import mandrel\n",
            },
            [],
        ),
    ],
)
def test_the_walker_catches_a_violation(tmp_path: Path, files: dict[str, str], expected: list[str]) -> None:
    found = violations(import_graph(_tree(tmp_path, files)))
    assert len(found) == len(expected)
    for message, want in zip(sorted(found), sorted(expected), strict=True):
        assert message.startswith(want)
