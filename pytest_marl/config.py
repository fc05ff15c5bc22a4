"""The ``[tool.pytest_marl]`` table of the project's ``pyproject.toml``, read once per session."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

KNOWN_KEYS = {"thresholds", "gate", "robustness", "budgets"}


def project_budget_table(config: pytest.Config) -> dict[str, Any]:
    """The built-in budgets and the project's ``[tool.pytest_marl.budgets]``; a bad table is a usage error."""
    from .budgets import project_budgets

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
            settings = data.get("tool", {}).get("pytest_marl", {})
            unknown = sorted(set(settings) - KNOWN_KEYS)
            if unknown:
                raise pytest.UsageError(
                    f"unknown key(s) {', '.join(unknown)} in [tool.pytest_marl] of {path}: "
                    f"valid keys are {', '.join(sorted(KNOWN_KEYS))}"
                )
            return settings
    return {}
