"""How a team searches ``sar-v0``: the cue-and-verify measures that tell a team that cooperates from one that does not.

The mean episode length says how well a policy does, not how. On this scenario the paper's intended division of
labour is that the wide UAV_LR screens the map and the narrow UAV_HR verifies what it cues: the uniform sweep
(``algorithms/sweep.py``) cues in about half its episodes and verifies 94% of its cues. ``search_behaviour`` plays a
policy on seeded episodes (``pytest_marl.evaluation.play``, the evaluation's own loop, so the episodes are the ones an
evaluation with the same seed scores) and reports:

- ``cue_rate``: the share of episodes in which a UAV_LR's flag went up (an unverified target in its view) before the
  episode's last step, a cue the UAV_HR could act on;
- ``success_after_cue``: of those episodes, the share that ended with every target verified;
- ``success_without_cue``: the share of all episodes verified without such a cue (a UAV_HR that found it alone);
- ``cue_to_verification``: the mean steps from the first cue to the episode's end, over the cued successes;
- ``cells``: per agent type, the mean number of distinct cells one agent occupied in an episode (its start included).

It reads only what the policy is handed (the observations: each agent's own (x, y, flag) first) and what ``play``
yields, so it applies to any policy, learnt or scripted.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import torch

from pytest_marl.api import Policy, Scenario
from pytest_marl.evaluation import play

__all__ = ["SearchBehaviour", "search_behaviour"]


@dataclasses.dataclass(frozen=True)
class SearchBehaviour:
    """The measures of the module docstring over ``episodes`` seeded episodes."""

    episodes: int
    mean_episode_length: float
    """The same as ``evaluate``'s on the same (policy, seed, episodes): both play them with ``play``."""
    success_rate: float
    cue_rate: float
    success_after_cue: float
    success_without_cue: float
    cue_to_verification: float
    cells: dict[str, float]


class _Recorder:
    """A policy that hands every observation on to ``policy`` and keeps the latest: ``play`` shows the policy the
    reset observation, which its ``Step``s do not carry."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.last: Mapping[str, torch.Tensor] = {}

    def reset(self, num_envs: int) -> None:
        self.policy.reset(num_envs)

    def act(self, observations: Mapping[str, torch.Tensor]) -> Any:
        self.last = observations
        return self.policy.act(observations)


def _cells(observation: torch.Tensor, width: int, height: int) -> torch.Tensor:
    """(N, agents) cell index of each agent's own position in an observation ``(N, agents, 3 * n_agents)``."""
    x = (observation[..., 0] * max(width - 1, 1)).round().long()
    y = (observation[..., 1] * max(height - 1, 1)).round().long()
    return y * width + x


def search_behaviour(policy: Policy, scenario: Scenario, episodes: int = 1000, seed: int = 1) -> SearchBehaviour:
    """Play ``episodes`` seeded episodes of a ``sar``-family scenario with ``policy`` and measure how it searches."""
    if episodes < 1:
        raise ValueError(f"search_behaviour needs episodes >= 1 (got {episodes})")
    env = scenario.make_batched_env(num_envs=episodes)
    params = getattr(env, "params", None)
    if params is None or not hasattr(params, "n_lr"):
        raise ValueError(f"search_behaviour measures sar-family scenarios (UAV_LR and UAV_HR); got {scenario.id!r}")
    width, height = params.grid_width, params.grid_height
    recorder = _Recorder(policy)
    length = torch.zeros(episodes, dtype=torch.int64)
    success = torch.zeros(episodes, dtype=torch.bool)
    first_cue = torch.full((episodes,), -1, dtype=torch.int64)
    visited = {
        g: torch.zeros(episodes, params.n_lr if g == "lr" else params.n_hr, width * height, dtype=torch.bool)
        for g in ("lr", "hr")
    }
    rows = torch.arange(episodes)
    first = True
    try:
        for step in play(recorder, env, seed, scenario.spec.team_reward, what=f"scenario {scenario.id!r}"):
            before = recorder.last
            active = step.active
            flag = before["lr"][..., 2].gt(0.5).any(1)  # a cue in the observation this step acted on
            first_cue = torch.where((first_cue < 0) & flag & active, length, first_cue)
            for g, cells in visited.items():
                # the reset observation once, then where each step took the agents
                for observation in ((before[g],) if first else ()) + (step.td.get((g, "observation")),):
                    index = _cells(observation, width, height)
                    for agent in range(index.shape[1]):
                        cells[rows[active], agent, index[active, agent]] = True
            first = False
            length += active
            success |= active & step.td.get("terminated").reshape(episodes)
    finally:
        env.close(raise_if_closed=False)
    cued = first_cue >= 0
    after = success & cued
    return SearchBehaviour(
        episodes=episodes,
        mean_episode_length=length.double().mean().item(),
        success_rate=success.float().mean().item(),
        cue_rate=cued.float().mean().item(),
        success_after_cue=after.sum().item() / max(int(cued.sum()), 1),
        success_without_cue=(success & ~cued).float().mean().item(),
        cue_to_verification=(length - first_cue)[after].float().mean().item() if after.any() else float("nan"),
        cells={g: cells.sum(-1).float().mean().item() for g, cells in visited.items()},
    )
