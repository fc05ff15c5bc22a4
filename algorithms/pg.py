"""``pg``: vanilla policy gradient (REINFORCE, Williams 1992) with a learned state-value baseline, per agent group.

REINFORCE with a baseline, not without: each action's weight is its discounted return minus the critic's estimate of
the state's value (torchrl's ``ReinforceLoss`` with the ``TD1`` estimator, that is Monte-Carlo returns; a return cut
by the end of a batch is completed by the critic's value there). The baseline lowers the gradient's variance without
biasing it; Table 1 tunes neither a value coefficient nor an entropy bonus for PG, so the critic's loss has a fixed
weight and there is no entropy term. One gradient step per batch, no gradient clipping (Table 1 does not tick it).
Batches are long (``rollout_steps`` = 70, ``sar-v0``'s whole episode) so that most returns are true Monte-Carlo ones.

One actor and one critic per agent group (UAV_LR and UAV_HR never share parameters); the loop's pieces are
``pytest_marl.learn``'s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict.nn import TensorDictSequential
from torchrl.objectives import ReinforceLoss, ValueEstimators

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    ModulePolicy,
    actor_critic_keys,
    build_config,
    collect,
    estimate_advantages,
    gradient_step,
    groups_of,
    observation_features,
    observation_layout,
    stochastic_actor,
    summed_loss,
    training_env,
    value_critic,
)


@dataclasses.dataclass
class PGConfig:
    learning_rate: float = 1e-3
    """Adam step size (Table 2: log [1e-7, 1e-2])."""
    hidden_sizes: tuple[int, ...] = (128, 128)
    """Units of each hidden layer of the actor and of the baseline (Table 2: 1-3 layers of 64/128/256/512)."""
    gamma: float = 0.99
    """Discount factor (Table 2: [0.9, 0.9999])."""
    num_envs: int = 16
    """Environments stepped together by the collector (a batch of 1,120 steps per update)."""
    rollout_steps: int = 70
    """Steps per environment in each batch; one batch, one gradient step."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""


class PG:
    """The suite's handle on one policy-gradient run: build with hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """Table 1's rows for PG (network, learning rate, discount) in Table 2's regions, plus the transforms."""
        common = hpo.suggest_common(trial)
        common.pop("max_grad_norm")  # drawn with the common rows, but PG clips no gradient (Table 1)
        return {**common, **hpo.suggest_observation(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(PGConfig, hyperparameters, "pg")
        torch.manual_seed(seed)
        self.env = training_env(scenario, config.num_envs, step_count=bool(config.time_feature))
        self.env.set_seed(seed)
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        self.actors, self.losses = [], []
        for group in self.groups:
            features = observation_features(
                self.layout, group, bins=config.observation_bins, time_feature=config.time_feature
            )
            actor = stochastic_actor(group, hidden_sizes=config.hidden_sizes, features=features)
            loss = ReinforceLoss(
                actor, value_critic(group, hidden_sizes=config.hidden_sizes, features=features), loss_critic_type="l2"
            )
            loss.set_keys(**actor_critic_keys(group))
            loss.make_value_estimator(ValueEstimators.TD1, gamma=config.gamma)
            self.actors.append(actor)
            self.losses.append(loss)
        self.policy_module = TensorDictSequential(*self.actors)
        self.parameters = [p for loss in self.losses for p in loss.parameters()]
        self.optimizer = torch.optim.Adam(self.parameters, lr=config.learning_rate)

    def train(self, run: TrainingRun) -> None:
        config = self.config
        batches = collect(
            self.env,
            self.policy_module,
            run,
            frames_per_batch=config.num_envs * config.rollout_steps,
            groups=self.groups,
            policy=self.policy,
        )
        for batch in batches:
            estimate_advantages(batch, self.losses)
            total = summed_loss(self.losses, batch, ("loss_actor", "loss_value"))
            gradient_step(self.optimizer, total, parameters=self.parameters, max_grad_norm=float("inf"))

    def policy(self) -> ModulePolicy:
        """Evaluated by sampling from the policy, as it was trained."""
        return ModulePolicy(self.policy_module, self.groups, deterministic=False)
