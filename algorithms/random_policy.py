"""``random``: every agent picks one of its actions uniformly at random, every step (a reference, no learning); for
continuous actions, each entry uniformly within its bounds."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.core.groups import Group, groups_of


class RandomPolicy:
    def __init__(self, groups: Mapping[str, Group | int], seed: int) -> None:
        """``groups``: each group's ``Group``, or for discrete actions its number of actions."""
        self.groups = {
            name: group if isinstance(group, Group) else Group(name, 0, 0, int(group)) for name, group in groups.items()
        }
        self.seed = seed
        self.generator = torch.Generator().manual_seed(seed)

    def reset(self, num_envs: int) -> None:
        # Every evaluation replays the same action stream, whatever ran before it: an evaluation is reproduced by
        # its own seed alone (a robustness variation re-run with --marl-variation, say).
        self.generator.manual_seed(self.seed)

    def act(self, observations: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {name: self._draw(self.groups[name], obs.shape[:2]) for name, obs in observations.items()}

    def _draw(self, group: Group, shape: torch.Size) -> torch.Tensor:
        if not group.continuous:
            return torch.randint(group.n_actions, shape, generator=self.generator)
        low, high = torch.tensor(group.action_low), torch.tensor(group.action_high)
        return low + (high - low) * torch.rand(*shape, group.action_size, generator=self.generator)


class RandomAlgorithm:
    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.groups = {group.name: group for group in groups_of(scenario.make_batched_env(num_envs=1))}
        self.seed = seed

    def train(self, run: TrainingRun) -> None:
        pass

    def policy(self) -> RandomPolicy:
        return RandomPolicy(self.groups, self.seed)
