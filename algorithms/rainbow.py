"""``rainbow``: Rainbow DQN (Hessel et al., 2018) for heterogeneous agent groups, on torchrl.

Rainbow's six parts, all kept:

- double Q-learning: the online network picks the next action, the target network (``HardUpdate``) scores it;
- dueling: value and advantage streams, ``Z(s, a) = V(s) + A(s, a) - mean_a A(s, a)`` on every atom's logit
  (``pytest_marl.learn.DistributionalQNetwork``);
- prioritized replay: proportional (``pytest_marl.learn.ProportionalPrioritizedSampler``), priorities the
  distributional loss (cross-entropy) of each transition, importance weights whose exponent anneals from
  ``priority_beta`` (0.4) to 1 over the run's budget (``run.progress``: its steps, or its episodes when the budget
  is in episodes, whichever is further along);
- n-step returns: ``pytest_marl.learn.NStepReturns`` (3 steps, carried across batches; fewer at an episode's end);
- distributional (C51): ``atoms`` return atoms on ``[v_min, v_max]``, torchrl's ``DistributionalDQNLoss``
  projecting the n-step Bellman target onto them (a ``DistributionalQValueActor`` acts on their expectation);
- noisy nets: both streams are torchrl ``NoisyLinear`` layers (factorized Gaussian noise, ``noise_std`` = 0.5), their
  noise resampled after every gradient step, in the online and in the target network.

Exploration is the noise; on top of it, because Table 1 ticks "epsilon time-steps" for Rainbow, epsilon-greedy anneals
from ``initial_epsilon`` (1) to ``final_epsilon`` (0.01) over ``epsilon_timesteps`` frames (and by half the run's
budget, steps or episodes, at the latest), so the first frames fill the buffer uniformly and the noise soon does the
exploring. Evaluated with the noise off (the noisy layers' mean weights: ``ModulePolicy``'s deterministic exploration
type) and epsilon-greedy with ``eval_epsilon`` (0.05), as ``dqn`` is. Not kept: Rainbow's Atari settings (convolutions,
32k frames between target updates, a 1M buffer); one process alternates collection and learning, as ``dqn`` does.

One network per agent group (UAV_LR and UAV_HR never share parameters), each trained with its own
``DistributionalDQNLoss`` on transitions sampled from one ``TensorDictReplayBuffer``; a transition's priority is the
largest of its groups' losses. torchrl's C51 loss reads a one-dimensional batch with its action at the root, so each
group's sample is laid out one row per (transition, agent) first (``agent_rows``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.modules import DistributionalDQNnet, DistributionalQValueActor, reset_noise
from torchrl.modules.tensordict_module.actors import DistributionalQValueModule
from torchrl.objectives import DistributionalDQNLoss, HardUpdate

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    STEP_COUNT,
    AnnealedEpsilonGreedy,
    DistributionalQNetwork,
    Group,
    ModulePolicy,
    NStepReturns,
    annealing_frames,
    build_config,
    collect,
    featurised_in_keys,
    gradient_step,
    groups_of,
    observation_features,
    observation_layout,
    replay_buffer,
    training_env,
)


@dataclasses.dataclass
class RainbowConfig:
    learning_rate: float = 1e-3
    """Adam step size (Table 2: log [1e-7, 1e-2]). dqn's 1.5e-4 left the distributions near their uniform start
    (expected returns ~36 where ~2 were due) after 50k steps on a 6x6 grid."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Units of each hidden layer (Table 2: 1-3 layers of 64/128/256/512); the last is each dueling stream's noisy
    hidden layer, the others a plain torso before the streams."""
    gamma: float = 0.9
    """Discount factor (Table 2: [0.9, 0.9999]); 0.9 as ``dqn``'s, which learns fastest there."""
    max_grad_norm: float = 10.0
    """Gradient clip: maximum global norm of each update (Table 2: [1, 100])."""
    buffer_size: int = 50_000
    """Replay capacity in transitions (Table 2: 1e4, 2.5e4, 5e4, 1e5)."""
    epsilon_timesteps: int = 5_000
    """Frames over which epsilon anneals from initial_epsilon to final_epsilon (Table 2: 5e3, 1e4, 5e4)."""
    learning_starts: int = 500
    """Frames collected before the first update (Table 2: [1, 5000])."""
    prioritized_replay: bool = True
    """Sample transitions by their loss (Table 2: true / false)."""
    target_update_freq: int = 25
    """Gradient steps between copies of the online network into the target network (Table 2: [1, 1000]). On a 6x6
    grid, 130k steps, one training seed: mean episode length 11.4 at 25 against 15.3 at 200 (random: 16.4)."""
    num_envs: int = 256
    """Environments stepped side by side."""
    steps_per_batch: int = 4
    """Steps of every environment between learner phases."""
    updates_per_batch: int = 8
    """Gradient steps per learner phase: with the defaults two sampled transitions per collected one (Rainbow's
    Atari setting samples eight). At dqn's one the 6x6 grid was still at random's level after 150k steps."""
    batch_size: int = 256
    """Transitions per gradient step."""
    priority_alpha: float = 0.5
    """Prioritization exponent (Rainbow's 0.5)."""
    priority_beta: float = 0.4
    """Importance-sampling exponent at the start of the run, annealed linearly to 1 at its end (Rainbow's 0.4)."""
    n_steps: int = 3
    """Rainbow's n-step returns (3): each stored transition bootstraps n steps later."""
    atoms: int = 51
    """Atoms of each return distribution (C51's 51)."""
    v_min: float = 0.0
    """Lowest atom: sar-v0's rewards are never negative."""
    v_max: float = 90.0
    """Highest atom: above sar-v0's largest episode reward (86.5 at its defaults); returns beyond are clipped."""
    noise_std: float = 0.5
    """Initial scale of the noisy layers' factorized noise (Rainbow's sigma_0 = 0.5)."""
    initial_epsilon: float = 1.0
    """Epsilon-greedy on top of the noise, at the first frame."""
    final_epsilon: float = 0.01
    """Epsilon-greedy on top of the noise, after epsilon_timesteps frames."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""
    eval_epsilon: float = 0.05
    """Evaluated epsilon-greedy (noise off), as ``dqn`` is: a memoryless greedy policy that revisits a joint state
    cycles until truncation."""


def agent_rows(sample: TensorDictBase, group: Group) -> TensorDict:
    """One group's part of a sampled batch ``(B,)`` as ``(B * agents,)`` rows, one per (transition, agent), with
    the action, reward, done flags and n-step count at the root: torchrl's ``DistributionalDQNLoss`` reads a
    one-dimensional batch with ``(batch, 1)`` rewards, and its ``DistributionalQValueActor`` writes the root
    ``"action"``. ``step_count`` becomes one entry per row, without the agent axis ``ObservationFeatures`` adds."""
    batch, name = sample.shape[0], group.name
    rows = TensorDict(
        {
            name: {"observation": sample.get((name, "observation"))},
            "action": sample.get((name, "action")),
            "steps_to_next_obs": sample.get((name, "steps_to_next_obs")),
            "next": {
                name: {"observation": sample.get(("next", name, "observation"))},
                **{key: sample.get(("next", name, key)) for key in ("reward", "done", "terminated")},
            },
        },
        batch_size=[batch, group.n_agents],
    )
    if STEP_COUNT in sample.keys():
        for prefix in ((), ("next",)):
            rows.set((*prefix, STEP_COUNT), sample.get((*prefix, STEP_COUNT)).expand(batch, group.n_agents))
    return rows.reshape(-1)


class Rainbow:
    """The suite's handle on one Rainbow run: build with hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """The paper's search region for Rainbow (Table 1 rows ticked for it, regions of Table 2), as DQN's."""
        return {**hpo.suggest_common(trial), **hpo.suggest_replay(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(RainbowConfig, hyperparameters, "rainbow")
        torch.manual_seed(seed)  # the weights, and the noise: NoisyLinear draws from torch's global generator
        self.env = training_env(scenario, config.num_envs, step_count=bool(config.time_feature))
        self.env.set_seed(seed)
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        support = torch.linspace(config.v_min, config.v_max, config.atoms)
        self.networks, self.losses, self.target_updates, greedy = [], [], [], []
        for group in self.groups:
            features = observation_features(
                self.layout, group, bins=config.observation_bins, time_feature=config.time_feature
            )
            logits = (group.name, "action_value")
            network = TensorDictModule(
                DistributionalQNetwork(group, features, tuple(config.hidden_sizes), config.atoms, config.noise_std),
                in_keys=featurised_in_keys(group, features),
                out_keys=[logits],
            )
            # What the loss trains: torchrl's actor, which takes no action key and writes the root "action" ...
            actor = DistributionalQValueActor(network, support, action_space="categorical", action_value_key=logits)
            loss = DistributionalDQNLoss(
                actor,
                gamma=config.gamma,
                delay_value=True,
                reduction="none",  # per row: importance weights are applied per transition below
                use_prioritized_weights=False,
            )
            loss.set_keys(action_value=logits)
            # ... and what acts: the same layers, the greedy action (expected return) under the group's own key.
            greedy.append(
                TensorDictSequential(
                    network,
                    DistributionalDQNnet(in_keys=[logits], out_keys=[logits]),  # log-softmax over the atoms
                    DistributionalQValueModule(
                        "categorical", support, action_value_key=logits, out_keys=[(group.name, "action"), logits]
                    ),
                )
            )
            self.networks.append(network)
            self.losses.append(loss)
            self.target_updates.append(HardUpdate(loss, value_network_update_interval=config.target_update_freq))
        self.seed = seed
        self.greedy = TensorDictSequential(*greedy)
        self.buffer = replay_buffer(
            config.buffer_size,
            config.batch_size,
            prioritized=config.prioritized_replay,
            alpha=config.priority_alpha,
            beta=config.priority_beta,
            seed=seed,
        )
        self.parameters = [p for network in self.networks for p in network.parameters()]
        self.optimizer = torch.optim.Adam(self.parameters, lr=config.learning_rate)

    @torch.no_grad()
    def _resample_noise(self) -> None:
        """New factorized noise for every noisy layer, online and target, after each gradient step (NoisyNet)."""
        for loss in self.losses:
            loss.value_network.apply(reset_noise)  # the online parameters are the acting network's own
            with loss.target_value_network_params.to_module(loss.value_network):
                loss.value_network.apply(reset_noise)

    def _learn(self, beta: float) -> None:
        if self.config.prioritized_replay:
            self.buffer.sampler.beta = beta
        sample = self.buffer.sample()
        batch = sample.shape[0]
        weight = sample.get("priority_weight") if self.config.prioritized_replay else None
        total, priorities = 0.0, []
        with set_exploration_type(ExplorationType.RANDOM):  # noisy layers act with their noise while learning
            for group, loss in zip(self.groups, self.losses):
                rows = agent_rows(sample, group)
                per_transition = loss(rows)["loss"].reshape(batch, -1).mean(1)
                total = total + (per_transition if weight is None else per_transition * weight).mean()
                priorities.append(rows.get("td_error").reshape(batch, -1))
        gradient_step(self.optimizer, total, parameters=self.parameters, max_grad_norm=self.config.max_grad_norm)
        for update in self.target_updates:
            update.step()
        self._resample_noise()
        if self.config.prioritized_replay:
            # the cross-entropy of the projected target, Rainbow's priority; the largest over groups and agents
            self.buffer.update_priority(sample.get("index"), torch.cat(priorities, dim=1).amax(1))

    def train(self, run: TrainingRun) -> None:
        config = self.config
        # As dqn's: the annealing is capped at half the run's length in steps at every budget, so that a short trial
        # still ends greedy (pytest_marl.learn.annealing_frames).
        anneal = annealing_frames(config.epsilon_timesteps, run, self.layout.episode_limit)
        exploration = AnnealedEpsilonGreedy(
            self.groups, config.initial_epsilon, config.final_epsilon, anneal, self.seed
        )
        batches = collect(
            self.env,
            TensorDictSequential(self.greedy, exploration),
            run,
            frames_per_batch=self.env.batch_size[0] * config.steps_per_batch,
            groups=self.groups,
            policy=self.policy,
        )
        logits = [(g.name, "action_value") for g in self.groups]  # re-computed when learning: not stored
        n_step = NStepReturns(self.groups, config.n_steps, config.gamma)
        for batch in batches:
            transitions = n_step(batch.exclude(*logits))
            if transitions is not None:  # None: the first batch was shorter than n steps
                self.buffer.extend(transitions.reshape(-1))
            if len(self.buffer) and run.steps_done + batch.numel() >= config.learning_starts:
                beta = config.priority_beta + (1.0 - config.priority_beta) * min(run.progress, 1.0)
                for _ in range(config.updates_per_batch):
                    self._learn(beta)

    def policy(self) -> ModulePolicy:
        """Greedy on the expected return with the noise off (deterministic exploration type: NoisyLinear's mean
        weights), epsilon-greedy with eval_epsilon."""
        return ModulePolicy(self.greedy, self.groups, deterministic=True, epsilon=self.config.eval_epsilon)
