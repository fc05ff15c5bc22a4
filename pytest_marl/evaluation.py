"""Evaluation of a policy on E seeded episodes, run side by side on the scenario's batched face.

Each of the E environments plays exactly one episode; an environment that is done is masked out until all are done.
An episode's reward is the team reward summed once per step (``ScenarioSpec.team_reward``), or the sum over all
agents when rewards are individual; its length is the number of steps until it terminated or was truncated; it is a
success when it terminated (for ``sar-v0``: every target verified) rather than being truncated.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import torch

from .api import Policy, Scenario

MAX_STEPS = 1_000_000
"""A guard against a scenario that never ends an episode."""


@dataclasses.dataclass(frozen=True)
class EvaluationResult:
    lengths: list[int]
    rewards: list[float]
    successes: list[bool]

    @property
    def episodes(self) -> int:
        return len(self.lengths)

    def summary(self) -> dict[str, float]:
        """Means with standard errors (sample standard deviation / sqrt(E)), as the paper's Table 3 reports them."""
        length_mean, length_se = mean_and_se(self.lengths)
        reward_mean, reward_se = mean_and_se(self.rewards)
        n = self.episodes
        success = sum(self.successes) / n
        return {
            "episodes": n,
            "mean_episode_length": length_mean,
            "mean_episode_length_se": length_se,
            "mean_episode_reward": reward_mean,
            "mean_episode_reward_se": reward_se,
            "success_rate": success,
            "success_rate_se": math.sqrt(success * (1 - success) / n),
        }


def mean_and_se(values: Sequence[float]) -> tuple[float, float]:
    n = len(values)
    if n == 0:
        return float("nan"), float("nan")
    mean = math.fsum(values) / n
    if n == 1:
        return mean, float("nan")
    variance = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(variance / n)


def evaluate(policy: Policy, scenario: Scenario, episodes: int, seed: int, device: str = "cpu") -> EvaluationResult:
    """Play ``episodes`` seeded episodes with ``policy``; same (seed, episodes) gives the same result on CPU."""
    if episodes < 1:
        raise ValueError(f"evaluation episodes must be >= 1 (got {episodes})")
    env = scenario.make_batched_env(num_envs=episodes, device=device)
    env.set_seed(seed)
    groups = [key for key in env.full_action_spec.keys() if isinstance(key, str)]
    reward_keys = list(env.reward_keys)
    td = env.reset()
    policy.reset(episodes)
    lengths = torch.zeros(episodes, dtype=torch.int64)
    rewards = torch.zeros(episodes, dtype=torch.float64)
    successes = torch.zeros(episodes, dtype=torch.bool)
    active = torch.ones(episodes, dtype=torch.bool)
    with torch.no_grad():
        for _ in range(MAX_STEPS):
            actions = policy.act({g: td.get((g, "observation")) for g in groups})
            for g in groups:
                td.set((g, "action"), actions[g])
            td = env.step(td).get("next")
            if scenario.spec.team_reward:
                step_reward = td.get(reward_keys[0]).reshape(episodes, -1)[:, 0]
            else:
                step_reward = sum(td.get(k).reshape(episodes, -1).sum(1) for k in reward_keys)
            rewards += torch.where(active, step_reward.double(), 0.0)
            lengths += active
            successes |= active & td.get("terminated").reshape(episodes)
            active &= ~td.get("done").reshape(episodes)
            if not active.any():
                break
        else:
            raise RuntimeError(f"scenario {scenario.id!r} did not end its episodes within {MAX_STEPS} steps")
    return EvaluationResult(lengths.tolist(), rewards.tolist(), successes.tolist())
