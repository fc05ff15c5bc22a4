"""``ppo``: Proximal Policy Optimisation (clipped objective) for heterogeneous agent groups, on torchrl.

One actor and one critic per agent group (UAV_LR and UAV_HR never share parameters; agents within a group do), each
trained with torchrl's ``ClipPPOLoss`` and ``GAE`` on batches gathered by torchrl's ``Collector`` from the scenario's
batched face. The critic sees the group's observation, which on ``sar-v0`` already holds every agent's position and
flag. The team reward is given to every agent, so each group learns from the same signal.

Read top to bottom: the configuration (every field is a hyperparameter of the paper's Table 1, or a learner-side
observation transform), its search region (Table 2), the networks, the training loop. The collection loop, the key
mapping and the update step are ``pytest_marl.learn``'s, shared with the other learners.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict.nn import TensorDictSequential
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    SEARCH_PARTS,
    LearnerOptions,
    ModulePolicy,
    actor_critic_keys,
    agent_names,
    anneal_learning_rate,
    build_config,
    centralised_value_critic,
    collect,
    coverage_bins_for,
    estimate_advantages,
    gradient_step,
    groups_of,
    observation_features,
    observation_layout,
    recurrent_categorical_actor,
    search_map_for,
    stochastic_actor,
    summed_loss,
    training_env,
    update_keys,
    value_critic,
    with_novelty_bonus,
    with_recurrent_state,
    with_search,
)


@dataclasses.dataclass
class PPOConfig(LearnerOptions):
    """The hyperparameters of one run; the options inherited (``LearnerOptions``: coverage memory, novelty bonus,
    relative positions, an annealed step size) and ``recurrent_size`` are not the paper's algorithm."""

    learning_rate: float = 1e-3
    """Adam step size (Table 2: log [1e-7, 1e-2])."""
    hidden_sizes: tuple[int, ...] = (128, 128)
    """Units of each hidden layer of the actor and of the critic (Table 2: 1-3 layers of 64/128/256/512)."""
    gamma: float = 0.95
    """Discount factor (Table 2: [0.9, 0.9999]). With gae_lambda 0.8, picked on 2-seed curves (63.64 at 1.5M steps
    against 65.27 for 0.99 / 0.95; docs/learning-curves/README.md); at the long budget over 5 re-training seeds it
    reached 64.30 (63.35 to 65.23), the same mean as 0.99 / 0.95's 3 seeds (63.76) with a quarter of their spread."""
    max_grad_norm: float = 10.0
    """Gradient clip: maximum global norm of each update (Table 2: [1, 100])."""
    critic_coef: float = 0.5
    """Weight of the value-function loss (Table 2: [0, 1])."""
    entropy_coef: float = 0.01
    """Weight of the entropy bonus (Table 2: log scale, see pytest_marl.hpo.ENTROPY_COEFFICIENT_RANGE)."""
    clip_epsilon: float = 0.2
    """PPO clip parameter (Table 2: [0, 1], see pytest_marl.hpo.CLIP_RANGE)."""
    gae_lambda: float = 0.8
    """GAE's lambda (not tuned in the paper)."""
    num_envs: int = 512
    """Environments stepped together by the collector."""
    rollout_steps: int = 16
    """Steps per environment in each collected batch (a batch is num_envs * rollout_steps frames)."""
    epochs: int = 4
    """Passes over each batch."""
    minibatches: int = 4
    """Minibatches per pass."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""
    recurrent_size: int = 0
    """Memory: a GRU of this many units between the actor's first hidden layer and its logits, trained on each
    batch's sequences (0: a memoryless actor). Not in the paper's Table 2; the critic stays memoryless."""
    deterministic_evaluation: bool = False
    """Evaluate by sampling the policy (False) or by its most likely action (True)."""
    search_memory: bool = False
    """Memory: the team's search memory (``pytest_marl.learn.search``: uncleared cells and open cues around each agent,
    the unsearched share of each region, the nearest cue and uncleared cell), kept from the agents' observations and
    read by the actor and the critic; only on scenarios that declare a search geometry. Not the paper's (the
    ``ppo_search`` variant's default)."""
    search_window: int = 4
    """Cells on each side of the agent in the search memory's local square (a 9 x 9 square at 4)."""
    search_blocks: int = 4
    """The search memory's regions: the grid cut into this many by this many."""
    centralised_critic: bool = False
    """Coordination: MAPPO's centralised critic (``pytest_marl.learn.centralised_value_critic``), each agent's value
    reading every agent's observation of its group; the actors stay decentralised. A group of one agent (each of
    ``sar-v0``'s) is unchanged by it. Not the paper's; measured in docs/beyond-the-paper (on the example spreads it
    did not help ``ppo_search``)."""
    search_parts: tuple[str, ...] = SEARCH_PARTS
    """Which of the search memory's features the networks read (``pytest_marl.learn.search.PARTS``: each removed in
    turn in docs/beyond-the-paper)."""


