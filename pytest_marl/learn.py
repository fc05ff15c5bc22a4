"""Small building blocks that learning algorithms share: the glue between torchrl's parts and the suite.

Everything here is optional for a third-party algorithm; the built-in learners use it so that each of their files
reads as the algorithm itself and none can get the loop wrong. Losses, value estimators, replay buffers and
collectors come from torchrl. What is here:

- ``collect``: the collection loop (a torchrl ``Collector``, seeded, its batches' done keys per group, every batch's
  steps and finished episodes reported to the ``TrainingRun``, stop when spent or pruned, shut down);
- ``collect_async``: the same loop with the environments stepped by actor processes of their own (torchrl's
  ``MultiAsyncCollector``), the learner's weights sent to them after every update, the overlap measured;
- ``group_keys``: the per-group key mapping every torchrl loss needs (``loss.set_keys(**group_keys(group, ...))``);
- ``estimate_advantages``: every group's advantages and value targets from its loss's value estimator;
- ``vtrace``, ``vtrace_advantages``: V-trace targets from the taken actions' log-probabilities (IMPALA, APPO);
- ``actor_critic_keys``, ``summed_loss``: an actor-critic loss's keys per group, and the losses added up;
- ``gradient_step``: zero-grad, backward, clip, step;
- ``ObservationFeatures``, ``categorical_actor``, ``value_critic``, ``q_network``, ``mlp``: the networks' building
  blocks, with the learner-side observation transforms (binned one-hot features, elapsed time) that hyperparameters
  switch on;
- ``CoverageMemory``, ``with_coverage``: a learner-side memory of the cells the team has occupied (frame stacking's
  kin), kept by the training env and by ``ModulePolicy`` alike;
- ``recurrent_categorical_actor``, ``with_recurrent_state``: a policy with memory (a GRU between the features and
  the logits), its state carried from step to step by torchrl's ``TensorDictPrimer`` and ``InitTracker``;
- ``ModulePolicy``: a torchrl module as a ``pytest_marl.api.Policy``; ``ProportionalPrioritizedSampler``.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.collectors import Collector, MultiAsyncCollector
from torchrl.data import Unbounded
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.envs import (
    EnvBase,
    ExplorationType,
    InitTracker,
    StepCounter,
    TensorDictPrimer,
    Transform,
    TransformedEnv,
    set_exploration_type,
)
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

from .api import Policy, TrainingRun
from .groups import Group, groups_of

__all__ = [
    "ACTOR_CRITIC_TERMS",
    "COVERAGE",
    "NOVELTY_BINS",
    "AsyncCollection",
    "CheckpointSelection",
    "CoverageMemory",
    "Group",
    "ModulePolicy",
    "NStepReturns",
    "ObservationFeatures",
    "ObservationLayout",
    "ProportionalPrioritizedSampler",
    "RecurrentMemory",
    "actor_critic_keys",
    "actor_of",
    "annealing_frames",
    "build_config",
    "categorical_actor",
    "collect",
    "collect_async",
    "coverage_bins_for",
    "coverage_cells",
    "episodic_novelty",
    "estimate_advantages",
    "gradient_step",
    "group_keys",
    "groups_of",
    "lagged_advantages",
    "mlp",
    "n_step_returns",
    "observation_features",
    "observation_layout",
    "q_network",
    "recurrent_categorical_actor",
    "recurrent_state_key",
    "summed_loss",
    "td_error_magnitude",
    "training_env",
    "vtrace",
    "vtrace_advantages",
    "with_coverage",
    "with_novelty_bonus",
    "with_recurrent_state",
    "with_step_count",
]

STEP_COUNT = "step_count"
"""Root key of the steps since the episode's reset (torchrl's ``StepCounter``; ``ModulePolicy`` keeps its own)."""
IS_INIT = "is_init"
"""Root key that torchrl's ``InitTracker`` sets on an episode's first step (a recurrent policy forgets there)."""

# torchrl logs an INFO line per replay storage it initialises: noise in a suite that builds hundreds of them.
logging.getLogger("torchrl").setLevel(logging.WARNING)


def mlp(in_features: int, out_features: int, hidden_sizes: Sequence[int], activation: type[nn.Module] = nn.Tanh) -> MLP:
    """torchrl's MLP with one entry of ``hidden_sizes`` per hidden layer (the paper's "ANN architecture")."""
    return MLP(
        in_features=in_features, out_features=out_features, num_cells=list(hidden_sizes), activation_class=activation
    )


class ObservationFeatures(nn.Module):
    """A learner-side transform of one group's observation (the scenario's observation stays the paper's):

    - ``bins > 0``: every observation entry, scaled to [0, 1] by the scenario's observation bounds ``low`` and
      ``high`` (``sar-v0``'s positions and flags are in [0, 1] already), becomes a one-hot vector over ``bins`` bins
      (with ``bins`` = the grid side, a one-hot position per coordinate); ``observation_features`` switches it off
      where the scenario's observation space is unbounded, so no entry is ever clamped;
    - ``time_horizon > 0``: the steps since the episode's reset divided by it (the scenario's episode limit) is
      appended (a memoryless policy that knows the time can search systematically; the verification reward L_e - t
      depends on it);
    - ``coverage_bins > 0``: the learner's coverage memory (``CoverageMemory``) is appended: for every agent position
      in the observation, the cells of a ``coverage_bins`` x ``coverage_bins`` grid it has occupied since the reset.
    - ``relative``: every other agent's position relative to this agent's own is appended (``x - own x`` and
      ``y - own y`` in [-1, 1], and their signs), for observations laid out as ``sar-v0``'s (own (x, y, flag) first,
      then the others'): with it, "move towards the screener whose flag is up" is linear in the input instead of a
      table over one-hot positions that the network has to learn cell by cell.

    ``forward(observation, *extra)`` takes the extra inputs in the order of ``featurised_in_keys``: the step count if
    ``time_horizon``, then the coverage if ``coverage_bins``.
    """

    def __init__(
        self,
        observation_size: int,
        bins: int = 0,
        time_horizon: int = 0,
        coverage_bins: int = 0,
        relative: bool = False,
        low: torch.Tensor | None = None,
        high: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        self.bins, self.time_horizon, self.coverage_bins = int(bins), int(time_horizon), int(coverage_bins)
        low = torch.zeros(observation_size) if low is None else torch.as_tensor(low, dtype=torch.float32)
        high = torch.ones(observation_size) if high is None else torch.as_tensor(high, dtype=torch.float32)
        self.register_buffer("low", low.reshape(observation_size), persistent=False)
        self.register_buffer("scale", (high - low).reshape(observation_size).clamp_min(1e-12), persistent=False)
        self.relative = bool(relative)
        self.out_features = observation_size * (self.bins or 1) + (1 if self.time_horizon else 0)
        if self.coverage_bins:
            self.out_features += coverage_size(observation_size, self.coverage_bins)
        if self.relative:
            if observation_size % 3:
                raise ValueError(
                    f"relative positions need observations of (x, y, flag) per agent, as sar-v0's; got "
                    f"{observation_size} entries, not a multiple of 3: set relative_positions = False"
                )
            self.out_features += 4 * (observation_size // 3 - 1)

    def forward(self, observation: torch.Tensor, *extra: torch.Tensor | None) -> torch.Tensor:
        step_count = extra[0] if self.time_horizon and extra else None
        coverage = extra[1 if self.time_horizon else 0] if self.coverage_bins else None
        features = observation
        if self.bins:
            scaled = ((observation - self.low) / self.scale).clamp(0, 1)  # within bounds: the clamp is rounding only
            index = (scaled * (self.bins - 1)).round().unsqueeze(-1)
            bins = torch.arange(self.bins, dtype=observation.dtype, device=observation.device)
            features = (index == bins).to(observation.dtype).flatten(-2)  # one-hot, vmap-friendly and cheap
        if self.time_horizon:
            # step_count is (..., 1) per environment; the observation (..., agents, size)
            elapsed = (step_count.to(observation.dtype) / self.time_horizon).unsqueeze(-1)
            features = torch.cat((features, elapsed.expand(*observation.shape[:-1], 1)), -1)
        if self.coverage_bins:
            features = torch.cat((features, coverage.to(observation.dtype)), -1)
        if self.relative:
            xy = observation.unflatten(-1, (-1, 3))[..., :2]  # (..., agents in the observation, 2)
            offsets = (xy[..., 1:, :] - xy[..., :1, :]).flatten(-2)
            features = torch.cat((features, offsets, offsets.sign()), -1)
        return features


@dataclasses.dataclass(frozen=True)
class ObservationLayout:
    """What the learner-side observation features read of a scenario: each group's observation bounds (None where
    an entry is unbounded) and the episode limit (None where the scenario's environment declares none)."""

    bounds: Mapping[str, tuple[torch.Tensor, torch.Tensor] | None]
    episode_limit: int | None


def episode_limit_of(parallel_env: Any) -> int | None:
    """The most steps an episode lasts, as a PettingZoo env declares it: ``max_cycles`` (MPE, Butterfly, and
    ``sar-v0``'s L_e), or a wrapped Gymnasium env's ``spec.max_episode_steps``; None where it says nothing."""
    for env in (parallel_env, getattr(parallel_env, "unwrapped", None), getattr(parallel_env, "env", None)):
        for attribute in ("max_cycles", "max_episode_steps"):
            value = getattr(env, attribute, None)
            if isinstance(value, int) and value > 0:
                return value
        spec = getattr(env, "spec", None)
        value = getattr(spec, "max_episode_steps", None)
        if isinstance(value, int) and value > 0:
            return value
    return None


def observation_layout(scenario: Any, env: EnvBase) -> ObservationLayout:
    """``ObservationLayout`` of ``scenario`` (its ``parallel_env``'s observation spaces and episode limit), for the
    groups of its batched face ``env``."""
    import numpy as np

    from .groups import agent_names

    parallel = scenario.make_parallel_env()
    bounds: dict[str, tuple[torch.Tensor, torch.Tensor] | None] = {}
    for group, agents in agent_names(env).items():
        space = parallel.observation_space(agents[0])
        low, high = getattr(space, "low", None), getattr(space, "high", None)
        finite = low is not None and high is not None and np.all(np.isfinite(low)) and np.all(np.isfinite(high))
        bounds[group] = (
            (torch.as_tensor(low, dtype=torch.float32).flatten(), torch.as_tensor(high, dtype=torch.float32).flatten())
            if finite
            else None
        )
    limit = episode_limit_of(parallel)
    close = getattr(parallel, "close", None)
    if callable(close):
        close()
    return ObservationLayout(bounds, limit)


def observation_features(
    layout: ObservationLayout, group: Group, bins: int, time_feature: bool, **options: Any
) -> ObservationFeatures:
    """A group's ``ObservationFeatures`` with the scenario's own measures: ``bins`` one-hot bins per entry scaled by
    the group's observation bounds (off where they are unbounded), and with ``time_feature`` the elapsed time over
    the scenario's episode limit (off where it declares none). ``options``: ``coverage_bins``, ``relative``."""
    bounds = layout.bounds.get(group.name)
    horizon = layout.episode_limit if time_feature and layout.episode_limit else 0
    low, high = bounds if bounds is not None else (None, None)
    return ObservationFeatures(
        group.observation_size, bins if bounds is not None else 0, horizon, low=low, high=high, **options
    )


POSITIONS_TAG = "positions"
"""The scenario tag that declares sar-v0's observation layout, (x, y, flag) per agent scaled to [0, 1]: what the
coverage memory and the novelty bonus read. Without it they refuse to run (``training_env``)."""

COVERAGE = "coverage"
"""Group key, ``(group, "coverage")``, of the coverage memory that ``CoverageMemory`` and ``ModulePolicy`` keep."""


def coverage_size(observation_size: int, bins: int) -> int:
    """Entries of one agent's coverage memory: a ``bins`` x ``bins`` map per (x, y, flag) triple of its observation."""
    if observation_size % 3:
        raise ValueError(
            f"the coverage memory needs observations of (x, y, flag) per agent, as sar-v0's; got {observation_size} "
            "entries, not a multiple of 3: set coverage_memory = 0"
        )
    return observation_size // 3 * bins * bins


def coverage_cells(observation: torch.Tensor, bins: int) -> torch.Tensor:
    """The cells that the positions in ``observation`` occupy on a ``bins`` x ``bins`` grid, one-hot per position:
    ``(..., 3 * agents)`` laid out as sar-v0's, (x, y, flag) per agent scaled to [0, 1], -> ``(..., agents * bins**2)``
    bool."""
    xy = observation.unflatten(-1, (-1, 3))[..., :2]
    index = (xy.clamp(0, 1) * (bins - 1)).round().long()
    return nn.functional.one_hot(index[..., 0] * bins + index[..., 1], bins * bins).bool().flatten(-2)


def episodic_novelty(batch: TensorDictBase, groups: Sequence[Group], bins: int) -> dict[str, torch.Tensor]:
    """Each agent's episodic novelty in a collected batch that carries ``CoverageMemory``'s ``(group, "coverage")``
    over ``bins`` x ``bins`` cells: 1.0 where the agent's own cell after the step is one it has not occupied since
    the episode's reset, else 0.0, shaped like the group's reward. It is the count-free episodic novelty of Never
    Give Up (Badia et al., 2020) on a grid, computed from the observations alone: a learner may add it to its
    training reward as an exploration bonus; the scenario's reward, and every evaluation, stay the paper's."""
    cells = bins * bins
    novelty = {}
    for group in groups:
        before = batch.get((group.name, COVERAGE))[..., :cells]  # the agent's own position comes first
        after = batch.get(("next", group.name, COVERAGE))[..., :cells]
        new = (after & ~before).any(-1, keepdim=True)
        novelty[group.name] = new.to(batch.get(("next", group.name, "reward")).dtype)
    return novelty


NOVELTY_BINS = 20
"""The grid side over which a learner's novelty bonus counts cells when it keeps no coverage memory (sar-v0's)."""


def coverage_bins_for(coverage_memory: int, novelty_bonus: float) -> int:
    """The side of the ``CoverageMemory`` a learner's training env keeps: its input's memory, the one its novelty
    bonus needs (``NOVELTY_BINS``), or none."""
    return coverage_memory or (NOVELTY_BINS if novelty_bonus else 0)


def with_novelty_bonus(
    batch: TensorDictBase, groups: Sequence[Group], bonus: float, coverage_memory: int
) -> TensorDictBase:
    """A collected batch with ``bonus`` times each agent's ``episodic_novelty`` added to its training reward, and
    without the coverage memory when the learner's input does not read it (``coverage_memory`` 0); ``bonus`` 0: the
    batch unchanged."""
    if not bonus:
        return batch
    for name, novelty in episodic_novelty(batch, groups, coverage_bins_for(coverage_memory, bonus)).items():
        key = ("next", name, "reward")
        batch.set(key, batch.get(key) + bonus * novelty)
    if not coverage_memory:
        batch = batch.exclude(*[k for g in groups for k in ((g.name, COVERAGE), ("next", g.name, COVERAGE))])
    return batch


class CoverageMemory(Transform):
    """A learner-side memory, in the spirit of Atari DQN's frame stacking: writes ``(group, "coverage")``, the cells
    every agent position of the group's observation has occupied since the episode's reset (``coverage_cells``,
    or-ed step by step, cleared where an environment resets). It is computed from the observations alone: the
    scenario's observation stays the paper's, and ``ModulePolicy`` keeps the same memory when the policy is
    evaluated. A memoryless policy that knows where the team has been can search without revisiting."""

    def __init__(self, groups: Sequence[Group], bins: int) -> None:
        self.groups, self.bins = list(groups), int(bins)
        super().__init__(
            in_keys=[(g.name, "observation") for g in self.groups], out_keys=[(g.name, COVERAGE) for g in self.groups]
        )

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        for group in self.groups:
            cells = coverage_cells(tensordict_reset.get((group.name, "observation")), self.bins)
            previous = None if tensordict is None else tensordict.get((group.name, COVERAGE), None)
            if reset is not None and previous is not None:  # a partial reset: the others keep their memory
                cells = torch.where(reset.reshape(-1, *[1] * (cells.dim() - 1)), cells, previous)
            tensordict_reset.set((group.name, COVERAGE), cells)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for group in self.groups:
            cells = coverage_cells(next_tensordict.get((group.name, "observation")), self.bins)
            next_tensordict.set((group.name, COVERAGE), tensordict.get((group.name, COVERAGE)) | cells)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Any) -> Any:
        from torchrl.data import Binary

        for group in self.groups:
            spec = observation_spec[(group.name, "observation")]
            size = coverage_size(spec.shape[-1], self.bins)
            observation_spec[(group.name, COVERAGE)] = Binary(
                n=size, shape=(*spec.shape[:-1], size), dtype=torch.bool, device=spec.device
            )
        return observation_spec


