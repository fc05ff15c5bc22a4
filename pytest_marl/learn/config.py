"""``build_config``: a learner's hyperparameters as its config dataclass, with one sentence for a name or a
value the dataclass does not take; ``LearnerOptions``: the options a learner's config may inherit.

It must not know any algorithm: it reads the dataclass it is given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any


def build_config(config_class: type, hyperparameters: Mapping[str, Any], algorithm: str) -> Any:
    """``config_class(**hyperparameters)``, naming any key that is not one of its fields."""
    known = {f.name for f in dataclasses.fields(config_class)}
    unknown = sorted(set(hyperparameters) - known)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {', '.join(unknown)} for {algorithm}: valid ones are {', '.join(sorted(known))}"
        )
    return config_class(**hyperparameters)


@dataclasses.dataclass
class LearnerOptions:
    """Options a learner's config may take by inheriting them (``class PPOConfig(LearnerOptions)``): additions that
    are not the paper's algorithms, off by default and never drawn by HPO, each a shared piece of
    ``pytest_marl.learn`` that the learner passes its setting to (docs/algorithms.md measures each)."""

    coverage_memory: int = 0
    """Learner-side memory: the cells of a grid of this side that each UAV has occupied since the reset, appended to
    the observation (0: off; 20 = sar-v0's side; ``CoverageMemory``)."""
    novelty_bonus: float = 0.0
    """Never Give Up's episodic novelty added to each agent's training reward for every step to a cell it has not
    occupied since the reset (``with_novelty_bonus``; 0: off); the scenario's reward and every evaluation stay the
    paper's."""
    relative_positions: bool = False
    """Learner-side transform: append every other agent's position relative to this agent's (offsets and their
    signs; ``ObservationFeatures``), so that moving towards a teammate is linear in the input."""
    anneal_lr: bool = False
    """Anneal the step size linearly from ``learning_rate`` to 0 over the run's budget, as CleanRL's PPO does
    (``anneal_learning_rate``)."""
