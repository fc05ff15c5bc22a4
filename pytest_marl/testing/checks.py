"""The seven conformance checks of a scenario, and ``check_conformance``, which runs every one that applies.

Each ``check_*`` runs on one ``Scenario`` (or a spec, or a registered id, with its own parameters) and a seed, and
returns None when it ran, or a one-line reason when it does not apply (no batched face, no declared invariant); a
failure is an ``AssertionError`` of one sentence naming the check, the scenario id, its parameters and the seed.
This module holds the checks of the scenario's faces; ``.invariants`` those of its declared invariants:

- ``check_parallel_api``: PettingZoo's ``parallel_api_test``, and the types of one episode's outputs;
- ``check_same_seed_same_episode``: the same seed replays the same episode (on both faces);
- ``check_faces_agree``: the batched torchrl face agrees with the PettingZoo face step by step, and its action specs
  declare each agent's actions (a ``Discrete``'s count, a ``Box``'s bounds);
- ``check_episode_limit``, ``check_reward_bounds``, ``check_termination_rule``, ``check_team_reward`` (from
  ``.invariants``).

``CHECKS`` names all seven in the order ``check_conformance`` runs them. PettingZoo's test helpers and torch are
imported when a check needs them.
"""

from __future__ import annotations

import contextlib
import io
import numbers
import os
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from ..api import Scenario
from ..core.groups import agent_names
from ..spec import ScenarioSpec
from ..strategies import strategies_of
from .harness import (
    ABS_TOLERANCE,
    MAX_EPISODE_STEPS,
    REL_TOLERANCE,
    _as_scenario,
    _close,
    _equal,
    _play,
    _play_batched,
    _RandomActions,
    _short,
    _Step,
    _step_cap,
    _Subject,
)
from .invariants import check_episode_limit, check_reward_bounds, check_team_reward, check_termination_rule


def check_parallel_api(scenario: Scenario | ScenarioSpec | str, seed: int = 0) -> str | None:
    """PettingZoo's ``parallel_api_test`` passes on the parallel face (its warnings count as failures), and on one
    seeded episode every observation lies in its agent's observation space, rewards are numbers and terminations
    and truncations are booleans."""
    scenario = _as_scenario(scenario)
    subject = _Subject("check_parallel_api", scenario, seed)
    from pettingzoo.test import parallel_api_test

    strategies = strategies_of(scenario.spec)
    cycles = min(_step_cap(strategies, scenario.params), MAX_EPISODE_STEPS)
    with subject.guard("building the parallel face"):
        env = scenario.make_parallel_env()
    pettingzoo_tests = os.sep + os.path.join("pettingzoo", "test") + os.sep
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("always")
        try:
            parallel_api_test(env, num_cycles=cycles)
        except AssertionError as exc:
            raise subject.fail(
                f"PettingZoo's parallel_api_test failed: {exc or 'an assertion without message'}"
            ) from exc
        except Exception as exc:
            raise subject.fail(f"PettingZoo's parallel_api_test raised {type(exc).__name__}: {exc}") from exc
    for warning in caught:
        if pettingzoo_tests in os.path.abspath(warning.filename):
            raise subject.fail(f"PettingZoo's parallel_api_test warned: {warning.message}")
    env.close()

    with subject.guard("building the parallel face"):
        env = scenario.make_parallel_env()
    possible = list(env.possible_agents)

    def check_step(step: _Step) -> None:
        where = "after the reset" if step.step == 0 else f"at step {step.step}"
        if not isinstance(step.observations, dict) or not isinstance(step.infos, dict):
            raise subject.fail(f"{where}, the observations and infos are not dicts")
        for agent in env.agents:
            if agent not in possible:
                raise subject.fail(f"{where}, agent {agent!r} is not one of possible_agents {possible}")
            if agent not in step.observations:
                raise subject.fail(f"{where}, live agent {agent!r} got no observation")
        for agent, observation in step.observations.items():
            if agent not in possible:
                continue  # extra keys such as "common" are allowed
            space = env.observation_space(agent)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                inside = space.contains(observation)
            if not inside:
                dtype, shape = getattr(observation, "dtype", type(observation).__name__), np.shape(observation)
                raise subject.fail(
                    f"{where}, the observation of agent {agent!r} (dtype {dtype}, shape {shape}, value "
                    f"{_short(observation, 80)}) is not in its observation space {space}"
                )
        if step.step == 0:
            return
        for agent, reward in step.rewards.items():
            if isinstance(reward, bool) or not isinstance(reward, numbers.Real) or np.ndim(reward) != 0:
                raise subject.fail(f"{where}, the reward of agent {agent!r}, {_short(reward)}, is not a number")
        for name, flags in (("termination", step.terminations), ("truncation", step.truncations)):
            for agent, flag in flags.items():
                if not isinstance(flag, (bool, np.bool_)):
                    raise subject.fail(f"{where}, the {name} flag of agent {agent!r}, {flag!r}, is not a bool")

    _play(subject, env, 0, cycles, on_step=check_step)
    env.close()
    return None


