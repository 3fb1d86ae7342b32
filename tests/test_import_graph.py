"""The packages' import graph, read from the source with ast: arrows point down, no circles.

``controllers`` (the paper's stack) imports neither ``solo_gym`` nor ``agents``; ``solo_gym``
(simulation, campaigns, the policy file's inference side) never imports ``agents`` (learning),
not even inside a function; and no module imports, at module level, a module that imports it back.
"""

from __future__ import annotations

import ast
from pathlib import Path

from processes import ROOT  # tests/processes.py

PACKAGES = ("controllers", "solo_gym", "agents")
# Which packages each package must never import (at any level).
FORBIDDEN = {"controllers": ("solo_gym", "agents"), "solo_gym": ("agents",)}


def _modules() -> dict[str, Path]:
    modules = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


MODULES = _modules()


def _project_module(name: str) -> str | None:
    """Return the project module ``name`` refers to (itself or the package it lies in), None outside."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _targets(node: ast.Import | ast.ImportFrom, module: str) -> list[str]:
    """Return the modules an import statement of ``module`` loads (``from pkg import sub``: the submodule)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = node.module or ""
    if node.level:
        package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
        parents = package.split(".")[: len(package.split(".")) - node.level + 1]
        base = ".".join([*parents, base] if base else parents)
    return [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]


def _is_type_checking(node: ast.stmt) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def _imports(module: str) -> tuple[set[str], set[str]]:
    """Return (module-level imports, imports inside functions) of ``module``, as project modules."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    top: set[str] = set()
    inner: set[str] = set()

    def visit(statements: list[ast.stmt], into: set[str]) -> None:
        for node in statements:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(node.body, inner)
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                into.update(_targets(node, module))
            elif _is_type_checking(node):
                continue  # read by type checkers only
            else:
                for child in ast.iter_child_nodes(node):
                    if isinstance(child, ast.stmt):
                        visit([child], into)
                    elif isinstance(child, ast.excepthandler):
                        visit(child.body, into)

    visit(tree.body, top)

    def project(names: set[str]) -> set[str]:
        return {found for name in names if (found := _project_module(name)) not in (None, module)}

    return project(top), project(inner)


IMPORTS = {module: _imports(module) for module in MODULES}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Return the strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def test_the_graph_is_read_from_every_package():
    assert {"controllers.stack", "solo_gym.cli", "solo_gym.policy", "agents.cli", "agents.policy"} <= set(MODULES)
    # The reader sees both kinds of import: module level (agents' command line takes solo_gym's
    # argument types, the campaign's runner the rollout) and inside a function (compare's recorder).
    assert "solo_gym.cli_args" in IMPORTS["agents.cli"][0]
    assert "solo_gym.rollout" in IMPORTS["solo_gym.campaign.run"][0]
    assert "solo_gym.recorder" in IMPORTS["solo_gym.compare.record"][1]


def test_no_arrow_points_up():
    wrong = [
        f"{module} imports {target}"
        for module, (top, inner) in IMPORTS.items()
        for target in sorted(top | inner)
        if target.split(".")[0] in FORBIDDEN.get(module.split(".")[0], ())
    ]
    assert not wrong, "\n".join(wrong)


def test_no_module_level_import_cycle():
    cycles = _cycles({module: top for module, (top, _) in IMPORTS.items()})
    assert not cycles, "\n".join(" <-> ".join(cycle) for cycle in cycles)


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