class _Featurised(nn.Module):
    def __init__(self, features: ObservationFeatures, network: nn.Module) -> None:
        super().__init__()
        self.features, self.network = features, network

    def forward(self, observation: torch.Tensor, *extra: torch.Tensor) -> torch.Tensor:
        return self.network(self.features(observation, *extra))


def featurised_in_keys(group: Group, features: ObservationFeatures) -> list:
    """The keys a featurised module reads, in ``ObservationFeatures.forward``'s order."""
    return [
        (group.name, "observation"),
        *([STEP_COUNT] if features.time_horizon else []),
        *([(group.name, COVERAGE)] if features.coverage_bins else []),
    ]


def categorical_actor(
    group: Group, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None
) -> ProbabilisticActor:
    """A categorical policy over the group's actions: logits from an MLP of the (transformed) observation; samples
    ``(group, "action")`` with its ``(group, "action_log_prob")``."""
    from tensordict.nn import TensorDictModule

    features = features or ObservationFeatures(group.observation_size)
    logits = TensorDictModule(
        _Featurised(features, mlp(features.out_features, group.n_actions, hidden_sizes)),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "logits")],
    )
    return ProbabilisticActor(
        logits,
        in_keys={"logits": (group.name, "logits")},
        out_keys=[(group.name, "action")],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=(group.name, "action_log_prob"),
    )


