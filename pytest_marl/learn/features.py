"""What a learner's networks read besides the raw observation: the learner-side observation transforms
(binned one-hot features, elapsed time: ``ObservationFeatures``), the scenario facts they need (``observation_layout``,
``episode_limit_of``), and the team's memory of the cells it occupied (``CoverageMemory``, ``with_novelty_bonus``),
kept by the training env and by ``ModulePolicy`` alike.

It must not know the networks that read the features, nor any algorithm; what it knows of a scenario is what the
scenario declares (its ``positions`` tag, its episode limit), never sar-v0's layout by assumption.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs import (
    EnvBase,
    Transform,
)

from ..core.groups import Group

STEP_COUNT = "step_count"
"""Root key of the steps since the episode's reset (torchrl's ``StepCounter``; ``ModulePolicy`` keeps its own)."""


IS_INIT = "is_init"
"""Root key that torchrl's ``InitTracker`` sets on an episode's first step (a recurrent policy forgets there)."""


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
      table over one-hot positions that the network has to learn cell by cell;
    - ``search_size > 0``: the team's search memory (``pytest_marl.learn.search``: the uncleared cells and open
      cues around the agent, the unsearched share of each region, the nearest cue and uncleared cell) is appended.

    ``forward(observation, step_count=..., coverage=..., search=...)`` takes the extra inputs by name
    (``featurised_in_keys`` maps each to its tensordict key): the step count where ``time_horizon``, the coverage
    where ``coverage_bins``, the search features where ``search_size``.
    """

    def __init__(
        self,
        observation_size: int,
        bins: int = 0,
        time_horizon: int = 0,
        coverage_bins: int = 0,
        relative: bool = False,
        search_size: int = 0,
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
        self.search_size = int(search_size)
        self.out_features = observation_size * (self.bins or 1) + (1 if self.time_horizon else 0) + self.search_size
        if self.coverage_bins:
            self.out_features += coverage_size(observation_size, self.coverage_bins)
        if self.relative:
            if observation_size % 3:
                raise ValueError(
                    f"relative positions need observations of (x, y, flag) per agent, as sar-v0's; got "
                    f"{observation_size} entries, not a multiple of 3: set relative_positions = False"
                )
            self.out_features += 4 * (observation_size // 3 - 1)

    def forward(
        self,
        observation: torch.Tensor,
        step_count: torch.Tensor | None = None,
        coverage: torch.Tensor | None = None,
        search: torch.Tensor | None = None,
    ) -> torch.Tensor:
        for name, value, needed in (
            ("step_count", step_count, self.time_horizon),
            ("coverage", coverage, self.coverage_bins),
            ("search", search, self.search_size),
        ):
            if needed and value is None:
                raise TypeError(
                    f"ObservationFeatures with {name} switched on needs {name}= (featurised_in_keys names it)"
                )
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
        if self.search_size:
            features = torch.cat((features, search.to(observation.dtype)), -1)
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

    from ..core.groups import agent_names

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
    layout: ObservationLayout, group: Group, *, bins: int, time_feature: bool, **options: Any
) -> ObservationFeatures:
    """A group's ``ObservationFeatures`` with the scenario's own measures: ``bins`` one-hot bins per entry scaled by
    the group's observation bounds (off where they are unbounded), and with ``time_feature`` the elapsed time over
    the scenario's episode limit (off where it declares none). ``options``: ``coverage_bins``, ``relative``,
    ``search_size``."""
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
    batch: TensorDictBase, groups: Sequence[Group], *, bonus: float, coverage_memory: int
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