def check_same_seed_same_episode(
    scenario: Scenario | ScenarioSpec | str, seed: int = 0, steps: int | None = None
) -> str | None:
    """Resetting with the same seed and playing the same seeded random actions replays the same episode: the same
    observations, rewards, terminations, truncations (and ``state()`` where the env has one) on a second reset of
    the same env and on a fresh env; on the batched face, if there is one, two ``set_seed`` and ``reset`` of one env.
    ``steps`` cuts the episodes short (default: play them to the end)."""
    scenario = _as_scenario(scenario)
    subject = _Subject("check_same_seed_same_episode", scenario, seed)
    cap = steps if steps is not None else _step_cap(strategies_of(scenario.spec), scenario.params)
    with subject.guard("building the parallel face"):
        first, second = scenario.make_parallel_env(), scenario.make_parallel_env()
    reference = _play(subject, first, 0, cap, record_state=True)
    for how, env in (("a fresh env", second), ("a second reset of the same env", first)):
        _same_episode(subject, reference, _play(subject, env, 0, cap, record_state=True), how)
    first.close()
    second.close()
    _same_batched_episode(subject, scenario, cap)  # the scenario's own batched face, or the one the suite builds
    return None


def _same_episode(subject: _Subject, a: list[_Step], b: list[_Step], how: str) -> None:
    for x, y in zip(a, b):
        where = "after the reset" if x.step == 0 else f"at step {x.step}"
        for field in ("observations", "rewards", "terminations", "truncations"):
            one, two = getattr(x, field), getattr(y, field)
            if set(one) != set(two):
                raise subject.fail(
                    f"{where}, the agents with {field} differ on {how} with the same seed: "
                    f"{sorted(one)} vs {sorted(two)}"
                )
            for agent in one:
                if not _equal(one[agent], two[agent]):
                    raise subject.fail(
                        f"{where}, the {field[:-1]} of agent {agent!r} differs on {how} with the same seed: "
                        f"{_short(one[agent])} vs {_short(two[agent])}"
                    )
        if x.state is not None and y.state is not None and not _equal(x.state, y.state):
            raise subject.fail(
                f"{where}, state() differs on {how} with the same seed: {_short(x.state)} vs {_short(y.state)}"
            )
    if len(a) != len(b):
        raise subject.fail(f"the episode lasts {len(a) - 1} steps but {len(b) - 1} on {how} with the same seed")


def _same_batched_episode(subject: _Subject, scenario: Scenario, cap: int) -> None:
    """Two resets of one batched env with the same seed (a fresh env's construction-time randomness shows in the
    faces check instead, against the parallel face that was just found deterministic)."""
    with subject.guard("building the batched face"):
        env = scenario.make_batched_env(num_envs=1)
    how = "a second set_seed and reset of the same batched env"
    reference, other = _play_batched(subject, env, cap), _play_batched(subject, env, cap)
    for t, (x, y) in enumerate(zip(reference, other)):
        where = "after the reset" if t == 0 else f"at step {t}"
        if x.keys() != y.keys():
            raise subject.fail(f"{where}, the batched face's keys differ on {how} with the same seed")
        for key in x:
            if not _equal(x[key], y[key]):
                raise subject.fail(
                    f"{where}, the batched face's {key!r} differs on {how} with the same seed: "
                    f"{_short(x[key])} vs {_short(y[key])}"
                )
    if len(reference) != len(other):
        raise subject.fail(
            f"the batched episode lasts {len(reference) - 1} steps but {len(other) - 1} on {how} with the same seed"
        )
    env.close()


