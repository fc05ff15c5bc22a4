"""``dqn``: DQN with Ape-X exploration (the paper's "DQN with Ape-X") for heterogeneous agent groups, on torchrl.

Ape-X (Horgan et al., 2018): K actors, each a slice of the batched environments with its own exploration rate
(``pytest_marl.learn.exploration``: annealed from 1 by half the run at the latest), feed one prioritized replay
(``ProportionalPrioritizedSampler``) that one learner samples: double, dueling Q-networks, one per agent group
(UAV_LR and UAV_HR share no parameters), torchrl's ``DQNLoss`` with a ``HardUpdate`` target, n-step returns carried
across the actors' batches (``NStepReturns``, 3 as in Ape-X); a transition's priority is the larger of the groups'
TD errors; evaluated epsilon-greedy (0.05), as DQN and Ape-X are. The actors run in ``actor_processes = 2``
processes of their own (``collect_async``: **not deterministic under a seed**, the spec says so); 0 runs them in
this process, taking turns with the learner, for exact replay. Not kept from Ape-X: actors on other machines, and
actors computing initial priorities.

Options that are not the paper's algorithm (off by default; docs/algorithms.md measures each) come from the shared
pieces: value decomposition (``value_mixing``: ``pytest_marl.learn.mixing``), R2D2-style memory (``recurrent_size``:
``RecurrentMemory``, replayed from the stored state by ``replayed_memories``), the novelty bonus, coverage memory,
relative positions, an averaged evaluation network and checkpoint selection.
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
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from torchrl.modules import QValueActor
from torchrl.objectives import HardUpdate

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    ASYNC_KEYS,
    EPSILON,
    MEMORY,
    MIXINGS,
    ApeXExploration,
    AsyncCollection,
    CheckpointSelection,
    ModulePolicy,
    NStepReturns,
    ObservationFeatures,
    QNetwork,
    actor_of,
    anneal_learning_rate,
    annealing_frames,
    apex_epsilons,
    build_config,
    collect,
    collect_async,
    coverage_bins_for,
    featurised_in_keys,
    gradient_step,
    groups_of,
    n_step_returns,
    observation_features,
    observation_layout,
    q_learning_loss,
    recurrent_memory,
    replay_buffer,
    replayed_memories,
    td_error_magnitude,
    team_q_loss,
    team_transitions,
    training_env,
    with_novelty_bonus,
    with_recurrent_state,
)

__all__ = ["DQN", "EPSILON", "DQNConfig", "apex_epsilons"]


@dataclasses.dataclass
class DQNConfig:
    """The hyperparameters of one run: Table 2's regions where the paper gives them; the options below the line are
    not the paper's algorithm, off by default, and never drawn by HPO (docs/algorithms.md measures each)."""

    learning_rate: float = 1.5e-4
    """Adam step size (Table 2: log [1e-7, 1e-2])."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Units of each hidden layer of the Q-network (Table 2: 1-3 layers of 64/128/256/512)."""
    gamma: float = 0.9
    """Discount factor (Table 2: [0.9, 0.9999]); a short horizon learns fastest here (benchmarks/learning_curve.py)."""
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
    """Processes the actors run in beside the learner (P > 0: each steps every actor's slice at 1/P of its size and
    collects while the learner updates, **not deterministic under a seed**; 0: in the learner's process, taking
    turns with it, exact under a seed). ``envs_per_actor`` must be a multiple of P."""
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
    """Learner-side transform: each observation entry one-hot over this many bins of the scenario's bounds (0: raw;
    off where the observation space is unbounded; ``pytest_marl.learn.ObservationFeatures``)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the episode limit (off where none is declared)."""
    # ---- options, not the paper's algorithm (eval_epsilon, the last field, is the paper's)
    coverage_memory: int = 0
    """The cells of a grid of this side each UAV has occupied since the reset, appended (``CoverageMemory``; 0: off)."""
    novelty_bonus: float = 0.0
    """Never Give Up's episodic novelty added to the training reward for each step to a cell not occupied since the
    reset (``with_novelty_bonus``; 0: off); the scenario's reward and every evaluation stay the paper's."""
    relative_positions: bool = False
    """Append every other agent's position relative to this agent's (``ObservationFeatures``)."""
    anneal_lr: bool = False
    """Anneal the step size linearly to 0 over the run's budget, as CleanRL's PPO does (``anneal_learning_rate``)."""
    loss_function: str = "l2"
    """TD loss of torchrl's ``DQNLoss``: "l2" (squared error), "smooth_l1" (Huber: DQN's clipped error) or "l1"."""
    value_mixing: str = "none"
    """"none" (independent Q-learners, one ``DQNLoss`` per group), "vdn" or "qmix" (``pytest_marl.learn.mixing``:
    torchrl's ``QMixerLoss``, which has neither double Q-learning nor importance weights)."""
    mixing_embed_dim: int = 32
    """Width of QMIX's mixing network (``value_mixing = "qmix"`` only)."""
    recurrent_size: int = 0
    """A GRU of this many units between each Q-network's first hidden layer and its Q-head (``RecurrentMemory``),
    trained R2D2-style on replayed sequences from their stored state, no burn-in (0: off). In-process actors and
    independent learners only."""
    sequence_length: int = 16
    """Steps of every environment per collected batch and per replayed sequence, when ``recurrent_size``."""
    eval_average: float = 0.0
    """Evaluate an exponential moving average of the Q-networks with this decay (torch's ``AveragedModel``; 0: off)."""
    select_checkpoints: int = 0
    """Hand over the best of this many late checkpoints, each on ``select_episodes`` held-out episodes over the last
    ``select_window`` of the budget (``CheckpointSelection``; 0: the last)."""
    select_episodes: int = 500
    """Held-out episodes per selection checkpoint (``select_checkpoints`` only)."""
    select_window: float = 0.5
    """The last fraction of the budget over which the selection checkpoints are spread, the last at its end."""
    eval_epsilon: float = 0.05
    """Evaluated epsilon-greedy, as DQN's and Ape-X's evaluations are (a greedy policy that revisits a joint state
    cycles until truncation)."""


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
            if config.recurrent_size:  # the Q-head reads the memory (one hidden layer: the dueling head alone)
                memory, inputs = recurrent_memory(group, features, hidden_sizes[0], config.recurrent_size)
                self.memories.append(memory)
                self.memory_inputs.append(inputs)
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
            # per transition and agent (importance weights are applied in _learn), bootstrapping n steps later
            loss = q_learning_loss(
                group, actor, loss_function=config.loss_function, double_dqn=config.double_dqn, gamma=config.gamma
            )
            self.q_actors.append(actor)
            self.losses.append(loss)
        if config.value_mixing != "none":
            self.losses = [
                team_q_loss(
                    self.q_actors,
                    self.groups,
                    config.value_mixing,
                    embed_dim=config.mixing_embed_dim,
                    loss_function=config.loss_function,
                    gamma=config.gamma,
                    what="dqn",
                )
            ]
        self.target_updates = [
            HardUpdate(loss, value_network_update_interval=config.target_update_freq) for loss in self.losses
        ]
        self.seed = seed
        self.greedy = TensorDictSequential(*self.memories, *self.q_actors)
        # with memory, the buffer holds sequences: its capacity and samples are counted in transitions all the same
        length = config.sequence_length if config.recurrent_size else 1
        self.buffer = replay_buffer(
            config.buffer_size // length,
            config.batch_size // length,
            prioritized=config.prioritized_replay,
            alpha=config.priority_alpha,
            beta=config.priority_beta,
            seed=seed,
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
            replayed_memories(sample, self.groups, self.memories, self.memory_inputs)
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
