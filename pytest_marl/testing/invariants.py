"""The conformance checks of the invariants a scenario's ``ScenarioStrategies`` declares.

- ``check_episode_limit``: no episode lasts past ``episode_limit(params)``, and truncation comes exactly there;
- ``check_reward_bounds``: each episode's reward lies within ``episode_reward_bounds(params)`` (one team reward per
  step for a ``team_reward`` scenario);
- ``check_termination_rule``: the env terminates exactly when the declared ``termination_rule`` says so;
- ``check_team_reward``: where ``team_reward`` says so, every agent of a team gets the same reward at every step
  (the whole env is one team unless ``teams`` says otherwise), whether or not reward bounds are declared.

Each returns a one-line reason, and checks nothing, when the scenario declares no such invariant.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..api import Scenario
from ..spec import ScenarioSpec
from ..strategies import strategies_of
from .harness import ABS_TOLERANCE, REL_TOLERANCE, _as_scenario, _close, _play, _Step, _step_cap, _Subject


def check_episode_limit(scenario: Scenario | ScenarioSpec | str, seed: int = 0, episodes: int = 3) -> str | None:
    """No episode of random actions lasts more than ``episode_limit(params)`` steps: an agent is truncated only at
    the limit L, and at step L every agent still in the episode is terminated or truncated."""
    scenario = _as_scenario(scenario)
    strategies = strategies_of(scenario.spec)
    if strategies is None or strategies.episode_limit is None:
        return f"scenario {scenario.id!r} declares no episode_limit"
    subject = _Subject("check_episode_limit", scenario, seed)
    limit = int(strategies.episode_limit(scenario.params))
    with subject.guard("building the parallel face"):
        env = scenario.make_parallel_env()
    for episode in range(episodes):
        for step in _play(subject, env, episode, limit + 1)[1:]:
            where = f"at step {step.step} of episode {episode}"
            for agent in step.rewards:
                terminated, truncated = bool(step.terminations.get(agent)), bool(step.truncations.get(agent))
                if step.step > limit:
                    raise subject.fail(
                        f"episode {episode} lasts past its episode limit of {limit} steps (agent {agent!r} still acts "
                        f"at step {step.step})"
                    )
                if truncated and step.step < limit:
                    raise subject.fail(f"{where}, agent {agent!r} is truncated before the episode limit of {limit}")
                if step.step == limit and not (terminated or truncated):
                    raise subject.fail(
                        f"{where}, the episode limit, agent {agent!r} is neither terminated nor truncated "
                        f"(terminated={terminated}, truncated={truncated})"
                    )
    env.close()
    return None


def check_reward_bounds(scenario: Scenario | ScenarioSpec | str, seed: int = 0, episodes: int = 3) -> str | None:
    """Each episode's reward stays within ``episode_reward_bounds(params)``: for a ``team_reward`` scenario every
    agent gets the same reward at each step and the team reward counts once per step; otherwise every agent's
    reward counts."""
    scenario = _as_scenario(scenario)
    strategies = strategies_of(scenario.spec)
    if strategies is None or strategies.episode_reward_bounds is None:
        return f"scenario {scenario.id!r} declares no episode_reward_bounds"
    subject = _Subject("check_reward_bounds", scenario, seed)
    low, high = (float(v) for v in strategies.episode_reward_bounds(scenario.params))
    tolerance = ABS_TOLERANCE + REL_TOLERANCE * max(abs(low), abs(high))
    cap = _step_cap(strategies, scenario.params)
    team = scenario.spec.team_reward
    with subject.guard("building the parallel face"):
        env = scenario.make_parallel_env()
    team_of = _teams_of(scenario, env)
    for episode in range(episodes):
        total = 0.0
        steps = _play(subject, env, episode, cap)
        for step in steps[1:]:
            if not step.rewards:
                continue
            rewards = {agent: float(r) for agent, r in step.rewards.items()}
            if team:  # each team's reward once (check_team_reward checks that its agents agree)
                firsts: dict[str, float] = {}
                for agent, value in rewards.items():
                    firsts.setdefault(team_of.get(agent, ""), value)
                total += sum(firsts.values())
            else:
                total += sum(rewards.values())
        if not (low - tolerance <= total <= high + tolerance):
            what = "team reward" if team else "reward summed over the agents"
            raise subject.fail(
                f"episode {episode}'s {what} {total!r} after {len(steps) - 1} steps is outside the declared "
                f"episode_reward_bounds [{low!r}, {high!r}]"
            )
    env.close()
    return None


def check_termination_rule(scenario: Scenario | ScenarioSpec | str, seed: int = 0, episodes: int = 3) -> str | None:
    """The env reports termination exactly when the declared ``termination_rule`` says so: a fresh tracker per
    episode is called with (env, infos) after the reset (it must say False) and after every step, and each agent's
    termination equals its answer."""
    scenario = _as_scenario(scenario)
    strategies = strategies_of(scenario.spec)
    if strategies is None or strategies.termination_rule is None:
        return f"scenario {scenario.id!r} declares no termination_rule"
    subject = _Subject("check_termination_rule", scenario, seed)
    rule = strategies.termination_rule
    cap = _step_cap(strategies, scenario.params)
    with subject.guard("building the parallel face"):
        env = scenario.make_parallel_env()
    for episode in range(episodes):
        tracker = rule(scenario.params)

        def check(step: _Step, tracker: Callable[[Any, dict], bool] = tracker, episode: int = episode) -> None:
            with subject.guard(f"the termination rule at step {step.step} of episode {episode}"):
                expected = bool(tracker(env, step.infos))
            if step.step == 0:
                if expected:
                    raise subject.fail(
                        f"right after the reset of episode {episode}, the termination rule says the episode is over"
                    )
                return
            for agent, flag in step.terminations.items():
                if bool(flag) != expected:
                    raise subject.fail(
                        f"at step {step.step} of episode {episode}, agent {agent!r} is terminated={bool(flag)} but "
                        f"the termination rule says terminated={expected}"
                    )

        _play(subject, env, episode, cap, on_step=check)
    env.close()
    return None


def check_team_reward(scenario: Scenario | ScenarioSpec | str, seed: int = 0, episodes: int = 3) -> str | None:
    """Where the scenario declares ``team_reward``, every agent of a team gets the same reward at every step of
    random play: all agents when it declares no ``teams``, else the agents of each team's groups."""
    scenario = _as_scenario(scenario)
    if not scenario.spec.team_reward:
        return f"scenario {scenario.id!r} declares individual rewards (team_reward=False)"
    subject = _Subject("check_team_reward", scenario, seed)
    with subject.guard("building the parallel face"):
        env = scenario.make_parallel_env()
    team_of = _teams_of(scenario, env)
    for episode in range(episodes):
        for step in _play(subject, env, episode, _step_cap(strategies_of(scenario.spec), scenario.params))[1:]:
            firsts: dict[str, tuple[str, float]] = {}
            for agent, reward in step.rewards.items():
                team = team_of.get(agent, "")
                first, value = firsts.setdefault(team, (agent, float(reward)))
                if not _close(value, float(reward)):
                    which = f"team {team!r}" if team else "a team"
                    raise subject.fail(
                        f"at step {step.step} of episode {episode}, agent {agent!r} gets reward {float(reward)!r} but "
                        f"{first!r} gets {value!r}, although the scenario declares {which} reward (team_reward=True"
                        f"{'' if team else '; declare teams, or team_reward=False for individual rewards'})"
                    )
    env.close()
    return None


def _teams_of(scenario: Scenario, env: Any) -> dict[str, str]:
    """agent -> its team (``ScenarioSpec.teams`` by the groups the suite forms); empty: one team of all agents."""
    if not scenario.spec.teams:
        return {}
    from ..vector_env import group_agents

    groups = group_agents(env)
    return {agent: team for team, names in scenario.spec.teams.items() for g in names for agent in groups.get(g, [])}