def check_faces_agree(scenario: Scenario | ScenarioSpec | str, seed: int = 0, episodes: int = 2) -> str | None:
    """The batched face (num_envs=1) and the PettingZoo face, both seeded with ``seed + episode`` and driven with the
    same random actions, give every agent the same observation, reward, termination and truncation at every step
    until the episode ends (agents are matched to (group, index) through the batched env's ``group_map``). A
    scenario's ``opponents`` are left out here: the check drives every group, the opponents' too."""
    scenario = _as_scenario(scenario)
    subject = _Subject("check_faces_agree", scenario, seed)
    if scenario.spec.opponents:
        import dataclasses

        scenario = Scenario(dataclasses.replace(scenario.spec, opponents={}), scenario.params)
    import torch

    cap = _step_cap(strategies_of(scenario.spec), scenario.params)
    with subject.guard("building the faces"):
        pz = scenario.make_parallel_env()
        batched = scenario.make_batched_env(num_envs=1)
    group_map = agent_names(batched)
    slots = _agent_slots(subject, pz, group_map)
    groups = list(group_map)
    action_specs = {group: batched.full_action_spec[group, "action"] for group in groups}
    _same_action_bounds(subject, pz, action_specs, slots)

    def compare(t: int, episode: int, pz_out: _Step, td: Any) -> None:
        where = f"{'after the reset' if t == 0 else f'at step {t}'} of episode {episode}"
        batched_obs = {group: td.get((group, "observation"))[0].detach().cpu().numpy() for group in groups}
        for agent, observation in pz_out.observations.items():
            if agent not in slots:
                continue  # extra keys such as "common"
            group, index = slots[agent]
            mine, theirs = np.asarray(observation), batched_obs[group][index]
            if mine.shape != theirs.shape and mine.size == theirs.size:  # a batched face flattens (vector_env)
                from gymnasium import spaces

                mine = spaces.flatten(pz.observation_space(agent), observation)
            if mine.shape != theirs.shape or not (
                np.array_equal(mine, theirs) or np.allclose(mine, theirs, rtol=REL_TOLERANCE, atol=ABS_TOLERANCE)
            ):
                raise subject.fail(
                    f"{where}, the observation of agent {agent!r} is {_short(mine)} on the parallel face but "
                    f"{_short(theirs)} on the batched face"
                )
        if t == 0:
            return
        rewards = {
            group: td.get((group, "reward"))[0].detach().cpu().reshape(len(names), -1)[:, 0].tolist()
            for group, names in group_map.items()
        }
        for agent, reward in pz_out.rewards.items():
            group, index = slots[agent]
            theirs = rewards[group][index]
            if not _close(float(reward), theirs):
                raise subject.fail(
                    f"{where}, agent {agent!r} gets reward {float(reward)!r} on the parallel face but "
                    f"{theirs!r} on the batched face"
                )
        for name, flags in (("terminated", pz_out.terminations), ("truncated", pz_out.truncations)):
            shared = td.get(name).reshape(-1)[0].item()
            per_group = {group: td.get((group, name), None) for group in group_map}
            for agent, flag in flags.items():
                group, index = slots[agent]
                if per_group[group] is None and pz.agents:
                    # a team flag cannot say that one agent left while others go on: it must stay down until all end
                    if shared:
                        raise subject.fail(
                            f"{where}, the batched face's team {name} is set while agents {pz.agents} go on"
                        )
                    continue
                theirs = shared if per_group[group] is None else per_group[group][0, index].reshape(-1)[0].item()
                if bool(flag) != bool(theirs):
                    raise subject.fail(
                        f"{where}, agent {agent!r} is {name}={bool(flag)} on the parallel face but "
                        f"{name}={bool(theirs)} on the batched face"
                    )

    for episode in range(episodes):
        episode_seed = seed + episode
        with subject.guard(f"resetting the faces with seed {episode_seed}"):
            observations, infos = pz.reset(seed=episode_seed)
            batched.set_seed(episode_seed)
            td = batched.reset()
            actions = _RandomActions(pz, seed, episode)
        with subject.guard(f"reading the faces' output after the reset of episode {episode}"):
            compare(0, episode, _Step(0, observations, {}, {}, {}, infos), td)
        for t in range(1, cap + 1):
            with subject.guard(f"step {t} of episode {episode}"):
                chosen = actions()
                step = _Step(t, *pz.step({agent: chosen[agent] for agent in pz.agents}))
                for group, spec in action_specs.items():
                    names = group_map[group]
                    values = torch.as_tensor(np.asarray([chosen[name] for name in names]))
                    td.set((group, "action"), values.reshape(spec.shape).to(spec.dtype))
                td = batched.step(td).get("next")
            with subject.guard(f"reading the faces' output at step {t} of episode {episode}"):
                compare(t, episode, step, td)
            pz_done = not pz.agents or step.ended
            batched_done = bool(td.get("done").all())
            if pz_done != batched_done:
                raise subject.fail(
                    f"at step {t} of episode {episode}, the episode is {'over' if pz_done else 'not over'} on the "
                    f"parallel face but {'over' if batched_done else 'not over'} on the batched face (done)"
                )
            if pz_done:
                break
    pz.close()
    batched.close()
    return None


