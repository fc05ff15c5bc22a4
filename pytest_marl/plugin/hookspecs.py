"""Hooks that pytest-marl adds to pytest (registered with ``pytest_addhooks``), all named ``pytest_marl_<verb>_<noun>``.

Implement them in a ``conftest.py`` or a plugin to add algorithms, scenarios and HPO methods without packaging. The
entry-point groups ``pytest_marl.algorithms``, ``pytest_marl.scenarios`` and ``pytest_marl.hpo_methods`` are read by
the framework's own ``trylast`` implementations of these same hooks, so built-ins and third parties register the
same way. Implementations are called in pluggy's order, lowest priority first as far as registration goes: a spec
returned by a conftest replaces an entry point's spec of the same name (the suite warns, naming both).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from ..spec import AlgorithmSpec, HpoMethodSpec, ScenarioSpec


@pytest.hookspec
def pytest_marl_register_algorithms(config: pytest.Config) -> Sequence[AlgorithmSpec]:
    """Return the algorithms this plugin or conftest provides (an ``AlgorithmSpec`` or a list of them)."""
    raise NotImplementedError


@pytest.hookspec
def pytest_marl_register_scenarios(config: pytest.Config) -> Sequence[ScenarioSpec]:
    """Return the scenarios this plugin or conftest provides (a ``ScenarioSpec`` or a list of them)."""
    raise NotImplementedError


@pytest.hookspec
def pytest_marl_register_hpo_methods(config: pytest.Config) -> Sequence[HpoMethodSpec]:
    """Return the HPO methods this plugin or conftest provides (an ``HpoMethodSpec`` or a list of them)."""
    raise NotImplementedError
