"""pytest-marl: test and evaluation of multi-agent reinforcement learning algorithms, as a pytest plugin.

The public API is imported lazily: ``import pytest_marl`` (which pytest does at start-up, through the ``pytest11``
entry point) costs nothing, and torch is only imported when an environment or an evaluation is asked for.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_LAZY = {
    "AlgorithmSpec": "pytest_marl.spec",
    "ScenarioSpec": "pytest_marl.spec",
    "HpoMethodSpec": "pytest_marl.spec",
    "Algorithm": "pytest_marl.api",
    "Learner": "pytest_marl.api",
    "Policy": "pytest_marl.api",
    "Scenario": "pytest_marl.api",
    "TrainingRun": "pytest_marl.api",
    "EvaluationResult": "pytest_marl.evaluation",
    "evaluate": "pytest_marl.evaluation",
}

__all__ = ["__version__", "get_scenario", "make_env", "make_batched_env", *_LAZY]

from . import moved as _moved  # noqa: E402  (the modules' old paths, with a DeprecationWarning: pytest_marl/moved.py)

_moved.install()

if TYPE_CHECKING:
    from .api import Algorithm, Learner, Policy, Scenario, TrainingRun  # noqa: F401
    from .evaluation import EvaluationResult, evaluate  # noqa: F401
    from .spec import AlgorithmSpec, HpoMethodSpec, ScenarioSpec  # noqa: F401


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pytest_marl' has no attribute {name!r}")


def get_scenario(scenario_id: str, **params: Any) -> Scenario:
    """The registered scenario ``scenario_id``, with parameter overrides: its entry point, or inside a pytest run
    the session's registration (a conftest's included); a ValueError names the registered ids, or both sources of
    an id that two distributions register."""
    from .api import Scenario
    from .plugin.registration import current_registry

    return Scenario(current_registry().lookup("scenario", scenario_id), params)


def make_env(scenario_id: str, **params: Any) -> Any:
    """A PettingZoo ``ParallelEnv`` of a registered scenario, for example ``make_env("sar-v0", grid_width=30)``."""
    return get_scenario(scenario_id, **params).make_parallel_env()


def make_batched_env(scenario_id: str, num_envs: int, device: str = "cpu", **params: Any) -> Any:
    """The batched torchrl ``EnvBase`` of a registered scenario, stepping ``num_envs`` environments at once."""
    return get_scenario(scenario_id, **params).make_batched_env(num_envs=num_envs, device=device)
