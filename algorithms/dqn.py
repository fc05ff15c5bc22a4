"""``dqn``: DQN with Ape-X exploration (the paper's "DQN with Ape-X") for heterogeneous agent groups, on torchrl.

Ape-X (Horgan et al., 2018): K actors, each a slice of the environments with its own exploration rate
(``pytest_marl.learn.exploration``), feed one prioritized replay that one learner samples: double, dueling
Q-networks per agent group, torchrl's ``DQNLoss`` with a ``HardUpdate`` target, 3-step returns carried across the
actors' batches (``NStepReturns``); a transition's priority is its groups' largest TD error; evaluated
epsilon-greedy (0.05). The actors run in ``actor_processes = 2`` processes (``collect_async``: **not deterministic
under a seed**); 0 runs them in this process, for exact replay. Not kept: remote actors, actor-side priorities.

Read in order: the hyperparameters, the build, the update, ``train``. What is not the paper's algorithm is a variant
overriding one step (``dqn_mixing.py``: ``dqn_vdn``, ``dqn_qmix``; ``dqn_recurrent.py``) or in ``pytest_marl.learn``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import optuna
import torch
from pytest_marl_algorithms.deprecated import MovedOptions
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.objectives import HardUpdate

from pytest_marl import hpo
from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.learn import (
    ASYNC_KEYS,
    ApeXActors,
    AsyncCollection,
    CheckpointOptions,
    CheckpointSelection,
    Group,
    LearnerOptions,
    ModulePolicy,
    NStepReturns,
    ObservationFeatures,
    actor_of,
    anneal_learning_rate,
    annealing_frames,
    apex_exploration,
    averaged_module,
    build_config,
    collect,
    collect_async,
    coverage_bins_for,
    dueling_q_actor,
    gradient_step,
    groups_of,
    observation_features,
    observation_layout,
    per_item,
    q_learning_loss,
    replay_buffer,
    td_error_magnitude,
    training_env,
    with_novelty_bonus,
)

__all__ = ["DQN", "DQNConfig"]


@dataclasses.dataclass
class DQNConfig(CheckpointOptions, LearnerOptions):
    """The hyperparameters of one run: Table 2's regions where the paper gives them. The options inherited
    (``LearnerOptions``, ``CheckpointOptions``) and ``loss_function`` are not the paper's algorithm: off by default,
    never drawn by HPO, each a shared piece of ``pytest_marl.learn`` (docs/algorithms.md measures each)."""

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
    dueling: bool = True
    """Double DQN (the online network selects the next action, the target network evaluates it), dueling heads."""
    num_actors: int = 4
    """Ape-X actors, each a slice of the environments with its own exploration rate."""
    envs_per_actor: int = 64
    """Environments stepped by each actor."""
    actor_processes: int = 2
    """Processes the actors run in beside the learner (P > 0: each steps 1/P of every actor's slice, collecting while
    the learner updates, **not deterministic under a seed**; 0: taking turns with the learner, exact under a seed)."""
    apex_epsilon: float = 0.4
    apex_alpha: float = 7.0
    """Ape-X's base epsilon and its spread over the actors: actor i of K explores with eps ** (1 + alpha i / (K-1))."""
    steps_per_batch: int = 4
    """Steps of every environment between learner phases."""
    updates_per_batch: int = 4
    """Gradient steps per learner phase (with the defaults one sampled transition per collected one)."""
    batch_size: int = 256
    """Transitions per gradient step."""
    priority_alpha: float = 0.6
    priority_beta: float = 0.4
    """Prioritization and importance-sampling exponents of the replay (Schaul et al., 2016)."""
    n_steps: int = 3
    """Ape-X's n-step returns (the paper's Ape-X uses 3): each stored transition bootstraps n steps later."""
    observation_bins: int = 20
    """Learner-side transform: each observation entry one-hot over this many bins of its bounds (0, unbounded: raw)."""
    time_feature: bool = True
    """Learner-side transform: append the steps since reset over the episode limit (off where none is declared)."""
    # ---- the options (LearnerOptions, CheckpointOptions and this one) are not the paper's; eval_epsilon is
    loss_function: str = "l2"
    """TD loss of torchrl's ``DQNLoss``: "l2" (squared error), "smooth_l1" (Huber: DQN's clipped error) or "l1"."""
    eval_epsilon: float = 0.05
    """Evaluated epsilon-greedy, as DQN's and Ape-X's are (a greedy policy that revisits a joint state cycles)."""


