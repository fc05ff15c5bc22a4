"""``sac``: Soft Actor-Critic for discrete actions (Christodoulou, 2019) for heterogeneous agent groups, on torchrl.

Christodoulou's discrete SAC keeps SAC's maximum-entropy objective and replaces its sampled expectations over
actions by exact sums: the policy outputs a categorical distribution, each Q-network one value per action, the soft
value of the next state is ``V(s') = sum_a pi(a|s') [min_i Q'_i(s', a) - alpha log pi(a|s')]``, the actor minimises
``sum_a pi(a|s) [alpha log pi(a|s) - min_i Q_i(s, a)]``, and the temperature alpha is learnt (the automatic entropy
temperature) so that the policy's entropy tracks a target, a fraction ``target_entropy_weight`` of ``log |A|``.
Kept from the paper: those three losses, two Q-networks with the clipped double-Q target, target Q-networks (here
Polyak-averaged after every update), one replay buffer sampled uniformly, and one Adam each for the actors, the
Q-networks and the temperatures, each with its own gradient clip (one Adam over all three is the same elementwise, but
one global clip let the critics' gradients shrink the actors' and temperatures' steps). Over 3 seeds to 1.5M steps
(``benchmarks/learning_curve.py sac --steps 1500000 --points 6 --seeds 3``) it does not get worse as it trains: 67.29 +-
0.83 at 250k steps, 66.56 +- 0.72 at 1.5M, every seed better at the end than at its first checkpoint (random 67.33 on
the same episodes; ``docs/learning-curves/tuning/sac3x1500k_separate_optimizers.txt``). The target entropy is stated as
``target_entropy_weight`` x log |A| = 0.3 x log 4 = 0.42 nats per agent. Not kept: the paper's target entropy of 0.98
log |A|: on this scenario the policy then stays almost uniform (entropy ~1.3 of 1.39 nats) and, evaluated by sampling,
plays little better than the random policy (6x6 grid, 80k steps, one training seed: mean episode length 14.5 at 0.98
against 13.0 at the default 0.3, random 16.4); and its Atari scale (one environment, large buffer, long warm-up): here
``num_envs`` environments step ``steps_per_batch`` times between ``updates_per_batch`` gradient steps. The policy is
evaluated by sampling from it (``ModulePolicy(..., deterministic=False)``), as SAC's stochastic policy is meant to act.

One actor and one pair of Q-networks (with their targets and their own temperature) per agent group: UAV_LR and UAV_HR
never share parameters; agents within a group do. The team reward is given to every agent. torchrl parts:
``DiscreteSACLoss`` (Q, actor and temperature losses; soft Q targets through its TD(0) value estimator), ``SoftUpdate``
(the target Q-networks), ``TensorDictReplayBuffer`` over a ``LazyTensorStorage`` with a ``RandomSampler``, and the
``Collector`` behind ``pytest_marl.learn.collect``. The actor is ``pytest_marl.learn.categorical_actor``, the Q-networks
``pytest_marl.learn.q_network``, on the same features.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict.nn import TensorDictSequential
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.objectives import DiscreteSACLoss, SACLoss, SoftUpdate

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    Group,
    ModulePolicy,
    ObservationFeatures,
    action_value_network,
    build_config,
    categorical_actor,
    collect,
    gaussian_actor,
    group_keys,
    groups_of,
    observation_features,
    observation_layout,
    q_network,
    training_env,
)


@dataclasses.dataclass
class SACConfig:
    learning_rate: float = 3e-3
    """Adam step size of the actors, the Q-networks and the temperatures (Table 2: log [1e-7, 1e-2]). On the 6x6
    grid (80k steps, one training seed) 3e-3 reached a mean episode length of 13.0 against 14.1 at 1e-3."""
    hidden_sizes: tuple[int, ...] = (128, 128)
    """Units of each hidden layer of the actor and of each Q-network (Table 2: 1-3 layers of 64/128/256/512). (256,
    256) makes an update about 2.5 times as long on one CPU thread."""
    gamma: float = 0.9
    """Discount factor (Table 2: [0.9, 0.9999]). A short horizon, as for dqn: the reward L_e - t already pays for
    speed."""
    max_grad_norm: float = 10.0
    """Gradient clip: maximum global norm of each update (Table 2: [1, 100])."""
    buffer_size: int = 100_000
    """Replay capacity in transitions."""
    batch_size: int = 1024
    """Transitions per gradient step (large: on CPU an update's cost is mostly fixed overhead at these sizes)."""
    tau: float = 0.005
    """Polyak step of the target Q-networks after every gradient step (torchrl's ``SoftUpdate``)."""
    learning_starts: int = 1_000
    """Frames collected before the first update."""
    num_envs: int = 64
    """Environments stepped together by the collector."""
    steps_per_batch: int = 4
    """Steps of every environment between learner phases."""
    updates_per_batch: int = 2
    """Gradient steps per learner phase (with the defaults each collected transition is sampled 8 times)."""
    alpha_init: float = 0.1
    """Initial entropy temperature. From 1.0 the temperature needs more updates than a short run has to come down
    (6x6 grid, 80k steps, one training seed: 15.0 against 13.0 from 0.1)."""
    target_entropy_weight: float = 0.3
    """Target entropy as a fraction of log |A|, the uniform policy's. Christodoulou's 0.98 keeps the policy almost
    uniform, which sampled evaluation plays close to random (6x6 grid, 80k steps, one training seed: 14.5 at 0.98,
    13.0 at 0.3 and at 0.1)."""
    continuous_target_entropy: float | None = None
    """Continuous actions only: the temperature's target entropy per agent; None: minus the action's entries
    (Haarnoja et al.'s heuristic, -5 on MPE's five forces). Discrete actions use ``target_entropy_weight``."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""


def discrete_sac(group: Group, config: SACConfig, features: ObservationFeatures) -> tuple[Any, DiscreteSACLoss]:
    """Christodoulou's discrete SAC for a group of discrete actions: a categorical actor, two Q-networks of one value
    per action, the temperature's target a fraction of log |A|."""
    actor = categorical_actor(group, hidden_sizes=config.hidden_sizes, features=features)
    loss = DiscreteSACLoss(
        actor,
        q_network(group, config.hidden_sizes, features),
        action_space="categorical",
        num_actions=group.n_actions,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=config.alpha_init,
        target_entropy_weight=config.target_entropy_weight,
        delay_qvalue=True,
    )
    loss.set_keys(**group_keys(group, action_value="action_value", value="state_value", priority="td_error"))
    return actor, loss


def continuous_sac(group: Group, config: SACConfig, features: ObservationFeatures) -> tuple[Any, SACLoss]:
    """Haarnoja et al.'s SAC (2018, the version without a state-value network) for a group of continuous actions:
    a ``TanhNormal`` actor within the bounds, twin Q-networks of (observation, action) with Polyak-averaged
    targets, the soft target ``r + gamma (1 - terminated) (min_i Q'_i(s', a') - alpha log pi(a'|s'))`` with a'
    sampled from the policy at s' (torchrl's ``SACLoss``), and the temperature learnt towards the target entropy
    ``continuous_target_entropy`` (default minus the action's entries, theirs)."""
    actor = gaussian_actor(group, hidden_sizes=config.hidden_sizes, features=features)
    target = config.continuous_target_entropy
    loss = SACLoss(
        actor,
        action_value_network(group, config.hidden_sizes, features),
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=config.alpha_init,
        target_entropy=-float(group.action_size) if target is None else float(target),
        delay_qvalue=True,
    )
    keys = group_keys(group, state_action_value="state_action_value", log_prob="action_log_prob", value="state_value")
    loss.set_keys(**keys, priority=(group.name, "td_error"))
    return actor, loss


class SAC:
    """The suite's handle on one SAC run (discrete or continuous, by each group's actions): build with
    hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """The paper's search region for SAC (Table 1 rows ticked for it: network, learning rate, discount, gradient
        clip; regions of Table 2), plus the learner-side observation transforms."""
        return {**hpo.suggest_common(trial), **hpo.suggest_observation(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(SACConfig, hyperparameters, "sac")
        torch.manual_seed(seed)
        self.env = training_env(scenario, config.num_envs, step_count=bool(config.time_feature))
        self.env.set_seed(seed)
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        self.actors, self.losses, self.target_updates = [], [], []
        for group in self.groups:
            features = observation_features(
                self.layout, group, bins=config.observation_bins, time_feature=config.time_feature
            )
            actor, loss = (continuous_sac if group.continuous else discrete_sac)(group, config, features)
            loss.make_value_estimator(gamma=config.gamma)
            self.actors.append(actor)
            self.losses.append(loss)
            self.target_updates.append(SoftUpdate(loss, tau=config.tau))
        self.policy_module = TensorDictSequential(*self.actors)
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(config.buffer_size),
            sampler=RandomSampler(),
            batch_size=config.batch_size,
            generator=torch.Generator().manual_seed(seed),
        )
        # As Haarnoja et al. and Christodoulou give it: one optimizer (and one gradient clip) each for the actors, the
        # Q-networks and the temperatures, so that the critics' large early gradients neither clip the actors' updates
        # away nor share Adam's step statistics with them (the targets are buffers, never optimized).
        self.parts = {
            "actor": [p for loss in self.losses for p in loss.actor_network_params.values(True, True)],
            "qvalue": [p for loss in self.losses for p in loss.qvalue_network_params.values(True, True)],
            "alpha": [loss.log_alpha for loss in self.losses],
        }
        self.optimizers = {
            part: torch.optim.Adam(parameters, lr=config.learning_rate) for part, parameters in self.parts.items()
        }

    def _learn(self) -> None:
        sample = self.buffer.sample()
        total = 0.0
        for loss in self.losses:
            # the three terms touch disjoint parameters: the actor term reads detached Q-values, the temperature term
            # a detached entropy, and the Q target is computed without gradients; so one backward pass gives each
            # optimizer exactly its own loss's gradient
            terms = loss(sample)
            total = total + terms["loss_qvalue"] + terms["loss_actor"] + terms["loss_alpha"]
        for optimizer in self.optimizers.values():
            optimizer.zero_grad()
        total.backward()
        for part, optimizer in self.optimizers.items():
            torch.nn.utils.clip_grad_norm_(self.parts[part], self.config.max_grad_norm)
            optimizer.step()
        for update in self.target_updates:
            update.step()

    def train(self, run: TrainingRun) -> None:
        config = self.config
        batches = collect(
            self.env,
            self.policy_module,
            run,
            frames_per_batch=config.num_envs * config.steps_per_batch,
            groups=self.groups,
            policy=self.policy,
        )
        for batch in batches:
            self.buffer.extend(batch.reshape(-1))
            if run.steps_done + batch.numel() >= config.learning_starts:
                for _ in range(config.updates_per_batch):
                    self._learn()

    def policy(self) -> ModulePolicy:
        return ModulePolicy(self.policy_module, self.groups, deterministic=False)
