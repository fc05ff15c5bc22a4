"""``ppo``: Proximal Policy Optimisation (clipped objective) for heterogeneous agent groups, on torchrl.

One actor and one critic per agent group (UAV_LR and UAV_HR never share parameters; agents within a group do), each
trained with torchrl's ``ClipPPOLoss`` and ``GAE`` on batches gathered by torchrl's ``Collector`` from the scenario's
batched face. The critic sees the group's observation, which on ``sar-v0`` already holds every agent's position and
flag. The team reward is given to every agent, so each group learns from the same signal.

Read top to bottom: the configuration (every field is a hyperparameter of the paper's Table 1), its search region
(Table 2), the networks, the training loop.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import ModulePolicy, build_config, episodes_finished, expand_done_keys, groups_of, mlp


@dataclasses.dataclass
class PPOConfig:
    learning_rate: float = 3e-3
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
    clip_epsilon: float = 0.2
    """PPO clip parameter (Table 2: [0, 1], see pytest_marl.hpo.CLIP_RANGE)."""
    gae_lambda: float = 0.95
    """GAE's lambda (not tuned in the paper)."""
    num_envs: int = 16
    """Environments stepped together by the collector."""
    rollout_steps: int = 16
    """Steps per environment in each collected batch (a batch is num_envs * rollout_steps frames)."""
    epochs: int = 4
    """Passes over each batch."""
    minibatches: int = 2
    """Minibatches per pass."""
    deterministic_evaluation: bool = False
    """Evaluate by sampling the policy (False) or by its most likely action (True)."""


class PPO:
    """The suite's handle on one PPO run: build with hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """The paper's search region for PPO (Table 1 rows ticked for PPO, regions of Table 2)."""
        return {**hpo.suggest_common(trial), **hpo.suggest_actor_critic(trial), **hpo.suggest_clip(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(PPOConfig, hyperparameters, "ppo")
        torch.manual_seed(seed)
        self.env = scenario.make_batched_env(num_envs=config.num_envs)
        self.env.set_seed(seed)
        self.groups = groups_of(self.env)
        self.actors, self.losses = [], []
        for group in self.groups:
            logits = TensorDictModule(
                mlp(group.observation_size, group.n_actions, config.hidden_sizes),
                in_keys=[(group.name, "observation")],
                out_keys=[(group.name, "logits")],
            )
            actor = ProbabilisticActor(
                logits,
                in_keys={"logits": (group.name, "logits")},
                out_keys=[(group.name, "action")],
                distribution_class=torch.distributions.Categorical,
                return_log_prob=True,
                log_prob_key=(group.name, "action_log_prob"),
            )
            critic = ValueOperator(
                mlp(group.observation_size, 1, config.hidden_sizes),
                in_keys=[(group.name, "observation")],
                out_keys=[(group.name, "state_value")],
            )
            loss = ClipPPOLoss(
                actor,
                critic,
                clip_epsilon=config.clip_epsilon,
                entropy_coeff=config.entropy_coef,
                critic_coeff=config.critic_coef,
                normalize_advantage=True,
            )
            loss.set_keys(
                reward=(group.name, "reward"),
                action=(group.name, "action"),
                sample_log_prob=(group.name, "action_log_prob"),
                value=(group.name, "state_value"),
                done=(group.name, "done"),
                terminated=(group.name, "terminated"),
                advantage=(group.name, "advantage"),
                value_target=(group.name, "value_target"),
            )
            loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.gae_lambda)
            self.actors.append(actor)
            self.losses.append(loss)
        self.policy_module = TensorDictSequential(*self.actors)
        self.parameters = [p for loss in self.losses for p in loss.parameters()]
        self.optimizer = torch.optim.Adam(self.parameters, lr=config.learning_rate)
        self.episodes_trained = 0

    def train(self, run: TrainingRun) -> None:
        config = self.config
        frames_per_batch = config.num_envs * config.rollout_steps
        collector = Collector(
            self.env,
            self.policy_module,
            frames_per_batch=frames_per_batch,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
        collector.set_seed(run.seed)
        try:
            for batch in collector:
                expand_done_keys(batch, self.groups)
                with torch.no_grad():
                    for loss in self.losses:
                        loss.value_estimator(
                            batch, params=loss.critic_network_params, target_params=loss.target_critic_network_params
                        )
                flat = batch.reshape(-1)
                for _ in range(config.epochs):
                    order = torch.randperm(flat.shape[0])
                    for chunk in order.chunk(config.minibatches):
                        minibatch = flat[chunk]
                        total = 0.0
                        for loss in self.losses:
                            terms = loss(minibatch)
                            total = total + terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                        self.optimizer.zero_grad()
                        total.backward()
                        nn.utils.clip_grad_norm_(self.parameters, config.max_grad_norm)
                        self.optimizer.step()
                self.episodes_trained += episodes_finished(batch)
                if run.checkpoint(self.episodes_trained, self.policy()):
                    break
        finally:
            collector.shutdown()

    def policy(self) -> ModulePolicy:
        return ModulePolicy(self.policy_module, self.groups, deterministic=self.config.deterministic_evaluation)
