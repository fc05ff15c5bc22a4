"""``dqn``: DQN with Ape-X exploration (the paper's "DQN with Ape-X") for heterogeneous agent groups, on torchrl.

Ape-X (Horgan et al., 2018) runs many actors, each with its own fixed exploration rate
``epsilon_i = apex_epsilon ** (1 + apex_alpha * i / (K - 1))``, feeding one prioritized replay buffer that a single
learner samples. Here the K actors are K slices of the batched environments, each slice with its own epsilon
(annealed from 1 to epsilon_i over ``epsilon_timesteps`` frames, the paper's "epsilon time-steps", and by half the
run's budget at the latest, at every budget). By default they run in ``actor_processes = 2`` processes of their own
(``pytest_marl.learn.collect_async``, torchrl's ``MultiAsyncCollector``), as Ape-X's actors do: each process steps
every actor's slice at 1/P of its size and keeps collecting with the weights it last received while the learner, in
this process, updates; the learner makes the same number of gradient steps per collected frame as in one process.
Such a run is **not deterministic under a seed** (batches arrive in the order the processes finish them, and which
weights an actor used depends on the scheduling; its spec says ``deterministic=False``, and the suite treats its
seed-to-seed spread as part of the statistics). ``actor_processes = 0`` is the one-process form for exact replay:
one torchrl ``Collector`` steps every actor's slice in this process, taking turns with the learner. Kept from Ape-X:
per-actor exploration rates, one shared prioritized buffer, a target network, double and dueling Q-learning, actors
beside the learner, n-step returns (``n_steps``, 3 as in the paper's Ape-X) carried across the actors' batches
(``pytest_marl.learn.NStepReturns``: every transition gets its n steps unless its episode ended sooner). Not kept:
actors on other machines, and actors computing initial priorities. The policy is evaluated epsilon-greedy with a
small epsilon (``eval_epsilon``, 0.05), as DQN and Ape-X are.

One Q-network per agent group (UAV_LR and UAV_HR never share parameters), each trained with torchrl's ``DQNLoss``
on transitions sampled from one torchrl ``TensorDictReplayBuffer`` with proportional prioritization (see
``pytest_marl.learn.ProportionalPrioritizedSampler`` for why not torchrl's own); a transition's priority is the
larger of the groups' TD errors. With ``value_mixing = "vdn"`` the groups learn one team value instead (value
decomposition, Sunehag et al., 2018): torchrl's ``QMixerLoss`` with its ``VDNMixer`` regresses the sum of every UAV's
chosen Q-value on the team reward plus the discounted sum of their greedy next values, so that each Q-network learns
its share of the team's return rather than the whole return with its teammate's choices as noise (``TeamQValues``
stacks the heterogeneous groups' values into one agent dimension for it).

With ``recurrent_size > 0`` each group's Q-network has memory, as R2D2 (Kapturowski et al., 2019) gives Ape-X: a GRU
(``pytest_marl.learn.RecurrentMemory``) between the first hidden layer and the Q-head, its state carried by the
collector and by the evaluated policy, reset at every episode's start. The replay then holds every environment's
batch of ``sequence_length`` steps as one sequence, with the recurrent state stored when it was collected; a sampled
sequence is unrolled from that state (R2D2's "stored state", without its burn-in), and the next observation of each
n-step transition gets its memory by one GRU step from the memory of the transition's last step. ``DQNLoss`` then
trains the Q-heads on those memories as on observations; the GRU learns through the online values only (the target
network is the Q-head's, reading the online GRU's memories, without gradients).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase, TensorDictSequential
from torch import nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from torchrl.modules import QMixer, QValueActor, VDNMixer
from torchrl.objectives import DQNLoss, HardUpdate, QMixerLoss

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    ASYNC_KEYS,
    AsyncCollection,
    CheckpointSelection,
    Group,
    ModulePolicy,
    NStepReturns,
    ObservationFeatures,
    ProportionalPrioritizedSampler,
    RecurrentMemory,
    actor_of,
    anneal_learning_rate,
    annealing_frames,
    build_config,
    collect,
    collect_async,
    coverage_bins_for,
    featurised_in_keys,
    gradient_step,
    group_keys,
    groups_of,
    mlp,
    n_step_returns,
    observation_features,
    observation_layout,
    recurrent_in_keys,
    recurrent_state_key,
    td_error_magnitude,
    training_env,
    with_novelty_bonus,
    with_recurrent_state,
)


@dataclasses.dataclass
class DQNConfig:
    learning_rate: float = 1.5e-4
    """Adam step size (Table 2: log [1e-7, 1e-2])."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Units of each hidden layer of the Q-network (Table 2: 1-3 layers of 64/128/256/512)."""
    gamma: float = 0.9
    """Discount factor (Table 2: [0.9, 0.9999]). A short horizon learns fastest here (1.5M steps, 2 seeds: 64.74 at
    0.9 against 67.26 at 0.96 and 67.4 at 0.99 with lr 1e-3; benchmarks/learning_curve.py)."""
    max_grad_norm: float = 10.0
    """Gradient clip: maximum global norm of each update (Table 2: [1, 100])."""
    buffer_size: int = 50_000
    """Replay capacity in transitions (Table 2: 1e4, 2.5e4, 5e4, 1e5)."""
    epsilon_timesteps: int = 5_000
    """Frames over which each actor's epsilon anneals from 1 to its Ape-X value (Table 2: 5e3, 1e4, 5e4)."""
    learning_starts: int = 500
    """Frames collected before the first update (Table 2: [1, 5000])."""
    prioritized_replay: bool = True
    """Sample transitions by TD error (Table 2: true / false)."""
    target_update_freq: int = 200
    """Gradient steps between copies of the online network into the target network (Table 2: [1, 1000])."""
    double_dqn: bool = True
    """Select the next action with the online network, evaluate it with the target network."""
    dueling: bool = True
    """Separate state-value and advantage heads."""
    num_actors: int = 4
    """Ape-X actors, each a slice of the environments with its own exploration rate."""
    envs_per_actor: int = 64
    """Environments stepped by each actor."""
    actor_processes: int = 2
    """Processes the actors run in beside the learner, as Ape-X's actors do (P > 0: P processes, each stepping every
    actor's slice at 1/P of its size and collecting while the learner updates: **not deterministic under a seed**;
    2 by default, one per core of a 2-core machine; 0: in the learner's process, taking turns with it, which replays
    exactly under a seed). ``envs_per_actor`` must be a multiple of P."""
    apex_epsilon: float = 0.4
    """Ape-X's base epsilon."""
    apex_alpha: float = 7.0
    """Ape-X's spread of epsilons over the actors."""
    steps_per_batch: int = 4
    """Steps of every environment between learner phases."""
    updates_per_batch: int = 4
    """Gradient steps per learner phase (with the defaults one sampled transition per collected one)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    priority_alpha: float = 0.6
    """Prioritization exponent."""
    priority_beta: float = 0.4
    """Importance-sampling exponent."""
    n_steps: int = 3
    """Ape-X's n-step returns (the paper's Ape-X uses 3): each stored transition bootstraps n steps later."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry, scaled by the scenario's observation bounds, one-hot over this
    many bins (0: raw; 20 = sar-v0's side; off where the scenario's observation space is unbounded)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the scenario's episode limit (sar-v0's L_e = 70; off
    where the scenario declares none)."""
    coverage_memory: int = 0
    """Learner-side memory: the cells of a grid of this side that each UAV has occupied since the reset, appended to
    the observation (0: off; 20 = sar-v0's side; ``pytest_marl.learn.CoverageMemory``). Not in the paper's Table 2.
    Off by default: over 5 seeds to 1.5M steps it is 0.8 steps better averaged over the checkpoints from 0.5M (65.86
    against 66.66) but the same at 1.5M (65.60 against 65.72), at half the env steps/s
    (docs/learning-curves/README.md, "Structural changes for dqn")."""
    novelty_bonus: float = 0.0
    """Exploration bonus added to each agent's training reward for every step that takes it to a cell it has not
    occupied since the episode's reset (``pytest_marl.learn.with_novelty_bonus``: Never Give Up's episodic novelty on a
    grid of ``coverage_memory`` cells a side, or ``NOVELTY_BINS`` = 20 when that is off; 0: off). The scenario's reward,
    and every evaluation, stay the paper's. Not in the paper's Table 2, not drawn by HPO, and **off by default**: it is
    an addition to DQN, not the paper's algorithm. Measured (one-process actors, n-step returns cut at batch ends): over
    4 seeds at 1.5M steps (one ``long`` trial), 1,000 episodes each, 64.04 +- 0.33 with 1.0 against 65.55 +- 0.53
    without it (random 66.42), at about four fifths of the env steps/s (benchmarks/search_behaviour.py)."""
    relative_positions: bool = False
    """Learner-side transform: append every other agent's position relative to this agent's (offsets and their signs;
    ``pytest_marl.learn.ObservationFeatures``), so that moving towards a teammate is linear in the input."""
    anneal_lr: bool = False
    """Anneal the step size linearly from ``learning_rate`` to 0 over the run's budget, as CleanRL's PPO does
    (``pytest_marl.learn.anneal_learning_rate``). Not in the paper's Table 2."""
    loss_function: str = "l2"
    """TD loss of torchrl's ``DQNLoss``: "l2" (squared error), "smooth_l1" (Huber: DQN's clipped error) or "l1"."""
    value_mixing: str = "none"
    """How the groups' Q-values are trained: "none" (independent Q-learners, one ``DQNLoss`` per group, each on the
    team reward) or "vdn" (value decomposition: their sum regressed on the team reward, torchrl's ``QMixerLoss`` with
    ``VDNMixer``; it has neither double Q-learning nor importance weights, so ``double_dqn`` and ``priority_beta`` do
    not apply) or "qmix" (QMIX, Rashid et al., 2018: a monotonic mixing network conditioned on the team's state, here
    every UAV's observation side by side, torchrl's ``QMixer``). Not in the paper's Table 2."""
    mixing_embed_dim: int = 32
    """Width of QMIX's mixing network (``value_mixing = "qmix"`` only)."""
    recurrent_size: int = 0
    """Q-networks with memory (0: off): each group's first hidden layer feeds a GRU of this many units
    (``pytest_marl.learn.RecurrentMemory``) whose state the Q-head reads, trained R2D2-style (Kapturowski et al.,
    2019) on replayed sequences of ``sequence_length`` steps from the state stored at each sequence's start (no
    burn-in); the target network is the Q-head's, on the online GRU's memories. In-process actors and independent
    learners only. Not in the paper's Table 2."""
    sequence_length: int = 16
    """Steps of every environment per collected batch, and of each replayed sequence, when ``recurrent_size``: the
    reach of back-propagation through time. The replay ratio stays ``updates_per_batch`` per ``steps_per_batch``
    steps of every environment, and ``batch_size`` and ``buffer_size`` stay counted in transitions."""
    eval_average: float = 0.0
    """Evaluate an exponential moving average of the Q-networks' parameters, updated after every gradient step with
    this decay (0: off, the online networks are evaluated; 0.998 averages over about the last 500 gradient steps),
    torch's ``AveragedModel`` with ``get_ema_multi_avg_fn``. Measured no better on ``sar-v0`` (67.50 at 1.5M on 2 seeds
    with 0.998; docs/learning-curves/README.md). Not in the paper's Table 2."""
    select_checkpoints: int = 0
    """Hand over the best of this many late checkpoints instead of the last (0: the last): each is evaluated on
    ``select_episodes`` held-out episodes over the last ``select_window`` of the budget, and the weights of the
    shortest mean episode length are kept (``pytest_marl.learn.CheckpointSelection``: early stopping on held-out
    episodes, which are not the suite's and not counted as training). Not in the paper's Table 2."""
    select_episodes: int = 500
    """Held-out episodes per selection checkpoint (``select_checkpoints`` only)."""
    select_window: float = 0.5
    """The last fraction of the budget over which the selection checkpoints are spread, the last at its end."""
    eval_epsilon: float = 0.05
    """Evaluated epsilon-greedy, as DQN's and Ape-X's evaluations are: a memoryless greedy policy that revisits a joint
    state cycles until truncation."""


