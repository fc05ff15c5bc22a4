"""Every built-in learner with its learning rate multiplied by ``MARL_SABOTAGE_LR`` (default 0.3): a partial
breakage, the learner still learns, slower. ``slowed_learners:ppo`` is ppo slowed; ``conftest.py`` beside this
module registers each over the built-in of its name."""

from __future__ import annotations

import functools
import os
from typing import Any

FACTOR = float(os.environ.get("MARL_SABOTAGE_LR", "0.3"))


@functools.cache
def slowed(name: str) -> type:
    from pytest_marl.core.registry import default_registry

    learner = default_registry().algorithms[name].load()

    class Slowed(learner):  # suggest, train and policy are the learner's own
        def __init__(self, scenario: Any, hyperparameters: dict, seed: int) -> None:
            rate = learner(scenario, hyperparameters, seed).config.learning_rate  # the rate it would have trained at
            super().__init__(scenario, {**hyperparameters, "learning_rate": rate * FACTOR}, seed)

    Slowed.__name__ = Slowed.__qualname__ = f"Slowed{learner.__name__}"
    return Slowed


def __getattr__(name: str) -> type:  # slowed_learners:<name>, as a factory reference resolves it
    if name.startswith("__"):
        raise AttributeError(name)
    return slowed(name)