class DQN(MovedOptions):
    """The suite's handle on one DQN (Ape-X) run: build with hyperparameters, ``train``, then ``policy``."""

    name = "dqn"
    Config: type[DQNConfig] = DQNConfig
    item_length = 1  # transitions per stored item (dqn_recurrent stores sequences)

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """The paper's search region for DQN with Ape-X (Table 1 rows ticked for it, regions of Table 2)."""
        return {**hpo.suggest_common(trial), **hpo.suggest_replay(trial)}

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        hyperparameters = self.without_moved(hyperparameters)  # the deprecated ones (pytest_marl_algorithms.deprecated)
        self.config = config = build_config(self.Config, hyperparameters, self.name)
        torch.manual_seed(seed)
        self._check(config)
        processes = config.actor_processes
        envs = config.num_actors * config.envs_per_actor // max(processes, 1)  # in this process, or in each actor's
        coverage = coverage_bins_for(config.coverage_memory, config.novelty_bonus)
        self.make_env = functools.partial(
            training_env, scenario, envs, step_count=bool(config.time_feature), coverage_bins=coverage
        )
        self.env = self.make_env()  # the groups' shapes, and (without actor processes) the environments stepped
        self.groups = groups_of(self.env)
        self.layout = observation_layout(scenario, self.env)  # the scenario's observation bounds and episode limit
        self.env = self._with_state(self.env)
        self.env.set_seed(seed)
        self.memories: list[Any] = []  # modules run before the Q-networks (dqn_recurrent's)
        self.q_actors = [self._q_actor(group, self._features(group)) for group in self.groups]
        self.losses = self._losses()
        self.target_updates = [
            HardUpdate(loss, value_network_update_interval=config.target_update_freq) for loss in self.losses
        ]
        self.seed = seed
        self.actors = ApeXActors(
            count=config.num_actors,
            envs_per_actor=config.envs_per_actor,
            epsilon=config.apex_epsilon,
            alpha=config.apex_alpha,
        )
        self.greedy = TensorDictSequential(*self.memories, *self.q_actors)
        self.buffer = replay_buffer(  # counted in stored items, transitions or sequences
            config.buffer_size // self.item_length,
            config.batch_size // self.item_length,
            prioritized=config.prioritized_replay,
            alpha=config.priority_alpha,
            beta=config.priority_beta,
            seed=seed,
        )
        self.parameters = self._parameters()
        self.optimizer = torch.optim.Adam(self.parameters, lr=config.learning_rate)
        self.averaged = averaged_module(self.greedy, config.eval_average, what=self.name)
        self.selection = CheckpointSelection(
            scenario, config.select_checkpoints, config.select_episodes, config.select_window, what=self.name
        )
        self.collection: AsyncCollection | None = None

    # ---- the build: each a step a variant may override
    def _check(self, config: DQNConfig) -> None:
        if config.actor_processes < 0 or (config.actor_processes and config.envs_per_actor % config.actor_processes):
            raise ValueError(
                f"{self.name}: actor_processes = {config.actor_processes} must be 0 or a positive divisor of "
                f"envs_per_actor ({config.envs_per_actor})"
            )

    def _with_state(self, env: Any) -> Any:
        return env  # the training env as the networks need it (dqn_recurrent adds each group's recurrent state)

    def _memory_size(self) -> int:
        return 0  # the recurrent state the policy carries between steps (dqn_recurrent's memories have one)

    def _features(self, group: Group) -> ObservationFeatures:
        c = self.config
        options = {"coverage_bins": c.coverage_memory, "relative": c.relative_positions}
        return observation_features(self.layout, group, bins=c.observation_bins, time_feature=c.time_feature, **options)

    def _q_actor(self, group: Group, features: ObservationFeatures) -> Any:
        return dueling_q_actor(group, features, self.config.hidden_sizes, dueling=self.config.dueling)

    def _losses(self) -> list[Any]:
        """One ``DQNLoss`` per group, per transition and agent (importance weights are applied in ``_update``)."""
        c = self.config
        return [
            q_learning_loss(
                g, actor, loss_function=c.loss_function, double_dqn=c.double_dqn, gamma=c.gamma, what=self.name
            )
            for g, actor in zip(self.groups, self.q_actors)
        ]

    def _parameters(self) -> list[torch.nn.Parameter]:
        return [p for module in (*self.memories, *self.q_actors) for p in module.parameters()]

    # ---- the update
    def _update(self, sample: TensorDictBase) -> None:
        """One gradient step on the sample's loss; new priorities from the TD errors it left in the sample."""
        loss = self._loss(sample)
        gradient_step(self.optimizer, loss, parameters=self.parameters, max_grad_norm=self.config.max_grad_norm)
        for update in self.target_updates:
            update.step()
        if self.averaged is not None:
            self.averaged.update_parameters(self.greedy)
        if self.config.prioritized_replay:
            # Not update_tensordict_priority: torchrl's skips any sampler that is not its own PrioritizedSampler.
            self.buffer.update_priority(per_item(sample, "index"), self._priorities(sample))

    def _loss(self, sample: TensorDictBase) -> torch.Tensor:
        """Every group's ``DQNLoss``, each transition's weighted by its importance."""
        weight = per_item(sample, "priority_weight") if self.config.prioritized_replay else None
        total = 0.0
        for loss in self.losses:
            per_transition = loss(sample)["loss"].reshape(sample.shape[0], -1).mean(1)
            total = total + (per_transition if weight is None else per_transition * weight).mean()
        return total

    def _priorities(self, sample: TensorDictBase) -> torch.Tensor:
        """Each item's new priority: the largest |TD error| over its groups and agents."""
        errors = [td_error_magnitude(sample.get((g.name, "td_error"))) for g in self.groups]
        return torch.cat([e.reshape(sample.shape[0], -1) for e in errors], dim=1).amax(1).detach()

    # ---- training
    @property
    def steps_per_batch(self) -> int:
        return self.config.steps_per_batch

    def _transitions(self, batch: TensorDictBase, actor: Any, n_step: NStepReturns) -> TensorDictBase | None:
        """What one collected batch adds to the replay: its n-step transitions (``n_step``, the run's, which keeps
        each actor's steps not yet n long), one item each (None while the first batches are shorter than n steps)."""
        transitions = n_step(batch, actor)
        return None if transitions is None else transitions.reshape(-1)

    def train(self, run: TrainingRun) -> None:
        config, processes = self.config, self.config.actor_processes
        # Each actor's epsilon anneals over Table 2's "epsilon time-steps", capped at half the run (annealing_frames:
        # a budget in episodes counts episodes x L_e), so a trial shorter than that (the paper's ~14k steps) exploits.
        anneal = annealing_frames(config.epsilon_timesteps, run, self.layout.episode_limit)
        frames = self.env.batch_size[0] * self.steps_per_batch  # one batch of one process
        collection: dict[str, Any] = {"frames_per_batch": frames, "groups": self.groups, "policy": self.policy}
        stats: list[AsyncCollection] = []
        explore = apex_exploration(self.groups, self.actors, anneal_frames=anneal, seed=self.seed, processes=processes)
        acting = TensorDictSequential(self.greedy, explore)
        if processes:  # an actor process counts only its own frames, 1/P of the run's
            batches = collect_async(self.make_env, acting, run, actors=processes, stats=stats, **collection)
        else:
            batches = collect(self.env, acting, run, **collection)
        n_step = NStepReturns(self.groups, config.n_steps, config.gamma)
        novelty = {"bonus": config.novelty_bonus, "coverage_memory": config.coverage_memory}  # the bonus, if any
        owed = 0.0  # gradient steps due: updates_per_batch per frames of all actors' slices, however many processes
        for batch in batches:
            if config.anneal_lr:
                anneal_learning_rate(self.optimizer, config.learning_rate, run)
            actor = actor_of(batch)
            if processes:
                self.collection = stats[0]
                batch = batch.exclude(*ASYNC_KEYS)
            batch = with_novelty_bonus(batch, self.groups, **novelty)
            items = self._transitions(batch, actor, n_step)
            if items is not None:
                self.buffer.extend(items)
            if len(self.buffer) and run.steps_done + batch.numel() >= config.learning_starts:
                owed += config.updates_per_batch * self.steps_per_batch / config.steps_per_batch / max(processes, 1)
                while owed >= 1 - 1e-9:
                    self._update(self.buffer.sample())
                    owed -= 1
            self.selection.after_batch(run, self.policy)
        self.selection.finish(run, self.policy)

    def policy(self) -> ModulePolicy:
        return ModulePolicy(
            self.greedy if self.averaged is None else self.averaged.module,
            self.groups,
            deterministic=True,
            epsilon=self.config.eval_epsilon,
            recurrent_size=self._memory_size(),
            coverage_bins=self.config.coverage_memory,
        )
