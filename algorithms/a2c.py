"""``a2c``: synchronous Advantage Actor-Critic (Mnih et al. 2016, the synchronous variant) for heterogeneous agents.

One actor and one critic per agent group (UAV_LR and UAV_HR never share parameters), trained with torchrl's
``A2CLoss`` on advantages from torchrl's ``GAE``: every batch of ``num_envs * rollout_steps`` steps, collected by
torchrl's ``Collector`` from the scenario's batched face with the current policy, gives exactly one gradient step
(no epochs, no minibatches, no clipping of the objective: what separates it from ``ppo``). The environments step in
lock-step, which is what "synchronous" means here; ``a3c`` is the asynchronous variant.

Read top to bottom: the configuration (Table 1's rows ticked for A2C with Table 2's regions, plus the learner-side
observation transforms), the networks, the training loop. The loop's pieces are ``pytest_marl.learn``'s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict.nn import TensorDictSequential
from torchrl.objectives import A2CLoss, ValueEstimators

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
class A2CConfig:
    learning_rate: float = 1e-3
    """Adam step size (Table 2: log [1e-7, 1e-2])."""
    hidden_sizes: tuple[int, ...] = (128, 128)
    """Units of each hidden layer of the actor and of the critic (Table 2: 1-3 layers of 64/128/256/512)."""
    gamma: float = 0.99
    """Discount factor (Table 2: [0.9, 0.9999])."""
    max_grad_norm: float = 10.0
    """Gradient clip: maximum global norm of each update (Table 2: [1, 100])."""
    critic_coef: float = 0.5
    """Weight of the value-function loss (Table 2: [0, 1])."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus (Table 2: log scale, see pytest_marl.hpo.ENTROPY_COEFFICIENT_RANGE)."""
    gae_lambda: float = 0.95
    """GAE's lambda (not tuned in the paper)."""
    num_envs: int = 32
    """Environments stepped together by the collector (a batch of 256 steps per update: 5,900 updates in 1.5M)."""
    rollout_steps: int = 8
    """Steps per environment in each batch; one batch, one gradient step."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""


class A2C:
    """The suite's handle on one A2C run: build with hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """Table 1's rows for A2C (network, learning rate, discount, gradient clip, value and entropy coefficients)
        in Table 2's regions, plus the learner-side observation transforms."""
        return {**hpo.suggest_common(trial), **hpo.suggest_actor_critic(trial), **hpo.suggest_observation(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(A2CConfig, hyperparameters, "a2c")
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
            loss = A2CLoss(
                actor,
                value_critic(group, hidden_sizes=config.hidden_sizes, features=features),
                entropy_coeff=config.entropy_coef,
                critic_coeff=config.critic_coef,
                loss_critic_type="l2",
            )
            loss.set_keys(**actor_critic_keys(group))
            loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.gae_lambda)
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
            total = summed_loss(self.losses, batch)
            gradient_step(self.optimizer, total, parameters=self.parameters, max_grad_norm=config.max_grad_norm)

    def policy(self) -> ModulePolicy:
        """Evaluated by sampling from the policy, as it was trained."""
        return ModulePolicy(self.policy_module, self.groups, deterministic=False)
