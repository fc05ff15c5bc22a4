"""The modules that moved when the package was laid out in layers (0.1.0), still importable by their old paths.

``import pytest_marl.budgets`` (or a ``"pytest_marl.hpo_methods:RANDOM"`` string in a spec) gives the module at its
new path, ``pytest_marl.core.budgets``, the same object, with a ``DeprecationWarning`` that names the new path.
Installed by ``pytest_marl/__init__.py`` as a finder at the end of ``sys.meta_path``: it answers only for the old
names below, after every real module has had its chance, and imports nothing until one is asked for.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import ModuleType

MOVED = {
    "pytest_marl.baselines": "pytest_marl.evidence.baselines",
    "pytest_marl.budgets": "pytest_marl.core.budgets",
    "pytest_marl.case": "pytest_marl.core.case",
    "pytest_marl.config": "pytest_marl.plugin.config",
    "pytest_marl.docs": "pytest_marl.cli.docs",
    "pytest_marl.files": "pytest_marl.core.files",
    "pytest_marl.gate": "pytest_marl.evidence.gate",
    "pytest_marl.groups": "pytest_marl.core.groups",
    "pytest_marl.hookspecs": "pytest_marl.plugin.hookspecs",
    "pytest_marl.hpo_methods": "pytest_marl.run.hpo.methods",
    "pytest_marl.items": "pytest_marl.plugin.items",
    "pytest_marl.metrics": "pytest_marl.core.metrics",
    "pytest_marl.options": "pytest_marl.core.options",
    "pytest_marl.paper_report": "pytest_marl.evidence.paper_report",
    "pytest_marl.progress": "pytest_marl.plugin.progress",
    "pytest_marl.ranking": "pytest_marl.evidence.ranking",
    "pytest_marl.registration": "pytest_marl.plugin.registration",
    "pytest_marl.registry": "pytest_marl.core.registry",
    "pytest_marl.report": "pytest_marl.evidence.report",
    "pytest_marl.robustness": "pytest_marl.run.robustness",
    "pytest_marl.runner": "pytest_marl.run.runner",
    "pytest_marl.session": "pytest_marl.plugin.session",
    "pytest_marl.shared": "pytest_marl.run.hpo.slots",
    "pytest_marl.shell": "pytest_marl.core.shell",
    "pytest_marl.stats": "pytest_marl.core.stats",
    "pytest_marl.tables": "pytest_marl.core.tables",
    "pytest_marl.thresholds": "pytest_marl.core.thresholds",
    "pytest_marl.topics": "pytest_marl.core.topics",
    "pytest_marl.training": "pytest_marl.run.training",
}
"""Old path -> new path. ``pytest_marl.hpo`` did not move: it is now Table 2's regions alone (``pytest_marl.hpo``
forwards the study's old names), and ``pytest_marl.plugin`` (the entry point) is the plugin layer's package."""


class _Alias(importlib.abc.Loader):
    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        warnings.warn(
            f"{spec.name} moved to {self.target}; import it from there (the old path goes in 0.3)",
            DeprecationWarning,
            stacklevel=2,
        )
        module = importlib.import_module(self.target)
        self.spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        module.__spec__ = self.spec  # the import machinery set the alias's spec on the real module: give it back


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Finds an old module path of ``MOVED`` and loads it as the module at its new path."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> importlib.machinery.ModuleSpec:
        if fullname not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, _Alias(MOVED[fullname]))


def install() -> None:
    if not any(isinstance(finder, MovedModuleFinder) for finder in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
