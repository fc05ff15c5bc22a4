"""``ModulePolicy``: a trained torchrl module as a ``pytest_marl.api.Policy`` the evaluator plays, with the
learner-side memories (coverage, recurrent state, step count) kept per episode as the training env keeps them.

It must not know training: it only acts.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import (
    ExplorationType,
    set_exploration_type,
)

from ..core.groups import Group
from .features import COVERAGE, IS_INIT, STEP_COUNT, coverage_cells
from .networks import recurrent_state_key
from .search import SEARCH, SearchMap


class ModulePolicy:
    """A ``pytest_marl.api.Policy`` around a torchrl module that maps group observations to group actions.

    ``mode`` says how it acts: ``greedy`` (the most likely action), ``sampled`` (from the policy's distribution,
    drawn from torch's global generator, which ``evaluation.play`` seeds, so evaluations replay exactly), or
    ``epsilon-greedy <e>``: a uniformly random action with probability e, else the greedy one. It counts the steps
    since ``reset`` itself, for a module that reads ``step_count``, with ``recurrent_size`` carries a recurrent
    module's state (``recurrent_state_key``) from each step to the next, zeros after ``reset``, and with
    ``coverage_bins`` keeps the coverage memory (``CoverageMemory``) the module was trained with, with ``search`` the
    search memory (``SearchMemory``)."""

    def __init__(
        self,
        module: TensorDictModuleBase,
        groups: Sequence[Group],
        deterministic: bool = True,
        epsilon: float = 0.0,
        recurrent_size: int = 0,
        coverage_bins: int = 0,
        search: SearchMap | None = None,
    ) -> None:
        self.module = module
        self.search = search
        self.coverage_bins = int(coverage_bins)
        self.groups = list(groups)
        self.exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        self.epsilon = float(epsilon)
        self.mode = f"epsilon-greedy {self.epsilon:g}" if self.epsilon else "greedy" if deterministic else "sampled"
        self.recurrent_size = int(recurrent_size)
        self.reset(1)

    def reset(self, num_envs: int) -> None:
        self.steps = torch.zeros(num_envs, 1, dtype=torch.int64)
        self.state = {
            recurrent_state_key(g): torch.zeros(num_envs, g.n_agents, self.recurrent_size)
            for g in (self.groups if self.recurrent_size else ())
        }
        self.coverage: dict[str, torch.Tensor] = {}
        self.beliefs: dict[str, torch.Tensor] = {}

    def act(self, observations: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        batch = next(iter(observations.values())).shape[0]
        if self.steps.shape[0] != batch:
            self.reset(batch)
        td = TensorDict({(g.name, "observation"): observations[g.name] for g in self.groups}, batch_size=[batch])
        td.set(STEP_COUNT, self.steps.clone())
        if self.recurrent_size:
            td.set(IS_INIT, self.steps == 0)
            td.update(self.state)
        if self.coverage_bins:
            for g in self.groups:
                cells = coverage_cells(observations[g.name], self.coverage_bins)
                first = (self.steps == 0).reshape(-1, *[1] * (cells.dim() - 1))
                self.coverage[g.name] = torch.where(first, cells, self.coverage.get(g.name, cells) | cells)
                td.set((g.name, COVERAGE), self.coverage[g.name])
        if self.search is not None:
            for g in self.groups:
                observation = observations[g.name]
                fresh = self.search.empty(observation.shape[:-2], g.name)
                first = (self.steps == 0).reshape(-1, *[1] * (fresh.dim() - 1))
                belief = torch.where(first, fresh, self.beliefs.get(g.name, fresh))
                self.beliefs[g.name] = belief = self.search.update(belief, observation, g.name)
                td.set((g.name, SEARCH), self.search.features(belief, observation))
        with torch.no_grad(), set_exploration_type(self.exploration):
            td = self.module(td)
        self.steps += 1
        self.state = {key: td.get(("next", key)) for key in self.state}
        actions = {g.name: td.get((g.name, "action")) for g in self.groups}
        if self.epsilon:
            for g in self.groups:
                greedy = actions[g.name]
                explore = torch.rand(greedy.shape) < self.epsilon
                actions[g.name] = torch.where(explore, torch.randint(g.n_actions, greedy.shape), greedy)
        return actions

    def greedy(self) -> ModulePolicy:
        """The same module and memories, acting by its most likely action (no sampling, no epsilon)."""
        return ModulePolicy(
            self.module,
            self.groups,
            deterministic=True,
            recurrent_size=self.recurrent_size,
            coverage_bins=self.coverage_bins,
            search=self.search,
        )

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The weights, as the suite attaches them to the case log (``torch.save``; load with weights_only=True)."""
        return self.module.state_dict()

    def load_state_dict(self, state_dict: Mapping[str, torch.Tensor]) -> None:
        self.module.load_state_dict(state_dict)
