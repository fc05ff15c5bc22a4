"""``random``: every agent picks one of its actions uniformly at random, every step (a reference, no learning)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from pytest_marl.api import Scenario, TrainingRun


class RandomPolicy:
    def __init__(self, action_counts: Mapping[str, int], seed: int) -> None:
        self.action_counts = dict(action_counts)
        self.seed = seed
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, num_envs: int) -> None:
        # Every evaluation replays the same action stream, whatever ran before it: an evaluation is reproduced by
        # its own seed alone (a robustness variation re-run with --marl-variation, say).
        self.generator.manual_seed(self.seed)

    def act(self, observations: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {
            group: torch.randint(self.action_counts[group], obs.shape[:2], generator=self.generator)
            for group, obs in observations.items()
        }


class RandomAlgorithm:
    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        action_spec = scenario.make_batched_env(num_envs=1).full_action_spec
        self.action_counts = {
            group: int(action_spec[group, "action"].space.n) for group in action_spec.keys() if isinstance(group, str)
        }
        self.seed = seed

    def train(self, run: TrainingRun) -> None:
        pass

    def policy(self) -> RandomPolicy:
        return RandomPolicy(self.action_counts, self.seed)
