"""The framework's structure: its layers (each a folder, or the public modules beside them) import only downward,
no import cycle among ``pytest_marl`` modules, function-level imports included, and the framework never imports the
built-in plugins (scenarios and algorithms reach it through their specs)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pytest_marl"


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def runtime_imports(path: Path, modules: set[str], package_folder: Path = PACKAGE) -> set[str]:
    """Every module of ``modules`` that ``path`` imports anywhere (inside functions too), except under TYPE_CHECKING."""
    name = module_name(path, package_folder)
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
            submodules = {f"{target}.{alias.name}" for alias in node.names} & modules  # "from . import slots"
            found.update(submodules)
            if len(submodules) < len(node.names) and [a.name for a in node.names] != ["__version__"]:
                found.add(target)  # a name defined in the module (or package) itself; __version__ is a constant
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
    assert "pytest_marl.plugin.session" in graph["pytest_marl.plugin.hooks"]  # imported inside pytest_configure
    assert "pytest_marl.run.runner" in graph["pytest_marl.plugin.items"]  # imported inside MarlCase.runtest
    assert (
        "pytest_marl.spec" not in graph["pytest_marl.plugin.hookspecs"]
    )  # a TYPE_CHECKING import is not a runtime one


LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("core", ("pytest_marl.core", "pytest_marl.spec")),
    (
        "face",
        (
            "pytest_marl.api",
            "pytest_marl.vector_env",
            "pytest_marl.evaluation",
            "pytest_marl.strategies",
            "pytest_marl.logs",
        ),
    ),
    ("learn", ("pytest_marl.learn",)),
    ("evidence", ("pytest_marl.evidence",)),
    ("run", ("pytest_marl.run",)),
    ("plugin", ("pytest_marl.plugin",)),
    ("testing", ("pytest_marl.testing",)),
    ("faces", ("pytest_marl.hpo", "pytest_marl.moved")),
    ("cli", ("pytest_marl.cli", "pytest_marl.__main__")),
)
"""The layers, bottom first: a module may import its own layer and those below, never one above.

``core`` is plain data and helpers (``spec`` sits there, at the top level because third parties import it);
``face`` is the rest of the public contract an algorithm or scenario is written against; ``learn`` the learners'
shared pieces; ``evidence`` baselines, the gate and the reports; ``run`` a case's run and its HPO; ``plugin`` pytest;
``testing`` the conformance checks (they resolve ids through the plugin's registration); ``faces`` re-exports for
users (``pytest_marl.hpo``'s Table 2 regions, the moved modules' old paths), which only ``cli`` (the docs it writes)
reads; ``cli`` the command line. The package itself (``pytest_marl``: the lazy public names) stands above them all
and only ``cli`` imports it (``from pytest_marl import __version__``, a constant, aside).
"""

TOP = "pytest_marl"


def layer_of(module: str) -> int | None:
    if module == TOP:
        return len(LAYERS) - 1  # with cli: the package root re-exports, and cli documents it
    for rank, (_, prefixes) in enumerate(LAYERS):
        if any(module == prefix or module.startswith(prefix + ".") for prefix in prefixes):
            return rank
    return None


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Each import from a lower layer to a higher one, as "importer (layer) -> imported (layer)"."""
    found = []
    for module, targets in sorted(graph.items()):
        rank = layer_of(module)
        if rank is None:
            continue
        for target in sorted(targets):
            target_rank = layer_of(target)
            if target_rank is not None and target_rank > rank:
                where = LAYERS[target_rank][0]
                found.append(f"{module} ({LAYERS[rank][0]}) -> {target} ({where})")
    return found


def test_every_framework_module_is_in_a_layer_or_a_face() -> None:
    loose = [m for m in import_graph() if layer_of(m) is None]
    assert not loose, f"modules in no layer (add them to a layer's folder, or to LAYERS): {loose}"


def test_an_upward_import_is_found() -> None:
    graph = import_graph()
    graph["pytest_marl.core.budgets"] = graph["pytest_marl.core.budgets"] | {"pytest_marl.run.runner"}
    graph["pytest_marl.learn.returns"] = graph["pytest_marl.learn.returns"] | {"pytest_marl.hpo"}
    assert upward_imports(graph) == [
        "pytest_marl.core.budgets (core) -> pytest_marl.run.runner (run)",
        "pytest_marl.learn.returns (learn) -> pytest_marl.hpo (faces)",
    ]


def test_no_layer_imports_a_higher_one(tmp_path: Path) -> None:
    found = upward_imports(import_graph())
    assert not found, "imports that climb a layer (move the code down, or pass it in): " + "; ".join(found)


def test_a_planted_upward_import_fails_the_structure_test(tmp_path: Path) -> None:
    """The check reads the files themselves: a copy of the package with one function-level upward import planted in
    a core module fails it, naming the import."""
    import shutil

    copy = tmp_path / "pytest_marl"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    stats = copy / "core" / "stats.py"
    stats.write_text(stats.read_text() + "\n\ndef planted():\n    from ..evidence import gate\n\n    return gate\n")
    files = sorted(copy.rglob("*.py"))
    names = {module_name(path, copy): path for path in files}
    graph = {name: runtime_imports(path, set(names), copy) for name, path in names.items()}
    assert upward_imports(graph) == ["pytest_marl.core.stats (core) -> pytest_marl.evidence.gate (evidence)"]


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


HIGHER_FLOORS = (
    "pytest_marl.plugin.session",
    "pytest_marl.run.runner",
    "pytest_marl.plugin.items",
    "pytest_marl.plugin",
)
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


def test_the_tests_mirror_the_package() -> None:
    """A test lives where its subject does: ``tests/<folder>/`` for a layer or subpackage of ``pytest_marl``
    (``tests/run/`` holds ``run/hpo/``'s tests too), or for one of the project's top-level folders
    (``algorithms``, ``scenarios``, ``benchmarks``); the public face's modules (``evaluation``, ``logs`` ...) and
    the package as a whole (this file, ``test_moved``, ``test_docs``) are tested at ``tests/``'s top."""
    root = PACKAGE.parent
    subjects = {path.name for path in PACKAGE.iterdir() if (path / "__init__.py").is_file()}
    subjects |= {"algorithms", "scenarios", "benchmarks"}
    folders = {path.name for path in (root / "tests").iterdir() if path.is_dir() and any(path.glob("test_*.py"))}
    assert folders, "no test folders found"
    assert folders <= subjects, f"test folders with no package folder to mirror: {sorted(folders - subjects)}"
    top = {path.stem.removeprefix("test_") for path in (root / "tests").glob("test_*.py")}
    faces = {path.stem for path in PACKAGE.glob("*.py")} | {"structure", "docs"}
    assert top <= faces, f"tests at tests/'s top whose subject is no top-level module: {sorted(top - faces)}"
