"""The pytest layer: the plugin's hooks (``hooks``, the ``pytest11: marl`` entry point ``pytest_marl.plugin`` names
this package, which re-exports them), the hook specs a conftest implements (``hookspecs``), registration of
algorithms, scenarios and HPO methods (``registration``, ``config``), and the suite session: its options checked
(``validation``), its cases chosen (``selection``), run as pytest items (``items``), shown (``progress``) and summed
up (``summary``).

Importing this package imports the hooks module alone (pytest and the standard library): a plain ``pytest`` run in
a project with pytest-marl installed pays nothing more."""

from __future__ import annotations

from .hooks import (
    SESSION_PLUGIN_NAME,
    pytest_addhooks,
    pytest_addoption,
    pytest_cmdline_main,
    pytest_configure,
    pytest_marl_register_algorithms,
    pytest_marl_register_hpo_methods,
    pytest_marl_register_scenarios,
    pytest_unconfigure,
)

__all__ = [
    "SESSION_PLUGIN_NAME",
    "pytest_addhooks",
    "pytest_addoption",
    "pytest_cmdline_main",
    "pytest_configure",
    "pytest_marl_register_algorithms",
    "pytest_marl_register_hpo_methods",
    "pytest_marl_register_scenarios",
    "pytest_unconfigure",
]
