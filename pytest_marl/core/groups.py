"""The agent groups of a batched (torchrl) multi-agent env, read from its specs: the one place that knows how.

A batched face keys each group's entries under the group's name (``("lr", "observation")``, ``("hr", "action")``);
its ``group_map`` (when it has one) names the agents of each group. torchrl's batched wrappers (``SerialEnv``,
``ParallelEnv``) forward ``group_map`` from every sub-env as a list: ``agent_names`` reads either form. Nothing here
imports torch; the env is only read.
"""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class Group:
    """One agent group of a batched env (``lr`` or ``hr`` on the SAR scenario): discrete actions (``n_actions`` of
    them), or continuous ones (``action_low`` and ``action_high``, the bounds of each of its entries; ``n_actions``
    is then 0)."""

    name: str
    n_agents: int
    observation_size: int
    n_actions: int
    action_low: tuple[float, ...] = ()
    action_high: tuple[float, ...] = ()

    @property
    def continuous(self) -> bool:
        """Whether the group's actions are vectors within bounds (a ``Box``) rather than one of ``n_actions``."""
        return bool(self.action_low)

    @property
    def action_size(self) -> int:
        """Entries of one agent's continuous action (0 for discrete actions)."""
        return len(self.action_low)


def group_names(env: Any) -> list[str]:
    """The groups of a batched multi-agent env: the top-level string keys of its action spec."""
    return [key for key in env.full_action_spec.keys() if isinstance(key, str)]


def groups_of(env: Any) -> list[Group]:
    """Every group with its agent count, observation size and actions: a categorical action spec gives its number of
    actions; a bounded one ``(envs, agents, size)`` its bounds, read from its first agent."""
    groups = []
    for name in group_names(env):
        action = env.full_action_spec[name, "action"]
        observation = env.full_observation_spec[name, "observation"]
        space = action.space
        if hasattr(space, "n"):
            groups.append(Group(name, action.shape[-1], observation.shape[-1], int(space.n)))
            continue
        low, high = (bound.reshape(-1, action.shape[-1])[0].tolist() for bound in (space.low, space.high))
        agents = action.shape[-2]
        groups.append(Group(name, agents, observation.shape[-1], 0, tuple(low), tuple(high)))
    return groups


def agent_names(env: Any) -> dict[str, list[str]]:
    """Group -> the names of its agents, in the order of the group's agent dimension (``{"lr": ["lr_0"], ...}``);
    ``<group>_<i>`` where the env names none."""
    group_map = getattr(env, "group_map", None)
    if isinstance(group_map, (list, tuple)):  # forwarded from every sub-env by a batched wrapper
        group_map = group_map[0] if group_map else None
    out = {}
    for name in group_names(env):
        action = env.full_action_spec[name, "action"]
        agents = action.shape[-1] if hasattr(action.space, "n") else action.shape[-2]
        named = list(group_map.get(name, [])) if isinstance(group_map, dict) else []
        out[name] = named if len(named) == agents else [f"{name}_{i}" for i in range(agents)]
    return out


def team_groups(teams: dict[str, tuple[str, ...]], env: Any, what: str = "the scenario") -> dict[str, list[str]]:
    """Team -> its groups in ``env`` (``ScenarioSpec.teams``; every group is one team ``team`` when none are
    declared); one sentence when a team names a group the env does not have or a group is on no team. The reward
    spec holds every group, the opponents' too (they have no action entries)."""
    every = [key for key in env.full_reward_spec.keys() if isinstance(key, str)]
    if not teams:
        return {"team": every}
    unknown = sorted({g for groups in teams.values() for g in groups} - set(every))
    teamless = [g for g in every if not any(g in groups for groups in teams.values())]
    if unknown or teamless:
        raise ValueError(
            f"{what}: its teams must name each of its agent groups ({', '.join(every)}) once; "
            + (f"no group is called {', '.join(unknown)}" if unknown else f"{', '.join(teamless)} is on no team")
        )
    return {team: list(groups) for team, groups in teams.items()}
