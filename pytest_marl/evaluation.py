"""Evaluation of a policy on E seeded episodes, run side by side on the scenario's batched face.

Each of the E environments plays exactly one episode; an environment that is done is masked out until all are done.
An episode's reward is the team reward summed once per step (``ScenarioSpec.team_reward``), or the sum over all
agents when rewards are individual; its length is the number of steps until it terminated or was truncated; it is a
success when it terminated (for ``sar-v0``: every target verified) rather than being truncated. A scenario with
``teams`` also gets each team's return, counted the same way within the team; its episode reward is then the sum
over the teams the learner plays (a team a fixed opponent plays is reported, not counted).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping
from typing import Any

import torch

from .api import Policy, Scenario
from .core.groups import agent_names, group_names, team_groups
from .core.metrics import GATED, team_metric
from .core.stats import mean_and_se

MAX_STEPS = 1_000_000
"""A guard against a scenario that never ends an episode."""


@dataclasses.dataclass(frozen=True)
class EvaluationResult:
    """What ``evaluate`` measured: per episode its length, reward and success (and, with ``detail``, each agent's
    reward and actions); ``summary()`` gives the means with standard errors."""

    lengths: list[int]
    rewards: list[float]
    successes: list[bool]
    agents: list[dict[str, dict[str, object]]] = dataclasses.field(default_factory=list)
    """Per episode, per agent (``lr_0``, ``hr_0``, ...): its summed ``reward`` and its ``actions`` histogram (for
    continuous actions, ``action_mean``: each entry's mean over the episode).
    Empty unless ``evaluate(..., detail=True)``."""
    teams: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    """Per declared team (``ScenarioSpec.teams``), its return in each episode; empty for a scenario without teams."""

    def __add__(self, other: EvaluationResult) -> EvaluationResult:
        """Pool two evaluations (for example of the same hyperparameters re-trained on several seeds)."""
        return EvaluationResult(
            self.lengths + other.lengths,
            self.rewards + other.rewards,
            self.successes + other.successes,
            self.agents + other.agents,
            {team: self.teams.get(team, []) + other.teams.get(team, []) for team in {**self.teams, **other.teams}},
        )

    @property
    def episodes(self) -> int:
        return len(self.lengths)

    def summary(self) -> dict[str, float]:
        """Means with standard errors (sample standard deviation / sqrt(E)), as the paper's Table 3 reports them."""
        n = self.episodes
        summary: dict[str, float] = {"episodes": n}
        for metric in GATED:  # each metric's per-episode values are the attribute named by its sample key
            summary[metric.name], summary[metric.se_key] = mean_and_se(getattr(self, metric.sample_key))
        success = summary["success_rate"]
        summary["success_rate_se"] = math.sqrt(success * (1 - success) / n)  # a proportion's standard error
        for team, returns in self.teams.items():
            metric = team_metric(team)
            summary[metric.name], summary[metric.se_key] = mean_and_se(returns)
        return summary


@dataclasses.dataclass(frozen=True)
class Step:
    """One step of ``play``: every environment stepped once, whether or not its episode was still running."""

    td: Any
    """The env's ``"next"`` tensordict after the step."""
    actions: Mapping[str, torch.Tensor]
    reward: torch.Tensor
    """(N,) the step's episode reward: the team reward once, or every agent's summed (with ``teams``: over the teams
    the learner plays)."""
    active: torch.Tensor
    """(N,) bool: the episodes that were still running when this step was taken (only theirs count)."""
    done: torch.Tensor
    """(N,) bool: done after this step."""
    teams: Mapping[str, torch.Tensor] = dataclasses.field(default_factory=dict)
    """Per declared team, (N,) its step reward (once per step with ``team_reward``, else summed over its agents)."""


def play(
    policy: Policy,
    env: Any,
    seed: int,
    team_reward: bool,
    what: str = "the scenario",
    teams: Mapping[str, Any] | None = None,
) -> Iterator[Step]:
    """Drive one episode per environment of the batched ``env`` with ``policy`` until every one has ended.

    The one driving loop of the suite: ``evaluate`` scores what it yields and a scenario's replay draws it, so a
    replay shows exactly the episodes an evaluation of the same (policy, seed, episodes) scored. The env is seeded
    with ``seed``, and so is torch's global generator for a stochastic policy that samples from it (restored when
    the episodes end), so the episodes replay from the weights and the seed alone. ``teams``: the scenario's
    ``teams``, for each team's step reward."""
    episodes = env.batch_size[0]
    groups = group_names(env)
    reward_keys = list(env.reward_keys)
    by_team = team_groups(dict(teams), env, what) if teams else {}
    learning = [team for team, members in by_team.items() if all(g in groups for g in members)]

    def team_step(members: list[str], td: Any) -> torch.Tensor:
        rewards = [td.get((g, "reward")).reshape(episodes, -1) for g in members]
        return rewards[0][:, 0] if team_reward else sum(r.sum(1) for r in rewards)

    with torch.random.fork_rng(devices=[]), torch.no_grad():
        torch.manual_seed(seed)
        env.set_seed(seed)
        td = env.reset()
        policy.reset(episodes)
        active = torch.ones(episodes, dtype=torch.bool)
        for _ in range(MAX_STEPS):
            actions = policy.act({g: td.get((g, "observation")) for g in groups})
            for g in groups:
                td.set((g, "action"), actions[g])
            td = env.step(td).get("next")
            team_rewards = {team: team_step(members, td) for team, members in by_team.items()}
            if by_team:
                reward = sum(team_rewards[team] for team in learning)
            elif team_reward:
                reward = td.get(reward_keys[0]).reshape(episodes, -1)[:, 0]
            else:
                reward = sum(td.get(k).reshape(episodes, -1).sum(1) for k in reward_keys)
            done = td.get("done").reshape(episodes)
            yield Step(td, actions, reward, active.clone(), done, team_rewards)
            active &= ~done
            if not active.any():
                return
    raise RuntimeError(f"{what} did not end its episodes within {MAX_STEPS} steps")


def evaluate(
    policy: Policy, scenario: Scenario, episodes: int, seed: int, device: str = "cpu", detail: bool = False
) -> EvaluationResult:
    """Play ``episodes`` seeded episodes with ``policy`` (``play``); the same (seed, episodes) gives the same result
    on CPU. ``detail`` also records each agent's reward and action counts (continuous actions: their means) per
    episode (for the case log)."""
    if episodes < 1:
        raise ValueError(f"evaluation episodes must be >= 1 (got {episodes})")
    env = scenario.make_batched_env(num_envs=episodes, device=device)
    groups = group_names(env)
    lengths = torch.zeros(episodes, dtype=torch.int64)
    rewards = torch.zeros(episodes, dtype=torch.float64)
    successes = torch.zeros(episodes, dtype=torch.bool)
    team_returns = {team: torch.zeros(episodes, dtype=torch.float64) for team in scenario.spec.teams}
    agent_rewards: dict[str, torch.Tensor] = {}
    action_counts: dict[str, torch.Tensor] = {}
    spec = scenario.spec
    try:
        for step in play(policy, env, seed, spec.team_reward, what=f"scenario {scenario.id!r}", teams=spec.teams):
            if detail:
                _accumulate_detail(env, step.td, step.actions, groups, step.active, agent_rewards, action_counts)
            for team, reward in step.teams.items():
                team_returns[team] += torch.where(step.active, reward.double(), 0.0)
            rewards += torch.where(step.active, step.reward.double(), 0.0)
            lengths += step.active
            successes |= step.active & step.td.get("terminated").reshape(episodes)
        agents = _agent_detail(env, groups, agent_rewards, action_counts, lengths) if detail else []
    finally:
        env.close(raise_if_closed=False)  # the suite's own batched face lends its sub-envs to the next evaluation
    teams = {team: returns.tolist() for team, returns in team_returns.items()}
    return EvaluationResult(lengths.tolist(), rewards.tolist(), successes.tolist(), agents, teams)


def _accumulate_detail(env, td, actions, groups, active, agent_rewards, action_counts) -> None:
    mask = active.unsqueeze(1)
    for g in groups:
        reward = td.get((g, "reward"), None)
        if reward is not None:
            step = torch.where(mask, reward.reshape(*actions[g].shape[:2]).double(), 0.0)
            agent_rewards[g] = agent_rewards.get(g, 0) + step
        space = env.full_action_spec[g, "action"].space
        if not hasattr(space, "n"):  # continuous: each entry summed over the episode's steps, for its mean
            action_counts[g] = action_counts.get(g, 0) + actions[g].double() * mask.unsqueeze(2)
            continue
        n_actions = int(space.n)
        onehot = torch.nn.functional.one_hot(actions[g].long().clamp(0, n_actions - 1), n_actions) * mask.unsqueeze(2)
        action_counts[g] = action_counts.get(g, 0) + onehot


def _agent_detail(env, groups, agent_rewards, action_counts, lengths) -> list[dict[str, dict[str, object]]]:
    """Per episode, per agent: its reward and, for discrete actions, how often it took each (``actions``); for
    continuous ones, the mean of each entry over the episode's steps (``action_mean``)."""
    names_of = agent_names(env)
    out: list[dict[str, dict[str, object]]] = [{} for _ in range(len(lengths))]
    for g in groups:
        counts = action_counts[g]
        continuous = not hasattr(env.full_action_spec[g, "action"].space, "n")
        names = names_of[g]
        rewards = agent_rewards.get(g)
        for e, length in enumerate(lengths.tolist()):
            for i, name in enumerate(names):
                out[e][name] = {"reward": None if rewards is None else float(rewards[e, i])}
                if continuous:
                    out[e][name]["action_mean"] = (counts[e, i] / max(length, 1)).tolist()
                else:
                    out[e][name]["actions"] = counts[e, i].tolist()
    return out