class QNetwork(nn.Module):
    """An MLP from the (transformed) observation to one Q-value per action, optionally with a dueling head."""

    def __init__(self, group: Group, features: ObservationFeatures, hidden_sizes: tuple[int, ...], dueling: bool):
        super().__init__()
        self.dueling = dueling
        width = hidden_sizes[-1]
        self.observation_features = features
        self.features = mlp(features.out_features, width, hidden_sizes[:-1], activation=nn.ReLU)
        self.advantage = nn.Linear(width, group.n_actions)
        self.value = nn.Linear(width, 1) if dueling else None

    def forward(self, observation: torch.Tensor, **named: torch.Tensor) -> torch.Tensor:
        hidden = torch.relu(self.features(self.observation_features(observation, **named)))
        advantage = self.advantage(hidden)
        if self.value is None:
            return advantage
        return self.value(hidden) + advantage - advantage.mean(-1, keepdim=True)


def apex_epsilons(config: DQNConfig, envs_per_actor: int | None = None) -> torch.Tensor:
    """Each environment's final epsilon: actor i's Ape-X rate, repeated over its environments (``envs_per_actor``
    of them, the config's unless given: one actor process holds a slice of each actor's)."""
    k = config.num_actors
    exponents = torch.tensor([1 + config.apex_alpha * i / max(k - 1, 1) for i in range(k)], dtype=torch.float64)
    return (config.apex_epsilon**exponents).float().repeat_interleave(envs_per_actor or config.envs_per_actor)


