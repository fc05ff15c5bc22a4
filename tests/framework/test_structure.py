"""The framework's structure: no import cycle among ``pytest_marl`` modules, function-level imports included, and the
framework never imports the built-in plugins (scenarios and algorithms reach it through their specs)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "pytest_marl"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def runtime_imports(path: Path, modules: set[str]) -> set[str]:
    """Every module of ``modules`` that ``path`` imports anywhere (inside functions too), except under TYPE_CHECKING."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{alias.name}" for alias in node.names)  # "from . import hpo": a submodule
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return {target for target in found if target in modules and target != name}


def import_graph() -> dict[str, set[str]]:
    files = sorted(PACKAGE.rglob("*.py"))
    modules = {module_name(path) for path in files}
    return {module_name(path): runtime_imports(path, modules) for path in files}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def strongconnect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                strongconnect(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            strongconnect(node)
    return found


def test_the_graph_sees_function_level_imports() -> None:
    graph = import_graph()
    assert "pytest_marl.session" in graph["pytest_marl.plugin"]  # imported inside pytest_configure
    assert "pytest_marl.runner" in graph["pytest_marl.items"]  # imported inside MarlCase.runtest
    assert "pytest_marl.spec" not in graph["pytest_marl.hookspecs"]  # a TYPE_CHECKING import is not a runtime one


def test_cycles_are_found() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_among_framework_modules() -> None:
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(component) for component in found)


@pytest.mark.parametrize("plugin_package", ["pytest_marl_scenarios", "pytest_marl_algorithms"])
def test_the_framework_does_not_import_its_plugins(plugin_package: str) -> None:
    importers = []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            names += [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level else []
            if any(name.split(".")[0] == plugin_package for name in names):
                importers.append(module_name(path))
    assert not importers, f"{', '.join(sorted(set(importers)))} import {plugin_package}: reach it through its spec"


HIGHER_FLOORS = ("pytest_marl.session", "pytest_marl.runner", "pytest_marl.items", "pytest_marl.plugin")
"""What the learner pieces must never reach: they are read by algorithms, which run inside a case, not around it."""


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for target in graph[todo.pop()] - seen:
            seen.add(target)
            todo.append(target)
    return seen


def test_reachable_follows_imports_of_imports() -> None:
    assert reachable({"a": {"b"}, "b": {"c"}, "c": set(), "d": {"a"}}, "a") == {"b", "c"}


def test_the_learner_pieces_never_reach_the_session_runner_items_or_plugin() -> None:
    graph = import_graph()
    pieces = sorted(name for name in graph if name == "pytest_marl.learn" or name.startswith("pytest_marl.learn."))
    assert "pytest_marl.learn.collection" in pieces and "pytest_marl.learn.networks" in pieces  # a package
    found = {piece: sorted(reachable(graph, piece) & set(HIGHER_FLOORS)) for piece in pieces}
    assert not any(found.values()), "; ".join(f"{p} reaches {', '.join(t)}" for p, t in found.items() if t)


def test_every_package_folder_ships_in_the_wheel() -> None:
    """pyproject lists its packages by hand (scenarios/ and algorithms/ install under prefixed names): a folder with
    an ``__init__.py`` that the list leaves out is missing from the wheel, though an editable install still finds it
    (``pytest_marl.learn`` was, until scripts/check_wheel.sh failed on it)."""
    import tomllib

    root = PACKAGE.parent
    setuptools = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed, folders = set(setuptools["packages"]), setuptools["package-dir"]
    found = set()
    for name, folder in folders.items():
        for init in sorted((root / folder).rglob("__init__.py")):
            parts = init.parent.relative_to(root / folder).parts
            found.add(".".join((name, *parts)))
    assert found - listed == set(), f"add to [tool.setuptools] packages in pyproject.toml: {sorted(found - listed)}"


def test_no_algorithm_file_is_over_300_lines() -> None:
    """Each built-in algorithm reads top to bottom as its algorithm (CleanRL's habit): what is not the named
    algorithm is a shared piece of ``pytest_marl.learn`` or a registered variant in a file of its own."""
    folder = PACKAGE.parent / "algorithms"
    lengths = {path.name: len(path.read_text().splitlines()) for path in sorted(folder.glob("*.py"))}
    assert "dqn.py" in lengths and "rainbow.py" in lengths
    over = {name: lines for name, lines in lengths.items() if lines > 300}
    assert not over, f"over 300 lines (split by job: pytest_marl/learn/, or a variant): {over}"
