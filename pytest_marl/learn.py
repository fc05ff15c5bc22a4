"""Small building blocks that learning algorithms share: the glue between torchrl's parts and the suite.

Everything here is optional for a third-party algorithm; the built-in PPO and DQN use it so that each of their files
reads as the algorithm itself. Losses, value estimators, replay buffers and collectors come from torchrl.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.modules import MLP

from .groups import Group, groups_of

__all__ = ["Group", "ModulePolicy", "ProportionalPrioritizedSampler", "build_config", "groups_of", "mlp"]

# torchrl logs an INFO line per replay storage it initialises: noise in a suite that builds hundreds of them.
logging.getLogger("torchrl").setLevel(logging.WARNING)


def mlp(in_features: int, out_features: int, hidden_sizes: Sequence[int], activation: type[nn.Module] = nn.Tanh) -> MLP:
    """torchrl's MLP with one entry of ``hidden_sizes`` per hidden layer (the paper's "ANN architecture")."""
    return MLP(
        in_features=in_features, out_features=out_features, num_cells=list(hidden_sizes), activation_class=activation
    )


def expand_done_keys(batch: TensorDictBase, groups: Sequence[Group]) -> None:
    """Copy the team's ``done``/``terminated`` into each group, shaped like its reward, for torchrl's losses."""
    for group in groups:
        shape = batch.get(("next", group.name, "reward")).shape
        for key in ("done", "terminated"):
            batch.set(("next", group.name, key), batch.get(("next", key)).unsqueeze(-1).expand(shape))


def episodes_finished(batch: TensorDictBase) -> int:
    """Episodes that ended in a collected batch."""
    return int(batch.get(("next", "done")).sum())


class ModulePolicy:
    """A ``pytest_marl.api.Policy`` around a torchrl module that maps group observations to group actions."""

    def __init__(self, module: TensorDictModuleBase, groups: Sequence[Group], deterministic: bool = True) -> None:
        self.module = module
        self.groups = list(groups)
        self.exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM

    def reset(self, num_envs: int) -> None:
        pass

    def act(self, observations: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        batch = next(iter(observations.values())).shape[0]
        td = TensorDict({(g.name, "observation"): observations[g.name] for g in self.groups}, batch_size=[batch])
        with torch.no_grad(), set_exploration_type(self.exploration):
            td = self.module(td)
        return {g.name: td.get((g.name, "action")) for g in self.groups}

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The weights, as the suite attaches them to the case log (``torch.save``; load with weights_only=True)."""
        return self.module.state_dict()

    def load_state_dict(self, state_dict: Mapping[str, torch.Tensor]) -> None:
        self.module.load_state_dict(state_dict)


def build_config(config_class: type, hyperparameters: Mapping[str, Any], algorithm: str) -> Any:
    """``config_class(**hyperparameters)``, naming any key that is not one of its fields."""
    known = {f.name for f in dataclasses.fields(config_class)}
    unknown = sorted(set(hyperparameters) - known)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {', '.join(unknown)} for {algorithm}: valid ones are {', '.join(sorted(known))}"
        )
    return config_class(**hyperparameters)


class ProportionalPrioritizedSampler(Sampler):
    """Proportional prioritized replay (Schaul et al., 2016) for torchrl replay buffers, in plain torch.

    torchrl's own ``PrioritizedSampler`` needs its compiled segment trees, and the ``_torchrl`` extension of the
    torchrl wheels does not load beside the CPU build of torch 2.13 (undefined symbol): this sampler keeps the
    priorities in a tensor and draws with ``torch.multinomial``, O(size) per batch, which at replay sizes up to
    1e5 costs well under a millisecond. Same contract as torchrl's: new transitions get the largest priority seen,
    ``update_priority`` sets ``|td_error| + eps``, samples carry ``priority_weight`` = (p_i / p_min) ** -beta.
    """

    def __init__(self, max_size: int, alpha: float, beta: float, eps: float = 1e-8) -> None:
        self.priorities = torch.zeros(max_size, dtype=torch.float64)
        self.alpha, self.beta, self.eps = alpha, beta, eps
        self.max_priority = 1.0

    def sample(self, storage: Any, batch_size: int) -> tuple[torch.Tensor, dict]:
        size = len(storage)
        if size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        weights = self.priorities[:size]
        index = torch.multinomial(weights, batch_size, replacement=True, generator=self._rng)
        chosen = weights[index]
        return index, {"priority_weight": (chosen / weights.min()).pow(-self.beta).float()}

    def extend(self, index: torch.Tensor) -> None:
        self.priorities[torch.as_tensor(index).reshape(-1)] = self.max_priority**self.alpha

    def add(self, index: int) -> None:
        self.extend(torch.as_tensor([index]))

    @torch.no_grad()
    def update_priority(self, index: Any, priority: Any, *, storage: Any = None) -> None:
        priority = torch.as_tensor(priority, dtype=torch.float64).reshape(-1).abs() + self.eps
        self.max_priority = max(self.max_priority, float(priority.max()))
        self.priorities[torch.as_tensor(index).reshape(-1)] = priority**self.alpha

    def state_dict(self) -> dict[str, Any]:
        return {"priorities": self.priorities.clone(), "max_priority": self.max_priority}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.priorities.copy_(state_dict["priorities"])
        self.max_priority = state_dict["max_priority"]

    def _empty(self) -> None:
        self.priorities.zero_()
        self.max_priority = 1.0

    def dumps(self, path: Any) -> None:
        raise NotImplementedError("ProportionalPrioritizedSampler is not saved to disk")

    def loads(self, path: Any) -> None:
        raise NotImplementedError("ProportionalPrioritizedSampler is not loaded from disk")