class ApeXExploration(TensorDictModuleBase):
    """Epsilon-greedy over each group's greedy action, with one annealed epsilon per environment. With
    ``per_process`` the generator is made on first use, in the process that uses it (an actor process), from the
    seed and that process's id, so that the actor processes do not all explore alike (and no generator has to be
    pickled: torch cannot send one to a spawned process)."""

    def __init__(
        self,
        groups: list[Group],
        final_epsilons: torch.Tensor,
        anneal_frames: int,
        seed: int,
        per_process: bool = False,
    ) -> None:
        super().__init__()
        self.groups = groups
        self.in_keys = [(g.name, "action") for g in groups]
        self.anneal_frames = max(anneal_frames, 1)
        self.out_keys = [(g.name, "action") for g in groups] + [EPSILON]
        self.final_epsilons = final_epsilons
        self.frames = 0
        self.seed = seed
        self.generator = None if per_process else torch.Generator().manual_seed(seed)

    def epsilons(self) -> torch.Tensor:
        progress = min(self.frames / self.anneal_frames, 1.0)
        return 1.0 + (self.final_epsilons - 1.0) * progress

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        if self.generator is None:
            self.generator = torch.Generator().manual_seed(hash((self.seed, os.getpid())) % 2**63)
        epsilon = self.epsilons()
        for group in self.groups:
            greedy = td.get((group.name, "action"))
            explore = torch.rand(greedy.shape, generator=self.generator) < epsilon.unsqueeze(-1)
            random = torch.randint(group.n_actions, greedy.shape, generator=self.generator)
            td.set((group.name, "action"), torch.where(explore, random, greedy))
        td.set(EPSILON, epsilon.unsqueeze(-1).expand(td.batch_size[0], 1).clone())
        self.frames += td.batch_size[0]
        return td