def _same_action_bounds(subject: _Subject, pz: Any, action_specs: dict[str, Any], slots: dict) -> None:
    """Each agent's action entry on the batched face declares what its PettingZoo space allows: a ``Discrete``'s
    number of actions, or a ``Box``'s shape and bounds (so a learner sampling within the batched face's bounds never
    hands the env an action outside its own)."""
    from gymnasium import spaces

    for agent in pz.possible_agents:
        group, index = slots[agent]
        space, spec = pz.action_space(agent), action_specs[group]
        if isinstance(space, spaces.Discrete):
            n = getattr(spec.space, "n", None)
            if n != space.n:
                raise subject.fail(
                    f"agent {agent!r} has {space.n} actions on the parallel face but the batched face's action "
                    f"spec of group {group!r} is {type(spec).__name__} with {n if n is not None else 'no count'}"
                )
            continue
        if not isinstance(space, spaces.Box) or not hasattr(spec.space, "low"):
            continue
        low, high = (b.reshape(-1, *space.shape)[index].cpu().numpy() for b in (spec.space.low, spec.space.high))
        if low.shape != space.shape or not (np.allclose(low, space.low) and np.allclose(high, space.high)):
            raise subject.fail(
                f"agent {agent!r} acts within low {_short(space.low)} and high {_short(space.high)} on the parallel "
                f"face, but the batched face's action spec bounds it by low {_short(low)} and high {_short(high)}"
            )


def _agent_slots(subject: _Subject, pz: Any, group_map: dict[str, list[str]]) -> dict[str, tuple[str, int]]:
    """agent name -> (group, index in the group) on the batched face."""
    slots = {name: (group, index) for group, names in group_map.items() for index, name in enumerate(names)}
    for agent in pz.possible_agents:
        if agent not in slots:
            raise subject.fail(
                f"agent {agent!r} of the parallel face is in no group of the batched face's group_map {group_map}"
            )
    return slots


CHECKS: dict[str, Callable[..., str | None]] = {
    "check_parallel_api": check_parallel_api,
    "check_same_seed_same_episode": check_same_seed_same_episode,
    "check_faces_agree": check_faces_agree,
    "check_episode_limit": check_episode_limit,
    "check_reward_bounds": check_reward_bounds,
    "check_termination_rule": check_termination_rule,
    "check_team_reward": check_team_reward,
}
"""Every check, in the order ``check_conformance`` runs them."""


def check_conformance(scenario: Scenario | ScenarioSpec | str, seed: int = 0) -> list[str]:
    """Run every check that applies to ``scenario`` with ``seed``; the names of those that ran, in order (a check
    that does not apply, such as the faces check of a scenario without a batched face, is left out)."""
    scenario = _as_scenario(scenario)
    return [name for name, check in CHECKS.items() if check(scenario, seed=seed) is None]