class PPO:
    """The suite's handle on one PPO run: build with hyperparameters, ``train``, then ``policy``."""

    name = "ppo"
    Config = PPOConfig

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """The paper's search region for PPO (Table 1 rows ticked for PPO, regions of Table 2), plus the learner-side
        observation transforms."""
        return {
            **hpo.suggest_common(trial),
            **hpo.suggest_actor_critic(trial),
            **hpo.suggest_clip(trial),
            **hpo.suggest_observation(trial),
        }

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(self.Config, hyperparameters, self.name)
        torch.manual_seed(seed)
        bins = coverage_bins_for(config.coverage_memory, config.novelty_bonus)
        self.env = training_env(scenario, config.num_envs, step_count=bool(config.time_feature), coverage_bins=bins)
        self.search = None
        if config.search_memory:  # its tables need the env's groups, so it is added to the env built above
            self.search = search_map_for(
                scenario,
                group_agents=agent_names(self.env),
                window=config.search_window,
                blocks=config.search_blocks,
                parts=config.search_parts,
            )
            self.env = with_search(self.env, self.search)
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        if config.recurrent_size:
            continuous = [g.name for g in self.groups if g.continuous]
            if continuous:
                raise ValueError(
                    f"{self.name}: recurrent_size={config.recurrent_size} gives a categorical actor memory, but group "
                    f"{continuous[0]!r} of {scenario.id!r} acts in continuous actions; use recurrent_size=0 there"
                )
            self.env = with_recurrent_state(self.env, self.groups, config.recurrent_size)
        self.env.set_seed(seed)
        self.actors, self.losses = [], []
        for group in self.groups:
            features = observation_features(
                self.layout,
                group,
                bins=config.observation_bins,
                time_feature=config.time_feature,
                coverage_bins=config.coverage_memory,
                relative=config.relative_positions,
                search_size=self.search.size if self.search else 0,
            )
            actor = (
                recurrent_categorical_actor(
                    group, hidden_sizes=config.hidden_sizes, features=features, recurrent_size=config.recurrent_size
                )
                if config.recurrent_size
                else stochastic_actor(group, hidden_sizes=config.hidden_sizes, features=features)
            )
            build_critic = centralised_value_critic if config.centralised_critic else value_critic
            critic = build_critic(group, hidden_sizes=config.hidden_sizes, features=features)
            loss = ClipPPOLoss(
                actor,
                critic,
                clip_epsilon=config.clip_epsilon,
                entropy_coeff=config.entropy_coef,
                critic_coeff=config.critic_coef,
                normalize_advantage=True,
            )
            loss.set_keys(**actor_critic_keys(group))
            loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.gae_lambda)
            self.actors.append(actor)
            self.losses.append(loss)
        self.policy_module = TensorDictSequential(*self.actors)
        self.parameters = [p for loss in self.losses for p in loss.parameters()]
        self.update_keys = update_keys(self.losses)  # what each minibatch copies of a batch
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
            if config.anneal_lr:
                anneal_learning_rate(self.optimizer, config.learning_rate, run)
            batch = with_novelty_bonus(
                batch, self.groups, bonus=config.novelty_bonus, coverage_memory=config.coverage_memory
            )
            estimate_advantages(batch, self.losses)
            # a memoryless actor learns from shuffled steps; a recurrent one from whole environments' sequences
            data = (batch if config.recurrent_size else batch.reshape(-1)).select(*self.update_keys)
            for _ in range(config.epochs):
                for chunk in torch.randperm(data.shape[0]).chunk(config.minibatches):
                    minibatch = data[chunk]
                    total = summed_loss(self.losses, minibatch)
                    gradient_step(self.optimizer, total, parameters=self.parameters, max_grad_norm=config.max_grad_norm)

    def policy(self) -> ModulePolicy:
        return ModulePolicy(
            self.policy_module,
            self.groups,
            deterministic=self.config.deterministic_evaluation,
            recurrent_size=self.config.recurrent_size,
            coverage_bins=self.config.coverage_memory,
            search=self.search,
        )
