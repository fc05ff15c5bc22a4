"""Scenarios that break one promise each, for ``test_testing.py``: every conformance check must catch its own.

Each is ``sar-v0``'s PettingZoo face with one defect (a subclass of ``SARParallelEnv``), registered by the test
module as ``ScenarioSpec(parallel_env="broken_scenarios:make_...", ...)``; this folder is put on ``sys.path`` by the
test module (``tests`` is not a package). ``CountdownEnv`` is the opposite: a user's own minimal, correct
``ParallelEnv`` with no batched face and no strategies.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pytest_marl_scenarios.sar.parallel_env import SARParallelEnv
from pytest_marl_scenarios.sar.params import SARParams


class DoubledRewards(SARParallelEnv):
    """Pays twice the batched face's reward: the faces disagree."""

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        return observations, {a: 2 * r for a, r in rewards.items()}, terminations, truncations, infos


class IgnoresSeed(SARParallelEnv):
    """Places its targets from its construction-time entropy whatever the seed: the same seed, another episode."""

    def reset(self, seed=None, options=None):
        return super().reset(seed=None, options=options)


class NeverTruncates(SARParallelEnv):
    """Keeps playing past L_e: no truncation, the agents stay."""

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        if any(truncations.values()):
            truncations = dict.fromkeys(truncations, False)
            self.agents = list(self.possible_agents)
        return observations, rewards, terminations, truncations, infos


class NegativeReward(SARParallelEnv):
    """Charges 1 per step: an episode's team reward falls below the declared lower bound 0."""

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        return observations, {a: r - 1.0 for a, r in rewards.items()}, terminations, truncations, infos


class UnequalRewards(SARParallelEnv):
    """Declared a team reward, but the UAV_HR agents get nothing."""

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        rewards = {a: (0.0 if a.startswith("hr") else r + 1.0) for a, r in rewards.items()}
        return observations, rewards, terminations, truncations, infos


class LateTermination(SARParallelEnv):
    """Reports the termination one step after the last target was verified."""

    def reset(self, seed=None, options=None):
        self._delayed = False
        return super().reset(seed=seed, options=options)

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = super().step(actions)
        if any(terminations.values()) and not self._delayed:
            self._delayed = True
            terminations = dict.fromkeys(terminations, False)
            self.agents = list(self.possible_agents)
        return observations, rewards, terminations, truncations, infos


class Float64Observations(SARParallelEnv):
    """Observations as float64 although the observation spaces are float32 Boxes."""

    def _observations(self):
        return {a: o.astype(np.float64) for a, o in super()._observations().items()}


class CrashesAtStep3(SARParallelEnv):
    """Raises at its third step."""

    def step(self, actions):
        if self.t == 2:
            raise RuntimeError("boom")
        return super().step(actions)


def _factory(cls):
    def make(**params: Any) -> SARParallelEnv:
        return cls(SARParams.from_mapping(params))

    make.__name__ = f"make_{cls.__name__}"
    return make


make_doubled_rewards = _factory(DoubledRewards)
make_ignores_seed = _factory(IgnoresSeed)
make_never_truncates = _factory(NeverTruncates)
make_negative_reward = _factory(NegativeReward)
make_unequal_rewards = _factory(UnequalRewards)
make_late_termination = _factory(LateTermination)
make_float64_observations = _factory(Float64Observations)
make_crashes_at_step_3 = _factory(CrashesAtStep3)


class CountdownEnv(ParallelEnv):
    """A user's own two-agent scenario: each agent sees a seeded random bit and the time left, is paid 1 for
    pressing the button that matches its bit, and the episode is truncated after ``length`` steps."""

    metadata = {"name": "countdown_v0"}

    def __init__(self, length: int = 5) -> None:
        if not isinstance(length, int) or length < 1:
            raise ValueError(f"length must be an integer >= 1 (got {length!r})")
        self.length = length
        self.possible_agents = ["player_0", "player_1"]
        self.agents: list[str] = []
        self._observation_spaces = {a: spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Discrete(2) for a in self.possible_agents}
        self._rng = np.random.default_rng()
        self._bits: dict[str, int] = {}
        self.t = 0

    def observation_space(self, agent):
        return self._observation_spaces[agent]

    def action_space(self, agent):
        return self._action_spaces[agent]

    def _observe(self):
        left = 1.0 - self.t / self.length
        return {a: np.array([self._bits[a], left], dtype=np.float32) for a in self.agents}

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self.t = 0
        self._bits = {a: int(self._rng.integers(2)) for a in self.agents}
        return self._observe(), {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        rewards = {a: float(int(actions[a]) == self._bits[a]) for a in self.agents}
        self._bits = {a: int(self._rng.integers(2)) for a in self.agents}
        observations = self._observe()
        over = self.t >= self.length
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, over)
        infos = {a: {} for a in self.agents}
        if over:
            self.agents = []
        return observations, rewards, terminations, truncations, infos


def make_countdown(**params: Any) -> CountdownEnv:
    return CountdownEnv(**params)


class UnseededCountdown(CountdownEnv):
    """Draws its bits from fresh entropy whatever the seed."""

    def reset(self, seed=None, options=None):
        return super().reset(seed=None, options=options)


def make_unseeded_countdown(**params: Any) -> UnseededCountdown:
    return UnseededCountdown(**params)


class TwoTeamsCountdown(CountdownEnv):
    """A user's own competitive env of two teams, registered with nothing but this ``parallel_env``: a pursuer and
    an evader each see a seeded random bit; each step the evader is paid what the pursuer loses, 1 for pressing its
    own bit's button minus 1 for the pursuer pressing its own (zero-sum: the pursuer gets the negation). Against a
    random pursuer an evader that reads its bit earns 0.5 a step; a random one earns 0."""

    metadata = {"name": "two_teams_v0"}

    def __init__(self, length: int = 5) -> None:
        super().__init__(length)
        self.possible_agents = ["pursuer_0", "evader_0"]
        self._observation_spaces = {a: spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32) for a in self.possible_agents}
        self._action_spaces = {a: spaces.Discrete(2) for a in self.possible_agents}

    def step(self, actions):
        bits = dict(self._bits)
        observations, _, terminations, truncations, infos = super().step(actions)
        pressed = {agent: float(int(actions[agent]) == bits[agent]) for agent in ("pursuer_0", "evader_0")}
        evader = pressed["evader_0"] - pressed["pursuer_0"]
        return observations, {"pursuer_0": -evader, "evader_0": evader}, terminations, truncations, infos


def make_two_teams(**params: Any) -> TwoTeamsCountdown:
    return TwoTeamsCountdown(**params)
