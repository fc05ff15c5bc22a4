"""The ``[tool.pytest_marl]`` table of the project's ``pyproject.toml``, read once per session.

Its shape is checked here, before any case runs: an unknown key, or a key that must be a table and is not
(``thresholds = 5``), is a usage error of one sentence naming the table and the file.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

KNOWN_KEYS = {"thresholds", "gate", "robustness", "budgets", "scenarios", "algorithms"}

SELECTION_KEYS = ("scenarios", "algorithms")
"""Keys that hold lists: a project's default selection (``--marl-scenarios`` / ``--marl-algorithms`` override it)."""

TABLE_EXAMPLES = {
    "thresholds": '"sar-v0-sweep" = { success_rate = ">= 0.5" }',
    "gate": "alpha = 0.01",
    "robustness": '"sar-v0-*" = { vary = ["grid_size"] }',
    "budgets": "quick = { trials = 2 }",
}
"""Every key of ``[tool.pytest_marl]`` is a table; a line of each, for the error that says so."""


def project_budget_table(config: pytest.Config) -> dict[str, Any]:
    """The built-in budgets and the project's ``[tool.pytest_marl.budgets]``; a bad table is a usage error."""
    from ..core.budgets import project_budgets

    try:
        return project_budgets(project_settings(config).get("budgets", {}))
    except ValueError as exc:
        raise pytest.UsageError(str(exc)) from None


def project_settings(config: pytest.Config) -> dict[str, Any]:
    """``[tool.pytest_marl]`` from the pyproject.toml pytest used as its config file, or the one at rootdir."""
    candidates = [config.inipath] if config.inipath and config.inipath.name == "pyproject.toml" else []
    candidates.append(config.rootpath / "pyproject.toml")
    for path in candidates:
        if path is not None and Path(path).is_file():
            try:
                data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
            except tomllib.TOMLDecodeError as exc:
                raise pytest.UsageError(f"{path} is not valid TOML: {exc}") from None
            tool = data.get("tool", {})
            settings = tool.get("pytest_marl", {}) if isinstance(tool, dict) else {}
            _check_shape(settings, path)
            return settings
    return {}


def _check_shape(settings: Any, path: Path) -> None:
    """``[tool.pytest_marl]`` and each of its keys are tables, with known keys only; else one sentence."""
    if not isinstance(settings, dict):
        raise pytest.UsageError(f"tool.pytest_marl in {path} must be a table, [tool.pytest_marl], not {settings!r}")
    unknown = sorted(set(settings) - KNOWN_KEYS)
    if unknown:
        raise pytest.UsageError(
            f"unknown key(s) {', '.join(unknown)} in [tool.pytest_marl] of {path}: "
            f"valid keys are {', '.join(sorted(KNOWN_KEYS))}"
        )
    for key, example in TABLE_EXAMPLES.items():
        if key in settings and not isinstance(settings[key], dict):
            raise pytest.UsageError(
                f"[tool.pytest_marl] {key} in {path} must be a table, for example [tool.pytest_marl.{key}] with "
                f"{example} under it (got {key} = {settings[key]!r})"
            )
    for key in SELECTION_KEYS:
        value = settings.get(key)
        if value is not None and (not isinstance(value, list) or not all(isinstance(v, str) for v in value)):
            example = '["my-grid-v0"]' if key == "scenarios" else '["ppo", "my_algo"]'
            raise pytest.UsageError(
                f"[tool.pytest_marl] {key} in {path} must be a list of names, for example {key} = {example} "
                f"(got {key} = {value!r})"
            )
    gate = settings.get("gate", {})
    if "min_effect" in gate and not isinstance(gate["min_effect"], dict):
        raise pytest.UsageError(
            f"[tool.pytest_marl.gate] min_effect in {path} must be a table of metric = number, for example "
            f"min_effect = {{ mean_episode_reward = 1.0 }} (got min_effect = {gate['min_effect']!r})"
        )