def value_critic(
    group: Group, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None
) -> ValueOperator:
    """A state-value critic of the group's (transformed) observation, writing ``(group, "state_value")``."""
    features = features or ObservationFeatures(group.observation_size)
    return ValueOperator(
        _Featurised(features, mlp(features.out_features, 1, hidden_sizes)),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "state_value")],
    )


def recurrent_state_key(group: Group) -> str:
    """Root key of a group's recurrent state, ``(envs, agents, size)``: the state *entering* each step, written by
    the policy into ``("next", key)`` and carried to the next step by the collector (and by ``ModulePolicy``)."""
    return f"{group.name}_recurrent_state"


class RecurrentMemory(nn.Module):
    """A group's memory over the episode's steps: features -> Linear + tanh -> ``nn.GRUCell``.

    ``forward(observation, *extra, state, is_init)`` returns the memory after the step twice (as the module's output
    and as the state entering the next step). One step, as collected and evaluated: ``observation`` is ``(envs,
    agents, size)``, ``is_init`` ``(envs, 1)``. A sequence, as trained: ``(envs, time, agents, size)`` and ``(envs,
    time, 1)``; the GRU starts from the state stored at the sequence's first step and is reset wherever ``is_init``
    is set, so back-propagation runs through the collected steps (truncated at the sequence's start, as CleanRL's
    recurrent PPO and R2D2's stored state). torchrl's ``GRUModule`` takes the last batch dimension as time, and a
    group's data has the agents there, hence a cell and a loop here. ``advance`` takes one step from given states
    without a reset: the memory of an n-step transition's next observation."""

    def __init__(self, features: ObservationFeatures, width: int, recurrent_size: int) -> None:
        super().__init__()
        self.features = features
        self.encoder = nn.Sequential(nn.Linear(features.out_features, width), nn.Tanh())
        self.cell = nn.GRUCell(width, recurrent_size)

    def forward(self, observation: torch.Tensor, *rest: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        *extra, state, is_init = rest
        x = self.encoder(self.features(observation, *extra))
        if is_init.dim() == 2:  # one step
            h = self._step(x, state, is_init)
            return h, h
        h, outputs = state[:, 0], []
        for t in range(x.shape[1]):
            h = self._step(x[:, t], h, is_init[:, t])
            outputs.append(h)
        hidden = torch.stack(outputs, 1)
        return hidden, hidden

    def advance(self, observation: torch.Tensor, *rest: torch.Tensor) -> torch.Tensor:
        *extra, state = rest
        return self._cell(self.encoder(self.features(observation, *extra)), state)

    def _step(self, x: torch.Tensor, h: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        return self._cell(x, torch.where(is_init.unsqueeze(-1), torch.zeros_like(h), h))

    def _cell(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        return self.cell(x.reshape(-1, x.shape[-1]), h.reshape(-1, h.shape[-1])).view(*x.shape[:-1], -1)


class _RecurrentLogits(RecurrentMemory):
    """``RecurrentMemory`` (after the first hidden layer) -> MLP -> logits, and the state entering the next step."""

    def __init__(
        self, features: ObservationFeatures, hidden_sizes: Sequence[int], recurrent_size: int, n_actions: int
    ) -> None:
        super().__init__(features, hidden_sizes[0] if hidden_sizes else recurrent_size, recurrent_size)
        self.head = mlp(recurrent_size, n_actions, hidden_sizes[1:])

    def forward(self, observation: torch.Tensor, *rest: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hidden, state = super().forward(observation, *rest)
        return self.head(hidden), state


def recurrent_categorical_actor(
    group: Group, hidden_sizes: Sequence[int], features: ObservationFeatures, recurrent_size: int
) -> ProbabilisticActor:
    """``categorical_actor`` with memory: a GRU of ``recurrent_size`` units after the first hidden layer. The env
    must carry the state (``with_recurrent_state``); a batch trains as sequences ``(envs, time)``."""
    from tensordict.nn import TensorDictModule

    key = recurrent_state_key(group)
    logits = TensorDictModule(
        _RecurrentLogits(features, hidden_sizes, recurrent_size, group.n_actions),
        in_keys=[*featurised_in_keys(group, features), key, IS_INIT],
        out_keys=[(group.name, "logits"), ("next", key)],
    )
    return ProbabilisticActor(
        logits,
        in_keys={"logits": (group.name, "logits")},
        out_keys=[(group.name, "action")],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=(group.name, "action_log_prob"),
    )


def with_recurrent_state(env: EnvBase, groups: Sequence[Group], recurrent_size: int) -> EnvBase:
    """The env with torchrl's ``InitTracker`` (``is_init``) and a ``TensorDictPrimer`` that gives every group's
    recurrent state (zeros at each reset) a spec, so that the collector carries it from step to step."""
    primers = {recurrent_state_key(g): Unbounded(shape=(g.n_agents, recurrent_size)) for g in groups}
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(InitTracker())
    env.append_transform(TensorDictPrimer(primers, expand_specs=True))
    return env


def q_network(group: Group, hidden_sizes: Sequence[int], features: ObservationFeatures | None = None) -> Any:
    """One value per action of the group's (transformed) observation, written to ``(group, "action_value")``: the
    action-value twin of ``value_critic`` (SAC's Q-networks)."""
    from tensordict.nn import TensorDictModule

    features = features or ObservationFeatures(group.observation_size)
    return TensorDictModule(
        _Featurised(features, mlp(features.out_features, group.n_actions, hidden_sizes, activation=nn.ReLU)),
        in_keys=featurised_in_keys(group, features),
        out_keys=[(group.name, "action_value")],
    )


def group_keys(group: Group, **keys: str) -> dict[str, tuple[str, str]]:
    """The keys a torchrl loss reads for one agent group: reward, action, done, terminated under the group's name,
    plus ``keys`` (``value="state_value"`` -> ``value=(group, "state_value")``)."""
    names = {"reward": "reward", "action": "action", "done": "done", "terminated": "terminated", **keys}
    return {key: (group.name, name) for key, name in names.items()}


def estimate_advantages(batch: TensorDictBase, losses: Sequence[nn.Module]) -> None:
    """Write each group's advantage and value target into ``batch`` with its loss's value estimator (GAE, TD(1),
    ...), without gradients: the first step of every on-policy update (PPO, A2C, PG)."""
    with torch.no_grad():
        for loss in losses:
            loss.value_estimator(
                batch,
                params=getattr(loss, "critic_network_params", None),
                target_params=getattr(loss, "target_critic_network_params", None),
            )


def vtrace(
    log_pi: torch.Tensor,
    log_mu: torch.Tensor,
    value: torch.Tensor,
    next_value: torch.Tensor,
    reward: torch.Tensor,
    done: torch.Tensor,
    terminated: torch.Tensor,
    gamma: float,
    rho_clip: float = 1.0,
    c_clip: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """V-trace (Espeholt et al. 2018, eq. 1 and sec. 4.2) on tensors shaped ``(envs, time, *agents, 1)``: the
    policy-gradient advantages ``rho_t (r_t + gamma v_{t+1} - V(x_t))`` and the value targets ``v_t``, with
    ``rho_t = min(rho_clip, pi(a_t|x_t) / mu(a_t|x_t))`` and ``c_t = min(c_clip, pi / mu)``, from ``log_pi``, the
    *taken* action's log-probability under the learner's current policy, and ``log_mu``, the behaviour policy's.

    The recursion is torchrl's ``vtrace_advantage_estimate`` (its ``log_pi`` is the target policy's, ``log_mu`` the
    behaviour's, whatever its docstring says); this only moves time next to the feature dimension, where it expects
    it. At a ``done`` step the recursion stops (``gamma * (1 - done)``), and ``v_{t+1}`` is the step's own next value:
    a truncation inside a batch bootstraps from the truncated episode's last observation, never from the next
    episode's first (torchrl's issue 4209); a termination does not bootstrap at all."""
    from torchrl.objectives.value.functional import vtrace_advantage_estimate

    def timed(x: torch.Tensor) -> torch.Tensor:  # (envs, time, *agents, 1) -> (envs, *agents, time, 1)
        return x.movedim(1, -2)

    advantage, target = vtrace_advantage_estimate(
        gamma,
        timed(log_pi),
        timed(log_mu),
        timed(value),
        timed(next_value),
        timed(reward),
        timed(done),
        timed(terminated),
        rho_thresh=rho_clip,
        c_thresh=c_clip,
    )
    return advantage.movedim(-2, 1), target.movedim(-2, 1)


def vtrace_advantages(
    batch: TensorDictBase, losses: Sequence[nn.Module], groups: Sequence[Group], gamma: float
) -> dict[str, torch.Tensor]:
    """Write each group's V-trace advantage and value target into a collected ``batch`` ``(envs, time)``, for the
    actor-critic ``losses`` (``A2CLoss``, ``ClipPPOLoss``) built on ``categorical_actor`` and ``value_critic``,
    without gradients. log pi is the taken action's log-probability under the loss's actor as it is now (the
    learner's weights), log mu the one the collecting actor stored in ``(group, "action_log_prob")``. (torchrl's
    ``VTrace`` estimator cannot be used: its log pi is that of a fresh sample or of the policy's mode, not of the
    action taken, so with a categorical policy every rho it computes is clipped to 1.) Returns each group's
    unclipped importance ratio ``pi / mu``, for tests and diagnostics."""
    ratios = {}
    with torch.no_grad():
        for group, loss in zip(groups, losses):
            name, actor, critic = group.name, loss.actor_network, loss.critic_network
            action = batch.get((name, "action"))
            log_pi = actor.get_dist(batch.select(*actor.in_keys).clone(False)).log_prob(action).unsqueeze(-1)
            log_mu = batch.get((name, "action_log_prob")).reshape(log_pi.shape)
            value = critic(batch.select(*critic.in_keys).clone(False)).get((name, "state_value"))
            next_value = critic(batch.get("next").select(*critic.in_keys).clone(False)).get((name, "state_value"))
            reward = batch.get(("next", name, "reward"))
            done, terminated = (batch.get(("next", name, key)).reshape(reward.shape) for key in ("done", "terminated"))
            advantage, target = vtrace(log_pi, log_mu, value, next_value, reward, done, terminated, gamma)
            batch.set((name, "advantage"), advantage)
            batch.set((name, "value_target"), target)
            ratios[name] = (log_pi - log_mu).exp()
    return ratios


def lagged_advantages(
    batch: TensorDictBase, losses: Sequence[nn.Module], groups: Sequence[Group], gamma: float, use_vtrace: bool
) -> None:
    """Advantages and value targets of a batch that actor processes collected with older weights (IMPALA, APPO):
    V-trace against the collecting policy's log-probabilities (``vtrace_advantages``), or, with ``use_vtrace`` off
    (Table 2 draws it), each loss's own estimator (GAE) as if the batch were on-policy."""
    if use_vtrace:
        vtrace_advantages(batch, losses, groups, gamma)
    else:
        estimate_advantages(batch, losses)


ACTOR_CRITIC_TERMS = ("loss_objective", "loss_critic", "loss_entropy")
"""The terms of torchrl's actor-critic losses (``ClipPPOLoss``, ``A2CLoss``) that an update adds up."""


def actor_critic_keys(group: Group) -> dict[str, tuple[str, str]]:
    """``group_keys`` for an actor-critic loss built on ``categorical_actor`` and ``value_critic``: the sampled
    action's log-probability, the state value, and the advantage and value target ``estimate_advantages`` writes."""
    return group_keys(
        group,
        sample_log_prob="action_log_prob",
        value="state_value",
        advantage="advantage",
        value_target="value_target",
    )


def summed_loss(losses: Sequence[nn.Module], batch: TensorDictBase, terms: Sequence[str] = ACTOR_CRITIC_TERMS) -> Any:
    """Every group's loss on ``batch``, its ``terms`` added up in order: what one gradient step minimises."""
    total = 0.0
    for loss in losses:
        out = loss(batch)
        for term in terms:
            total = total + out[term]
    return total


def gradient_step(
    optimizer: torch.optim.Optimizer, loss: torch.Tensor, parameters: Sequence[torch.Tensor], max_grad_norm: float
) -> None:
    """One update: zero the gradients, back-propagate ``loss``, clip the global norm, step."""
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(parameters, max_grad_norm)
    optimizer.step()


class CheckpointSelection:
    """Early stopping on held-out episodes, for the policy a run hands over (off when ``count`` is 0).

    At ``count`` evenly spaced points of the last ``window`` of a run's budget, the last at its end, the learner's
    current policy is evaluated on ``episodes`` seeded episodes that are not the suite's (their seed comes from the
    run's seed and this purpose, as the suite's evaluation and checkpoint seeds come from the case's), and
    ``finish`` loads the weights of the one with the shortest mean episode length: the run hands over the best of
    its late checkpoints instead of whichever one its last update left. It pays only where late checkpoints differ
    by more than the held-out episodes' noise; for ``dqn`` on ``sar-v0`` they do not, and selecting made the final
    policy 0.6 steps worse over 5 seeds (``docs/learning-curves/README.md``, "How noisy one checkpoint is"). The
    held-out episodes are not training: they are counted in ``steps`` and listed in ``history``, not in the run's
    budget. A pruned run selects nothing."""

    def __init__(self, scenario: Any, count: int, episodes: int, window: float, *, what: str) -> None:
        if count < 0 or (count and episodes < 1) or not 0 < window <= 1:
            raise ValueError(
                f"{what}: select_checkpoints must be >= 0, select_episodes >= 1 and select_window in (0, 1] "
                f"(got {count}, {episodes}, {window})"
            )
        self.scenario, self.count, self.episodes, self.window = scenario, int(count), int(episodes), float(window)
        self.history: list[dict[str, float]] = []
        self.steps = 0
        self.chosen: int | None = None
        """The index in ``history`` of the checkpoint whose weights are kept."""
        self._best_state: dict[str, torch.Tensor] = {}

    def after_batch(self, run: TrainingRun, policy: Callable[[], Any]) -> None:
        """Evaluate the current policy if the run has reached the next selection point (the last is ``finish``'s)."""
        done = len(self.history)
        if self.count and done < self.count - 1 and not run.pruned:
            if run.progress >= 1 - self.window + self.window * (done + 1) / self.count:
                self._evaluate(run, policy())

    def finish(self, run: TrainingRun, policy: Callable[[], Any]) -> None:
        """Evaluate the final policy, then load the best weights seen into it (and so into the learner's module)."""
        if not self.count or run.pruned:
            return
        final = policy()
        self._evaluate(run, final)
        final.load_state_dict(self._best_state)

    def _evaluate(self, run: TrainingRun, policy: Any) -> None:
        from .case import stable_seed
        from .evaluation import evaluate

        result = evaluate(policy, self.scenario, self.episodes, stable_seed(run.seed, "checkpoint selection"))
        length = result.summary()["mean_episode_length"]
        self.steps += sum(result.lengths)
        self.history.append({"steps": run.steps_done, "episodes": run.episodes_done, "length": length})
        if self.chosen is None or length < self.history[self.chosen]["length"]:
            self.chosen = len(self.history) - 1
            self._best_state = {key: value.detach().clone() for key, value in policy.state_dict().items()}


EXPLORATION_SHARE = 0.5
"""The share of a run's length in steps by which every epsilon schedule has finished annealing."""


def annealing_frames(epsilon_timesteps: int, run: TrainingRun, episode_limit: int | None) -> int:
    """Frames over which an epsilon schedule anneals: Table 2's "epsilon time-steps", capped at
    ``EXPLORATION_SHARE`` of the run's length in steps (its step budget, or, for a budget in episodes, the most steps
    that many episodes take one after another: episodes x the scenario's episode limit; the shorter where it has
    both), so that a trial shorter than its annealing (``paper``'s 200 episodes of ``sar-v0`` are at most 14,000
    steps) still ends exploiting, at every budget. Uncapped only for a budget in episodes on a scenario that
    declares no episode limit."""
    episodes = run.episodes * episode_limit if run.episodes is not None and episode_limit else None
    lengths = [n for n in (run.steps, episodes) if n is not None]
    return min(epsilon_timesteps, max(int(min(lengths) * EXPLORATION_SHARE), 1)) if lengths else epsilon_timesteps


def anneal_learning_rate(optimizer: torch.optim.Optimizer, initial: float, run: TrainingRun) -> None:
    """Set every parameter group's step size to ``initial`` times the budget still to spend (``1 - run.progress``):
    linear annealing to zero over the run, as CleanRL's PPO does by default (``anneal_lr``). Call it before each
    batch's updates; a trial pruned early stops at whatever step size it had reached."""
    for group in optimizer.param_groups:
        group["lr"] = initial * max(1.0 - run.progress, 0.0)


def with_step_count(env: EnvBase, needed: bool = True) -> EnvBase:
    """The env with torchrl's ``StepCounter`` (``step_count``: steps since reset) when the time feature ``needed``
    it; otherwise the env itself (the transform costs a few percent of a fast learner's throughput)."""
    return TransformedEnv(env, StepCounter()) if needed else env


def with_coverage(env: EnvBase, bins: int) -> EnvBase:
    """The env with the learner's ``CoverageMemory`` over a ``bins`` x ``bins`` grid (``bins`` 0: the env itself)."""
    if not bins:
        return env
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(CoverageMemory(groups_of(env), bins))
    return env


def training_env(scenario: Any, num_envs: int, step_count: bool, coverage_bins: int = 0) -> EnvBase:
    """The scenario's batched face with ``num_envs`` environments, with ``StepCounter`` when the time feature needs
    it and the coverage memory when ``coverage_bins``: a module-level function, so
    ``functools.partial(training_env, ...)`` can build an actor process's env."""
    if coverage_bins and POSITIONS_TAG not in scenario.spec.tags:
        raise ValueError(
            f"coverage_memory and novelty_bonus read each agent's observation as (x, y, flag) triples, which scenario "
            f"{scenario.id!r} does not declare (a scenario that does has the tag {POSITIONS_TAG!r}, as sar-v0); set "
            "coverage_memory = 0 and novelty_bonus = 0 on it"
        )
    env = with_step_count(scenario.make_batched_env(num_envs=num_envs), needed=step_count)
    return with_coverage(env, coverage_bins)


def collect(
    env: EnvBase,
    module: TensorDictModuleBase,
    run: TrainingRun,
    *,
    frames_per_batch: int,
    groups: Sequence[Group],
    policy: Callable[[], Policy],
) -> Iterator[TensorDictBase]:
    """Batches of ``frames_per_batch`` environment steps collected by torchrl's ``Collector`` with ``module``, seeded
    with the run's seed, done keys copied into each group. After the caller has learnt from a batch (the body of its
    ``for`` loop), the batch's steps and finished episodes are reported to ``run`` with ``policy()``; the loop ends
    when the budget is spent or the trial was pruned, and the collector is shut down in every case."""
    collector = Collector(
        env, module, frames_per_batch=frames_per_batch, total_frames=-1, auto_register_policy_transforms=False
    )
    collector.set_seed(run.seed)
    try:
        for batch in collector:
            expand_done_keys(batch, groups)
            yield batch
            if run.collected(policy(), steps=batch.numel(), episodes=episodes_finished(batch)):
                return
    finally:
        collector.shutdown()


WALL_TIME = "wall_time"
"""Root key, in actor processes' data, of the monotonic clock (shared by all processes) when each step was taken."""
ACTOR = "actor"
"""Root key, in actor processes' data, of the index of the actor process that collected each step."""


class ActorStamps(Transform):
    """Writes, at every reset and step of an actor process's env, ``time.monotonic()`` into ``wall_time`` (so that a
    learner can tell when its actors collected each step of a batch) and the actor's index into ``actor`` (so that
    it can keep per-actor state across the batches of an asynchronous collection: ``NStepReturns``' unfinished
    transitions)."""

    def __init__(self, actor: int) -> None:
        super().__init__(in_keys=[], out_keys=[WALL_TIME, ACTOR])
        self.actor = int(actor)

    def _stamp(self, td: TensorDictBase) -> TensorDictBase:
        import time

        td.set(WALL_TIME, torch.full((*td.batch_size, 1), time.monotonic(), dtype=torch.float64))
        td.set(ACTOR, torch.full((*td.batch_size, 1), self.actor, dtype=torch.int64))
        return td

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._stamp(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._stamp(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Any) -> Any:
        for key, dtype in ((WALL_TIME, torch.float64), (ACTOR, torch.int64)):
            observation_spec[key] = Unbounded(shape=(*observation_spec.shape, 1), dtype=dtype)
        return observation_spec


def _clocked_env(make_env: Callable[[], EnvBase], actor: int = 0) -> EnvBase:
    env = make_env()
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    env.append_transform(ActorStamps(actor))
    return env


def actor_of(batch: TensorDictBase) -> int:
    """The actor process that collected a batch of ``collect_async`` (0 for a batch collected in this process)."""
    return int(batch.get(ACTOR).reshape(-1)[0]) if ACTOR in batch.keys() else 0


ASYNC_KEYS = (WALL_TIME, ("next", WALL_TIME), ACTOR, ("next", ACTOR))
"""The keys ``collect_async`` adds to every batch, for a learner to drop before it stores transitions."""


class AsyncCollection:
    """How far an asynchronous collection overlapped with learning: of the env steps the actors took (in the
    batches the learner received), how many they took while the learner was updating (``overlap`` 1: collection
    never waited for learning; 0: the two took turns), and the share of the wall time the learner was updating."""

    def __init__(self) -> None:
        self.updates: list[tuple[float, float]] = []
        self.steps = 0
        self.steps_during_updates = 0
        self.wall_seconds = 0.0

    def count(self, batch: TensorDictBase) -> None:
        """Count a batch's steps, and those taken during an update already finished (a batch arrives after every
        step in it was taken, so no later update can matter)."""
        import bisect

        stamps = batch.get(("next", WALL_TIME)).reshape(-1).tolist()
        starts = [a for a, _ in self.updates]
        self.steps += len(stamps)
        for t in stamps:
            i = bisect.bisect_right(starts, t) - 1
            self.steps_during_updates += i >= 0 and t <= self.updates[i][1]

    @property
    def overlap(self) -> float:
        return self.steps_during_updates / self.steps if self.steps else 0.0

    def summary(self) -> dict[str, float]:
        busy = sum(b - a for a, b in self.updates)
        return {
            "actor_steps": float(self.steps),
            "actor_steps_during_updates": float(self.steps_during_updates),
            "overlap": self.overlap,
            "learner_busy": busy / self.wall_seconds if self.wall_seconds else 0.0,
        }


def collect_async(
    make_env: Callable[[], EnvBase],
    module: TensorDictModuleBase,
    run: TrainingRun,
    *,
    actors: int,
    frames_per_batch: int,
    groups: Sequence[Group],
    policy: Callable[[], Policy],
    stats: list[AsyncCollection] | None = None,
) -> Iterator[TensorDictBase]:
    """``collect`` with the environments stepped by ``actors`` processes of their own (torchrl's
    ``MultiAsyncCollector``): each actor keeps collecting with the weights it last received while the learner learns
    from the batch it was given (the body of the caller's ``for`` loop); after that body the learner's weights are
    sent to the actors and the batch is reported to ``run``. ``make_env`` must be picklable (actors are spawned).
    The batches come in the order the actors finish them, so a run is not repeatable under a seed. ``stats``, if
    given, receives an ``AsyncCollection`` that measures how far collection and learning overlapped."""
    import functools
    import time

    measure = AsyncCollection()
    if stats is not None:
        stats.append(measure)
    collector = MultiAsyncCollector(
        [functools.partial(_clocked_env, make_env, actor=i) for i in range(actors)],
        module,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    collector.set_seed(run.seed)
    started = time.perf_counter()
    try:
        for batch in collector:
            expand_done_keys(batch, groups)
            measure.count(batch)
            update_started = time.monotonic()
            yield batch
            measure.updates.append((update_started, time.monotonic()))
            collector.update_policy_weights_()
            if run.collected(policy(), steps=batch.numel(), episodes=episodes_finished(batch)):
                return
    finally:
        measure.wall_seconds = time.perf_counter() - started
        collector.shutdown()


class NStepReturns:
    """n-step transitions that carry across batch boundaries: every transition gets its ``n`` steps unless its
    episode ended sooner. The last ``n - 1`` steps of each batch wait for the next batch of the same actor process
    (``actor_of``: a ``collect_async`` batch comes from one actor's environments) and are emitted with it, so after
    the first batch every batch of ``T`` steps per environment yields ``T`` transitions, the first ``n - 1`` of which
    are the previous batch's last steps. A transition is emitted ``n - 1`` steps late; nothing else changes (Ape-X's
    actors keep such a local buffer for the same reason). ``n = 1``: each batch as it came."""

    def __init__(self, groups: Sequence[Group], n: int, gamma: float) -> None:
        self.groups, self.n, self.gamma = list(groups), max(int(n), 1), float(gamma)
        self.pending: dict[int, TensorDictBase] = {}

    def __call__(self, batch: TensorDictBase, actor: int = 0) -> TensorDictBase | None:
        """The transitions ``batch`` completes, ``(envs, steps)``; None while fewer than ``n`` steps have come."""
        waiting = self.pending.pop(actor, None)
        joined = batch if waiting is None else torch.cat([waiting, batch], dim=1)
        keep = min(self.n - 1, joined.shape[1])
        if keep:
            self.pending[actor] = joined[:, joined.shape[1] - keep :]
        if keep == joined.shape[1]:
            return None
        return n_step_returns(joined, self.groups, self.n, self.gamma)[:, : joined.shape[1] - keep]


def n_step_returns(batch: TensorDictBase, groups: Sequence[Group], n: int, gamma: float) -> TensorDictBase:
    """n-step transitions of a collected batch ``(envs, time)``: for each step t, the rewards of steps t .. t+m-1
    discounted and summed into its ``("next", group, "reward")``, and its ``"next"`` entries (observation, done,
    terminated) those of step t+m-1, where m <= n stops at the episode's end or the batch's (``NStepReturns``
    carries the batch's last steps over to the next batch instead); ``(group,
    "steps_to_next_obs")`` = m, which torchrl's TD(0) estimator turns into ``gamma ** m``. (torchrl's ``MultiStep``
    handles a root-level reward only.) n = 1 returns the batch unchanged but for ``steps_to_next_obs``."""
    envs, horizon = batch.shape
    done = batch.get(("next", "done")).reshape(envs, horizon)
    times = torch.arange(horizon).expand(envs, horizon)
    last = times.clone()
    alive = torch.ones(envs, horizon, dtype=torch.bool)
    steps = torch.zeros(envs, horizon, dtype=torch.int64)
    rewards = {g.name: batch.get(("next", g.name, "reward")) for g in groups}
    returns = {name: torch.zeros_like(reward) for name, reward in rewards.items()}
    for k in range(max(int(n), 1)):
        index = (times + k).clamp(max=horizon - 1)
        valid = alive & (times + k < horizon)
        for name, reward in rewards.items():
            step_reward = reward.gather(1, index.view(envs, horizon, *[1] * (reward.dim() - 2)).expand_as(reward))
            mask = valid.view(envs, horizon, *[1] * (reward.dim() - 2))
            returns[name] += torch.where(mask, step_reward * gamma**k, 0.0)
        steps += valid
        last = torch.where(valid, index, last)
        alive = valid & ~done.gather(1, index)
    out = batch.clone(False)
    out.set("next", batch.get("next")[torch.arange(envs).unsqueeze(1), last])
    for group in groups:
        out.set(("next", group.name, "reward"), returns[group.name])
        shape = returns[group.name].shape
        out.set((group.name, "steps_to_next_obs"), steps.view(envs, horizon, *[1] * (len(shape) - 2)).expand(shape))
    return out


def expand_done_keys(batch: TensorDictBase, groups: Sequence[Group]) -> None:
    """Copy the team's ``done``/``terminated`` into each group, shaped like its reward, for torchrl's losses."""
    for group in groups:
        shape = batch.get(("next", group.name, "reward")).shape
        for key in ("done", "terminated"):
            batch.set(("next", group.name, key), batch.get(("next", key)).unsqueeze(-1).expand(shape))


def episodes_finished(batch: TensorDictBase) -> int:
    """Episodes that ended in a collected batch."""
    return int(batch.get(("next", "done")).sum())


class ModulePolicy:
    """A ``pytest_marl.api.Policy`` around a torchrl module that maps group observations to group actions.

    ``mode`` says how it acts: ``greedy`` (the most likely action), ``sampled`` (from the policy's distribution,
    drawn from torch's global generator, which ``evaluation.play`` seeds, so evaluations replay exactly), or
    ``epsilon-greedy <e>``: a uniformly random action with probability e, else the greedy one. It counts the steps
    since ``reset`` itself, for a module that reads ``step_count``, with ``recurrent_size`` carries a recurrent
    module's state (``recurrent_state_key``) from each step to the next, zeros after ``reset``, and with
    ``coverage_bins`` keeps the coverage memory (``CoverageMemory``) the module was trained with."""

    def __init__(
        self,
        module: TensorDictModuleBase,
        groups: Sequence[Group],
        deterministic: bool = True,
        epsilon: float = 0.0,
        recurrent_size: int = 0,
        coverage_bins: int = 0,
    ) -> None:
        self.module = module
        self.coverage_bins = int(coverage_bins)
        self.groups = list(groups)
        self.exploration = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
        self.epsilon = float(epsilon)
        self.mode = f"epsilon-greedy {self.epsilon:g}" if self.epsilon else "greedy" if deterministic else "sampled"
        self.recurrent_size = int(recurrent_size)
        self.reset(1)

    def reset(self, num_envs: int) -> None:
        self.steps = torch.zeros(num_envs, 1, dtype=torch.int64)
        self.state = {
            recurrent_state_key(g): torch.zeros(num_envs, g.n_agents, self.recurrent_size)
            for g in (self.groups if self.recurrent_size else ())
        }
        self.coverage: dict[str, torch.Tensor] = {}

    def act(self, observations: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        batch = next(iter(observations.values())).shape[0]
        if self.steps.shape[0] != batch:
            self.reset(batch)
        td = TensorDict({(g.name, "observation"): observations[g.name] for g in self.groups}, batch_size=[batch])
        td.set(STEP_COUNT, self.steps.clone())
        if self.recurrent_size:
            td.set(IS_INIT, self.steps == 0)
            td.update(self.state)
        if self.coverage_bins:
            for g in self.groups:
                cells = coverage_cells(observations[g.name], self.coverage_bins)
                first = (self.steps == 0).reshape(-1, *[1] * (cells.dim() - 1))
                self.coverage[g.name] = torch.where(first, cells, self.coverage.get(g.name, cells) | cells)
                td.set((g.name, COVERAGE), self.coverage[g.name])
        with torch.no_grad(), set_exploration_type(self.exploration):
            td = self.module(td)
        self.steps += 1
        self.state = {key: td.get(("next", key)) for key in self.state}
        actions = {g.name: td.get((g.name, "action")) for g in self.groups}
        if self.epsilon:
            for g in self.groups:
                greedy = actions[g.name]
                explore = torch.rand(greedy.shape) < self.epsilon
                actions[g.name] = torch.where(explore, torch.randint(g.n_actions, greedy.shape), greedy)
        return actions

    def greedy(self) -> ModulePolicy:
        """The same module and memories, acting by its most likely action (no sampling, no epsilon)."""
        return ModulePolicy(
            self.module,
            self.groups,
            deterministic=True,
            recurrent_size=self.recurrent_size,
            coverage_bins=self.coverage_bins,
        )

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The weights, as the suite attaches them to the case log (``torch.save``; load with weights_only=True)."""
        return self.module.state_dict()

    def load_state_dict(self, state_dict: Mapping[str, torch.Tensor]) -> None:
        self.module.load_state_dict(state_dict)


def td_error_magnitude(td_error: torch.Tensor) -> torch.Tensor:
    """|delta| from the squared TD error that torchrl's ``DQNLoss`` stores in ``td_error``."""
    return td_error.clamp_min(0).sqrt()


def build_config(config_class: type, hyperparameters: Mapping[str, Any], algorithm: str) -> Any:
    """``config_class(**hyperparameters)``, naming any key that is not one of its fields."""
    known = {f.name for f in dataclasses.fields(config_class)}
    unknown = sorted(set(hyperparameters) - known)
    if unknown:
        raise ValueError(
            f"unknown hyperparameter(s) {', '.join(unknown)} for {algorithm}: valid ones are {', '.join(sorted(known))}"
        )
    return config_class(**hyperparameters)


class ProportionalPrioritizedSampler(Sampler):
    """Proportional prioritized replay (Schaul et al., 2016) for torchrl replay buffers, in plain torch.

    torchrl's own ``PrioritizedSampler`` needs its compiled segment trees, and the ``_torchrl`` extension of the
    torchrl wheels does not load beside the CPU build of torch 2.13 (undefined symbol): this sampler keeps the
    priorities in a tensor and draws with ``torch.multinomial``, O(size) per batch, which at replay sizes up to
    1e5 costs well under a millisecond. Same contract as torchrl's: new transitions get the largest priority seen,
    ``update_priority(index, |delta|)`` sets ``(|delta| + eps) ** alpha``, samples carry ``priority_weight`` =
    (p_i / p_min) ** -beta. torchrl's ``DQNLoss`` writes the *squared* TD error into ``td_error``: pass its square
    root (``td_error_magnitude``), or priorities come out as |delta| ** (2 alpha).
    """

    def __init__(self, max_size: int, alpha: float, beta: float, eps: float = 1e-8) -> None:
        self.priorities = torch.zeros(max_size, dtype=torch.float64)
        self.alpha, self.beta, self.eps = alpha, beta, eps
        self.max_priority = 1.0

    def sample(self, storage: Any, batch_size: int) -> tuple[torch.Tensor, dict]:
        size = len(storage)
        if size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        weights = self.priorities[:size]
        index = torch.multinomial(weights, batch_size, replacement=True, generator=self._rng)
        chosen = weights[index]
        return index, {"priority_weight": (chosen / weights.min()).pow(-self.beta).float()}

    def extend(self, index: torch.Tensor) -> None:
        self.priorities[torch.as_tensor(index).reshape(-1)] = self.max_priority**self.alpha

    def add(self, index: int) -> None:
        self.extend(torch.as_tensor([index]))

    @torch.no_grad()
    def update_priority(self, index: Any, priority: Any, *, storage: Any = None) -> None:
        priority = torch.as_tensor(priority, dtype=torch.float64).reshape(-1).abs() + self.eps
        self.max_priority = max(self.max_priority, float(priority.max()))
        self.priorities[torch.as_tensor(index).reshape(-1)] = priority**self.alpha

    def state_dict(self) -> dict[str, Any]:
        return {"priorities": self.priorities.clone(), "max_priority": self.max_priority}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.priorities.copy_(state_dict["priorities"])
        self.max_priority = state_dict["max_priority"]

    def _empty(self) -> None:
        self.priorities.zero_()
        self.max_priority = 1.0

    def dumps(self, path: Any) -> None:
        raise NotImplementedError("ProportionalPrioritizedSampler is not saved to disk")

    def loads(self, path: Any) -> None:
        raise NotImplementedError("ProportionalPrioritizedSampler is not loaded from disk")