EPSILON = "epsilon"
"""Root key of the exploration rate each environment's step was taken with (``ApeXExploration`` writes it, in
whichever process collects): what a test or a diagnostic reads to see each actor's schedule."""
MEMORY = "memory"
"""The key under each group of its ``RecurrentMemory`` output, which the Q-head reads (``recurrent_size`` only)."""
TEAM = "team"
"""The nested key under which ``TeamQValues`` writes the stacked values of every UAV."""
MIXINGS = ("none", "vdn", "qmix")


class TeamQValues(TensorDictModuleBase):
    """Every group's ``QValueActor``, then their action values, greedy actions and chosen values concatenated over
    the agents (``(TEAM, "action_value")`` of shape ``(*B, all UAVs, n_actions)``): the one agent dimension that
    torchrl's ``QMixerLoss`` mixes, for groups that share no parameters."""

    def __init__(self, actors: list[QValueActor], groups: list[Group]) -> None:
        super().__init__()
        self.actors = nn.ModuleList(actors)
        self.groups = groups
        self.in_keys = list(dict.fromkeys(key for actor in actors for key in actor.in_keys))
        self.out_keys = [*(key for actor in actors for key in actor.out_keys)] + [
            (TEAM, name) for name in ("action_value", "action", "chosen_action_value", "state")
        ]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for actor in self.actors:
            actor(td)
        for name, dim in (("action_value", -2), ("action", -1), ("chosen_action_value", -2)):
            td.set((TEAM, name), torch.cat([td.get((g.name, name)) for g in self.groups], dim=dim))
        observations = [td.get((g.name, "observation")) for g in self.groups]
        td.set((TEAM, "state"), torch.cat([o.flatten(-2) for o in observations], dim=-1))  # QMixer's state
        return td


