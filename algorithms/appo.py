"""``appo``: asynchronous PPO (as RLlib's APPO): actors in processes of their own keep collecting with slightly stale
weights while the learner runs PPO's clipped update, with V-trace correcting the lag.

``actors`` processes step batched environments of their own with the weights they last received (torchrl's
``MultiAsyncCollector``, through ``pytest_marl.learn.collect_async``); the learner, in this process, takes
``epochs`` x ``minibatches`` clipped-objective steps (torchrl's ``ClipPPOLoss``) on each batch as it arrives and sends
its weights back after every batch. The batch's advantages and value targets come from V-trace
(``pytest_marl.learn.vtrace_advantages``: truncated importance weights between the taken action's probability under
the learner's policy and under the one that collected), as RLlib's APPO does;
``use_vtrace`` (Table 2) off gives GAE advantages instead and leaves the lag to PPO's ratio alone. The PPO ratio
itself is taken against the collecting policy's log-probabilities.

**Not deterministic under a seed** (its spec says ``deterministic=False``): batches come in the order the actors
finish them, and which weights an actor used depends on the scheduling of the processes. ``actor_schedule =
"in_turns"`` (``pytest_marl.learn.collect_in_turns``; ``ci`` runs it) makes a run exact under a seed: the same
actors take turns with the learner in this process, each batch ``actors - 1`` updates old, so V-trace still corrects
a lag. ``self.collection`` measures how many of the actors' env steps ran while the learner was updating
(``pytest_marl.learn.AsyncCollection``).

One actor and one critic per agent group (UAV_LR and UAV_HR never share parameters).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    AsyncCollection,
    ModulePolicy,
    actor_batches,
    actor_critic_keys,
    build_config,
    check_schedule,
    gradient_step,
    groups_of,
    lagged_advantages,
    observation_features,
    observation_layout,
    stochastic_actor,
    summed_loss,
    training_env,
    value_critic,
)


@dataclasses.dataclass
class APPOConfig:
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
    clip_epsilon: float = 0.2
    """PPO clip parameter (Table 2: [0, 1], see pytest_marl.hpo.CLIP_RANGE)."""
    use_vtrace: bool = True
    """Correct the actors' lag with V-trace (Table 2: true / false); off: GAE advantages as if on-policy."""
    gae_lambda: float = 0.95
    """GAE's lambda, used only without V-trace (not tuned in the paper)."""
    actors: int = 2
    """Actors, each with its own environments."""
    actor_schedule: str = "async"
    """How the actors run (``pytest_marl.learn.ACTOR_SCHEDULES``): ``async``, each in a process of its own, collecting
    while the learner learns (not repeatable under a seed); ``in_turns``, taking turns with the learner in this
    process, each batch collected by weights ``actors - 1`` updates old (exact under a seed; no overlap, so slower
    where cores are free). Not the paper's hyperparameter: an execution schedule (``ci`` runs ``in_turns``)."""
    envs_per_actor: int = 128
    """Environments each actor steps together."""
    rollout_steps: int = 16
    """Steps per environment in each actor's batch."""
    epochs: int = 2
    """Passes of the learner over each batch."""
    minibatches: int = 2
    """Minibatches per pass."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""


class APPO:
    """The suite's handle on one APPO run: build with hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """Table 1's rows for APPO (network, learning rate, discount, gradient clip, value and entropy coefficients,
        clip parameter, V-trace) in Table 2's regions, plus the learner-side observation transforms."""
        return {
            **hpo.suggest_common(trial),
            **hpo.suggest_actor_critic(trial),
            **hpo.suggest_clip(trial),
            **hpo.suggest_vtrace(trial),
            **hpo.suggest_observation(trial),
        }

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(APPOConfig, hyperparameters, "appo")
        check_schedule(config.actor_schedule, "appo")
        torch.manual_seed(seed)
        self.make_env = functools.partial(
            training_env, scenario, config.envs_per_actor, step_count=bool(config.time_feature)
        )
        self.env = self.make_env()  # the groups' shapes, and this learner's side of the batched face
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        self.actors, self.losses = [], []
        for group in self.groups:
            features = observation_features(
                self.layout, group, bins=config.observation_bins, time_feature=config.time_feature
            )
            actor = stochastic_actor(group, hidden_sizes=config.hidden_sizes, features=features)
            loss = ClipPPOLoss(
                actor,
                value_critic(group, hidden_sizes=config.hidden_sizes, features=features),
                clip_epsilon=config.clip_epsilon,
                entropy_coeff=config.entropy_coef,
                critic_coeff=config.critic_coef,
                normalize_advantage=True,
            )
            loss.set_keys(**actor_critic_keys(group))
            # GAE for use_vtrace = False; with V-trace, ``advantages`` writes the targets (learn.vtrace_advantages)
            loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.gae_lambda)
            self.actors.append(actor)
            self.losses.append(loss)
        self.policy_module = TensorDictSequential(*self.actors)
        self.parameters = [p for loss in self.losses for p in loss.parameters()]
        self.optimizer = torch.optim.Adam(self.parameters, lr=config.learning_rate)
        self.collection: AsyncCollection | None = None

    def train(self, run: TrainingRun) -> None:
        config, stats = self.config, []
        batches = actor_batches(
            config.actor_schedule,
            self.make_env,
            self.policy_module,
            run,
            actors=config.actors,
            frames_per_batch=config.envs_per_actor * config.rollout_steps,
            groups=self.groups,
            policy=self.policy,
            stats=stats,
        )
        for batch in batches:
            self.collection = stats[0]
            self.advantages(batch)
            flat = batch.reshape(-1)
            for _ in range(config.epochs):
                for chunk in torch.randperm(flat.shape[0]).chunk(config.minibatches):
                    minibatch = flat[chunk]
                    total = summed_loss(self.losses, minibatch)
                    gradient_step(self.optimizer, total, parameters=self.parameters, max_grad_norm=config.max_grad_norm)

    def advantages(self, batch: TensorDictBase) -> None:
        """The batch's advantages and value targets (``pytest_marl.learn.lagged_advantages``: V-trace, or GAE)."""
        lagged_advantages(batch, self.losses, self.groups, gamma=self.config.gamma, use_vtrace=self.config.use_vtrace)

    def policy(self) -> ModulePolicy:
        """Evaluated by sampling from the policy, as it was trained."""
        return ModulePolicy(self.policy_module, self.groups, deterministic=False)