def team_transitions(batch: TensorDictBase, groups: list[Group]) -> TensorDictBase:
    """The root-level keys ``QMixerLoss`` reads, from a batch of (n-step) group transitions: the team's actions,
    the team reward (the mean of the UAVs' rewards; sar-v0 pays every UAV the same) and ``steps_to_next_obs``."""
    batch.set((TEAM, "action"), torch.cat([batch.get((g.name, "action")) for g in groups], dim=-1))
    rewards = torch.cat([batch.get(("next", g.name, "reward")) for g in groups], dim=-2)
    batch.set(("next", "reward"), rewards.mean(-2))
    batch.set("steps_to_next_obs", batch.get((groups[0].name, "steps_to_next_obs"))[..., 0, :])
    return batch


class DQN:
    """The suite's handle on one DQN (Ape-X) run: build with hyperparameters, ``train``, then ``policy``."""

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """The paper's search region for DQN with Ape-X (Table 1 rows ticked for it, regions of Table 2)."""
        return {**hpo.suggest_common(trial), **hpo.suggest_replay(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.config = config = build_config(DQNConfig, hyperparameters, "dqn")
        torch.manual_seed(seed)
        if config.loss_function not in ("l2", "smooth_l1", "l1"):
            raise ValueError(f"dqn: loss_function must be 'l2', 'smooth_l1' or 'l1' (got {config.loss_function!r})")
        if config.value_mixing not in MIXINGS:
            raise ValueError(f"dqn: value_mixing must be 'none', 'vdn' or 'qmix' (got {config.value_mixing!r})")
        processes = config.actor_processes
        if config.recurrent_size < 0 or (config.recurrent_size and config.sequence_length < 1):
            raise ValueError(
                f"dqn: recurrent_size must be >= 0 and sequence_length >= 1 (got {config.recurrent_size}, "
                f"{config.sequence_length})"
            )
        if config.recurrent_size and (processes or config.value_mixing != "none"):
            raise ValueError(
                "dqn: recurrent_size needs actor_processes = 0 and value_mixing = 'none' (got "
                f"{processes} and {config.value_mixing!r})"
            )
        if processes < 0 or (processes and config.envs_per_actor % processes):
            raise ValueError(
                f"dqn: actor_processes = {processes} must be 0 or a positive divisor of envs_per_actor "
                f"({config.envs_per_actor})"
            )
        envs = config.num_actors * config.envs_per_actor // max(processes, 1)  # in this process, or in each actor's
        self.make_env = functools.partial(
            training_env,
            scenario,
            envs,
            bool(config.time_feature),
            coverage_bins_for(config.coverage_memory, config.novelty_bonus),
        )
        self.env = self.make_env()  # the groups' shapes, and (without actor processes) the environments stepped
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        if config.recurrent_size:
            self.env = with_recurrent_state(self.env, self.groups, config.recurrent_size)
        self.env.set_seed(seed)
        self.q_actors, self.losses, self.memories = [], [], []
        self.memory_inputs: list[dict[str, Any]] = []  # each memory's in_keys by argument name
        for group in self.groups:
            features = observation_features(
                self.layout,
                group,
                config.observation_bins,
                config.time_feature,
                coverage_bins=config.coverage_memory,
                relative=config.relative_positions,
            )
            q_in_keys, hidden_sizes = featurised_in_keys(group, features), tuple(config.hidden_sizes)
            if config.recurrent_size:
                memory = TensorDictModule(
                    RecurrentMemory(features, hidden_sizes[0], config.recurrent_size),
                    in_keys=recurrent_in_keys(group, features),
                    out_keys=[(group.name, MEMORY), ("next", recurrent_state_key(group))],
                )
                self.memories.append(memory)
                self.memory_inputs.append(recurrent_in_keys(group, features))
                # the Q-head reads the memory; with a single hidden layer it is the dueling head alone
                features = ObservationFeatures(config.recurrent_size)
                q_in_keys, hidden_sizes = (
                    {"observation": (group.name, MEMORY)},
                    hidden_sizes[1:] or (config.recurrent_size,),
                )
            actor = QValueActor(
                QNetwork(group, features, hidden_sizes, config.dueling),
                in_keys=q_in_keys,
                action_space="categorical",
                action_value_key=(group.name, "action_value"),
                action_key=(group.name, "action"),
                chosen_action_value_key=(group.name, "chosen_action_value"),
            )
            loss = DQNLoss(
                actor,
                loss_function=config.loss_function,
                delay_value=True,
                double_dqn=config.double_dqn,
                action_space="categorical",
                reduction="none",  # per transition and agent: importance weights are applied below
                use_prioritized_weights=False,
            )
            loss.set_keys(
                **group_keys(group, action_value="action_value", value="chosen_action_value", priority="td_error")
            )
            loss.make_value_estimator(gamma=config.gamma)
            # n-step transitions bootstrap gamma ** steps_to_next_obs (fewer than n at an episode's end)
            loss.value_estimator.set_keys(steps_to_next_obs=(group.name, "steps_to_next_obs"))
            self.q_actors.append(actor)
            self.losses.append(loss)
        if config.value_mixing != "none":
            if len({g.n_actions for g in self.groups}) > 1:
                actions = ", ".join(f"{g.name} {g.n_actions}" for g in self.groups)
                raise ValueError(
                    f"dqn: value_mixing {config.value_mixing!r} needs every group to have as many actions "
                    f"(got {actions})"
                )
            n_agents = sum(g.n_agents for g in self.groups)
            state_size = sum(g.n_agents * g.observation_size for g in self.groups)
            mixer = (
                TensorDictModule(
                    VDNMixer(n_agents=n_agents, device="cpu"),
                    in_keys=[(TEAM, "chosen_action_value")],
                    out_keys=["chosen_action_value"],
                )
                if config.value_mixing == "vdn"
                else TensorDictModule(
                    QMixer((state_size,), config.mixing_embed_dim, n_agents, device="cpu"),
                    in_keys=[(TEAM, "chosen_action_value"), (TEAM, "state")],
                    out_keys=["chosen_action_value"],
                )
            )
            team = QMixerLoss(
                TeamQValues(self.q_actors, self.groups),
                mixer,
                loss_function=config.loss_function,
                delay_value=True,
                action_space="categorical",
            )
            team.set_keys(
                action=(TEAM, "action"),
                action_value=(TEAM, "action_value"),
                local_value=(TEAM, "chosen_action_value"),
                global_value="chosen_action_value",
                priority="td_error",
            )
            team.make_value_estimator(gamma=config.gamma)
            team.value_estimator.set_keys(steps_to_next_obs="steps_to_next_obs")
            self.losses = [team]
        self.target_updates = [
            HardUpdate(loss, value_network_update_interval=config.target_update_freq) for loss in self.losses
        ]
        self.seed = seed
        self.greedy = TensorDictSequential(*self.memories, *self.q_actors)
        # with memory, the buffer holds sequences: its capacity and samples are counted in transitions all the same
        length = config.sequence_length if config.recurrent_size else 1
        sampler = (
            ProportionalPrioritizedSampler(config.buffer_size // length, config.priority_alpha, config.priority_beta)
            if config.prioritized_replay
            else RandomSampler()
        )
        self.buffer = TensorDictReplayBuffer(
            storage=LazyTensorStorage(max(config.buffer_size // length, 1)),
            sampler=sampler,
            batch_size=max(config.batch_size // length, 1),
            priority_key="td_error",
            generator=torch.Generator().manual_seed(seed),
        )
        self.parameters = [p for module in (*self.memories, *self.q_actors) for p in module.parameters()]
        if config.value_mixing == "qmix":
            self.parameters += list(self.losses[0].mixer_network_params.values(True, True))
        self.optimizer = torch.optim.Adam(self.parameters, lr=config.learning_rate)
        if not 0.0 <= config.eval_average < 1.0:
            raise ValueError(f"dqn: eval_average must be in [0, 1) (got {config.eval_average})")
        self.averaged = (
            AveragedModel(self.greedy, multi_avg_fn=get_ema_multi_avg_fn(config.eval_average))
            if config.eval_average
            else None
        )
        self.selection = CheckpointSelection(
            scenario, config.select_checkpoints, config.select_episodes, config.select_window, what="dqn"
        )
        self.collection: AsyncCollection | None = None

    def _learn(self) -> None:
        sample = self.buffer.sample()
        if self.config.value_mixing != "none":
            self._learn_team(sample)
            return
        if self.memories:
            self._remember(sample)
        weight = self._per_item(sample, "priority_weight") if self.config.prioritized_replay else None
        total = 0.0
        for loss in self.losses:
            per_transition = loss(sample)["loss"].reshape(sample.shape[0], -1).mean(1)
            total = total + (per_transition if weight is None else per_transition * weight).mean()
        gradient_step(self.optimizer, total, self.parameters, self.config.max_grad_norm)
        self._after_step()
        if self.config.prioritized_replay:
            # Not update_tensordict_priority: torchrl's skips any sampler that is not its own PrioritizedSampler.
            errors = [
                td_error_magnitude(sample.get((g.name, "td_error"))).reshape(sample.shape[0], -1) for g in self.groups
            ]
            self.buffer.update_priority(self._per_item(sample, "index"), torch.cat(errors, dim=1).amax(1).detach())

    @staticmethod
    def _per_item(sample: TensorDictBase, key: str) -> torch.Tensor:
        """A sampled item's index or importance weight: one per transition, or per sequence (its first step's)."""
        value = sample.get(key)
        return value.reshape(sample.shape[0], -1)[:, 0]

    def _remember(self, sample: TensorDictBase) -> None:
        """Write each group's memories into a batch of replayed sequences ``(B, L)``: ``(group, MEMORY)`` unrolled
        with gradients from the stored state at each sequence's start, and the memory of every transition's (n-step)
        next observation, one GRU step from the memory of the transition's last step (without gradients: the
        target's input), so that an episode's end, a truncation and a sequence's end are all handled alike."""
        for group, memory, inputs in zip(self.groups, self.memories, self.memory_inputs):
            hidden, _ = memory.module(**{name: sample.get(key) for name, key in inputs.items()})
            steps = sample.get((group.name, "steps_to_next_obs"))[..., 0, 0]  # (B, L): m of each n-step transition
            last = torch.arange(sample.shape[1]).expand_as(steps) + steps - 1
            index = last.clamp(max=sample.shape[1] - 1).view(*last.shape, 1, 1).expand_as(hidden)
            next_inputs = {  # the features' inputs at the next observation (not its state or is_init)
                name: sample.get(("next", *key) if isinstance(key, tuple) else ("next", key))
                for name, key in inputs.items()
                if name not in ("state", "is_init")
            }
            with torch.no_grad():
                following = memory.module.advance(**next_inputs, state=hidden.gather(1, index))
            sample.set((group.name, MEMORY), hidden)
            sample.set(("next", group.name, MEMORY), following)

    def _after_step(self) -> None:
        for update in self.target_updates:
            update.step()
        if self.averaged is not None:
            self.averaged.update_parameters(self.greedy)

    def _learn_team(self, sample: TensorDictBase) -> None:
        (loss,) = self.losses
        gradient_step(self.optimizer, loss(sample)["loss"], self.parameters, self.config.max_grad_norm)
        self._after_step()
        if self.config.prioritized_replay:
            errors = td_error_magnitude(sample.get("td_error")).reshape(sample.shape[0], -1)
            self.buffer.update_priority(sample.get("index"), errors.amax(1).detach())

    def train(self, run: TrainingRun) -> None:
        config, processes = self.config, self.config.actor_processes
        # Each actor's epsilon anneals over Table 2's "epsilon time-steps", capped at half the run's length in steps
        # at every budget (pytest_marl.learn.annealing_frames: a budget in episodes counts episodes x L_e), so that a
        # trial shorter than its annealing (the literal paper budget is ~14k steps) still ends exploiting.
        anneal = annealing_frames(config.epsilon_timesteps, run, self.layout.episode_limit)
        steps_per_batch = config.sequence_length if config.recurrent_size else config.steps_per_batch
        frames = self.env.batch_size[0] * steps_per_batch  # one batch of one process
        if processes:
            # an actor process counts only its own frames, 1/P of the run's
            exploration = ApeXExploration(
                self.groups,
                apex_epsilons(config, config.envs_per_actor // processes),
                anneal // processes,
                self.seed,
                per_process=True,
            )
            stats: list[AsyncCollection] = []
            batches = collect_async(
                self.make_env,
                TensorDictSequential(self.greedy, exploration),
                run,
                actors=processes,
                frames_per_batch=frames,
                groups=self.groups,
                policy=self.policy,
                stats=stats,
            )
        else:
            exploration = ApeXExploration(self.groups, apex_epsilons(config), anneal, self.seed)
            batches = collect(
                self.env,
                TensorDictSequential(self.greedy, exploration),
                run,
                frames_per_batch=frames,
                groups=self.groups,
                policy=self.policy,
            )
        n_step = NStepReturns(self.groups, config.n_steps, config.gamma)
        owed = 0.0  # gradient steps due: updates_per_batch per frames of all actors' slices, however many processes
        for batch in batches:
            if config.anneal_lr:
                anneal_learning_rate(self.optimizer, config.learning_rate, run)
            actor = actor_of(batch)
            if processes:
                self.collection = stats[0]
                batch = batch.exclude(*ASYNC_KEYS)
            batch = with_novelty_bonus(batch, self.groups, config.novelty_bonus, config.coverage_memory)
            # with memory, each batch is one replayed sequence: its n-step returns stop at the sequence's end
            transitions = (
                n_step_returns(batch, self.groups, config.n_steps, config.gamma)
                if config.recurrent_size
                else n_step(batch, actor)
            )
            if transitions is not None:  # None: the first batch was shorter than n steps
                if config.value_mixing != "none":
                    transitions = team_transitions(transitions, self.groups)
                # memoryless: single transitions; with memory: every environment's batch as one sequence
                self.buffer.extend(transitions if config.recurrent_size else transitions.reshape(-1))
            if len(self.buffer) and run.steps_done + batch.numel() >= config.learning_starts:
                owed += config.updates_per_batch * steps_per_batch / config.steps_per_batch / max(processes, 1)
                while owed >= 1 - 1e-9:
                    self._learn()
                    owed -= 1
            self.selection.after_batch(run, self.policy)
        self.selection.finish(run, self.policy)

    def policy(self) -> ModulePolicy:
        return ModulePolicy(
            self.greedy if self.averaged is None else self.averaged.module,
            self.groups,
            deterministic=True,
            epsilon=self.config.eval_epsilon,
            recurrent_size=self.config.recurrent_size,
            coverage_bins=self.config.coverage_memory,
        )
