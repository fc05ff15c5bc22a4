"""Conformance checks for a scenario: run them on your own scenario, over its generated parameter sets, in one call.

A scenario registered with pytest-marl promises more than "it imports": its PettingZoo face follows the Parallel
API, the same seed replays the same episode, its batched torchrl face (if any) agrees with the PettingZoo face step by
step, and the invariants its ``ScenarioStrategies`` declares (episode length limit, bounds of an episode's reward,
when an episode must terminate) hold. One call checks all of that under Hypothesis, over the scenario's generated
parameter sets and random seeds::

    from pytest_marl.testing import check_scenario

    def test_my_scenario_conforms():
        check_scenario("my-grid-v0")  # or the ScenarioSpec itself; params=<strategy> to narrow the family

A failure is an ``AssertionError`` of one sentence naming the check, the scenario id, its parameters and the seed
(and, where it applies, the episode, the step, the agent and the values that differ); Hypothesis then prints the
falsifying parameters and seed. Each ``check_*`` function also runs on its own on one ``Scenario`` (or a spec, or a
registered id, with its own parameters) and returns None when it ran, or a one-line reason when it does not apply
(no batched face, no declared invariant). ``check_conformance`` runs every check and returns the names of those that
ran. Episode ``e`` of a check is reset with ``seed + e``; random actions are drawn from seeded generators of the
checks' own, never from the environment's or a global one, so a failure replays exactly from (parameters, seed).

Importing this module imports numpy and Hypothesis only; PettingZoo's test helpers, gymnasium and torch are imported
when a check needs them.
"""

from __future__ import annotations

import contextlib
import copy
import io
import math
import numbers
import os
import warnings
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
from hypothesis import HealthCheck, event, given, reject, settings
from hypothesis import strategies as st

from .api import Scenario
from .spec import ScenarioSpec
from .strategies import ScenarioStrategies, scenario_params, strategies_of

__all__ = [
    "CHECKS",
    "check_conformance",
    "check_episode_limit",
    "check_faces_agree",
    "check_parallel_api",
    "check_reward_bounds",
    "check_same_seed_same_episode",
    "check_scenario",
    "check_termination_rule",
]

MAX_EPISODE_STEPS = 1000
"""Steps after which an episode is cut short when the scenario declares no ``episode_limit``."""
REL_TOLERANCE = 1e-5
ABS_TOLERANCE = 1e-5
"""How close two faces' floats must be (the batched face computes in float32)."""


# ------------------------------------------------------------------------------------------------ plumbing


def _as_scenario(scenario: Scenario | ScenarioSpec | str) -> Scenario:
    if isinstance(scenario, Scenario):
        return scenario
    return Scenario(_as_spec(scenario))


def _as_spec(spec: ScenarioSpec | str) -> ScenarioSpec:
    if isinstance(spec, ScenarioSpec):
        return spec
    if isinstance(spec, Scenario):
        return spec.spec
    if not isinstance(spec, str):
        raise TypeError(f"expected a ScenarioSpec or a registered scenario id, got {spec!r}")
    from .registry import default_registry

    scenarios = default_registry().scenarios
    if spec not in scenarios:
        known = ", ".join(sorted(scenarios)) or "none"
        raise ValueError(f"unknown scenario id {spec!r}: registered scenarios are {known}")
    return scenarios[spec]


class _Subject:
    """What a failure names: the check, the scenario id, its parameters and the seed."""

    def __init__(self, check: str, scenario: Scenario, seed: int) -> None:
        self.check, self.scenario, self.seed = check, scenario, seed

    def fail(self, detail: str) -> AssertionError:
        params = repr(self.scenario.params) if self.scenario.params else "{} (its defaults)"
        where = f"scenario {self.scenario.id!r} with params {params} and seed {self.seed}"
        return AssertionError(f"{self.check} failed for {where}: {detail}.")

    @contextlib.contextmanager
    def guard(self, doing: str) -> Iterator[None]:
        """Turn an exception raised by the scenario's own code into the check's one-sentence failure."""
        try:
            yield
        except AssertionError:
            raise
        except Exception as exc:
            raise self.fail(f"{doing} raised {type(exc).__name__}: {exc}") from exc


def _short(value: Any, limit: int = 160) -> str:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif hasattr(value, "detach"):  # a torch tensor
        value = value.detach().cpu().tolist()
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=REL_TOLERANCE, abs_tol=ABS_TOLERANCE)


def _step_cap(strategies: ScenarioStrategies | None, params: Mapping[str, Any]) -> int:
    """How many steps to play at most: one past the declared limit (so an overrun shows), else a guard."""
    if strategies is not None and strategies.episode_limit is not None:
        return int(strategies.episode_limit(params)) + 1
    return MAX_EPISODE_STEPS


class _RandomActions:
    """Seeded random actions for every possible agent, drawn from a generator of our own (not the env's spaces)."""

    def __init__(self, env: Any, seed: int, episode: int) -> None:
        self.rng = np.random.default_rng([seed, episode])
        self.agents = list(env.possible_agents)
        self.spaces: dict[str, Any] = {}
        from gymnasium import spaces

        for agent in self.agents:
            space = env.action_space(agent)
            if not isinstance(space, spaces.Discrete):
                space = copy.deepcopy(space)  # seed a copy: the env's own space keeps its state
                space.seed(int(self.rng.integers(2**31)))
            self.spaces[agent] = space

    def __call__(self) -> dict[str, Any]:
        from gymnasium import spaces

        out = {}
        for agent in self.agents:
            space = self.spaces[agent]
            if isinstance(space, spaces.Discrete):
                out[agent] = int(space.start) + int(self.rng.integers(int(space.n)))
            else:
                out[agent] = space.sample()
        return out


class _Step:
    """What the PettingZoo face returned at one step (step 0 is the reset)."""

    __slots__ = ("infos", "observations", "rewards", "state", "step", "terminations", "truncations")

    def __init__(self, step: int, observations: dict, rewards: dict, terminations: dict, truncations: dict, infos):
        self.step, self.observations, self.rewards = step, observations, rewards
        self.terminations, self.truncations, self.infos = terminations, truncations, infos
        self.state: Any = None

    @property
    def ended(self) -> bool:
        agents = set(self.terminations) | set(self.truncations)
        return bool(agents) and all(self.terminations.get(a) or self.truncations.get(a) for a in agents)


def _play(
    subject: _Subject,
    env: Any,
    episode: int,
    max_steps: int,
    on_step: Callable[[_Step], None] | None = None,
    record_state: bool = False,
) -> list[_Step]:
    """One episode on the PettingZoo face, reset with ``seed + episode``, with seeded random actions."""
    episode_seed = subject.seed + episode
    with subject.guard(f"reset(seed={episode_seed}) of episode {episode}"):
        observations, infos = env.reset(seed=episode_seed)
        actions = _RandomActions(env, subject.seed, episode)
    steps = [_Step(0, observations, {}, {}, {}, infos)]
    use_state = record_state

    def observe(step: _Step) -> None:
        nonlocal use_state
        if use_state:
            with subject.guard(f"state() at step {step.step} of episode {episode}"):
                try:
                    step.state = np.array(env.state(), copy=True)
                except (NotImplementedError, AttributeError):  # state() is optional in PettingZoo
                    use_state = False
        if on_step is not None:
            on_step(step)

    observe(steps[0])
    for t in range(1, max_steps + 1):
        if not env.agents or steps[-1].ended:
            break
        with subject.guard(f"step {t} of episode {episode}"):
            chosen = actions()
            out = env.step({agent: chosen[agent] for agent in env.agents})
        steps.append(_Step(t, *out))
        observe(steps[-1])
    return steps


# ------------------------------------------------------------------------------------------------ the checks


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
    if scenario.spec.batched_env is not None:
        _same_batched_episode(subject, scenario, cap)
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


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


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


def _play_batched(subject: _Subject, env: Any, cap: int) -> list[dict[Any, np.ndarray]]:
    """One episode of the batched face (num_envs=1), seeded with the seed, with seeded random actions; every step's
    leaves as numpy arrays."""
    actions = _BatchedActions(env, subject.seed)
    with subject.guard("set_seed and reset of the batched face"):
        env.set_seed(subject.seed)
        td = env.reset()
    out = [_snapshot(td)]
    for t in range(1, cap + 1):
        with subject.guard(f"step {t} of the batched face"):
            actions.fill(td)
            td = env.step(td).get("next")
        out.append(_snapshot(td))
        if bool(td.get("done").all()):
            break
    return out


def _snapshot(td: Any) -> dict[Any, np.ndarray]:
    return {key: value.detach().cpu().numpy().copy() for key, value in td.items(include_nested=True, leaves_only=True)}


class _BatchedActions:
    """Seeded random actions for the batched face: categorical actions straight from a numpy generator of our own,
    other specs through ``spec.rand()`` under a forked, reseeded torch generator (the global one is left as it was,
    so an env that draws from it is not reseeded by the check)."""

    def __init__(self, env: Any, seed: int) -> None:
        from torchrl.data import Categorical

        self.rng = np.random.default_rng([seed, 1])
        self.spec = env.full_action_spec
        self.categorical = {
            key: spec
            for key in self.spec.keys(include_nested=True, leaves_only=True)
            if isinstance(spec := self.spec[key], Categorical)
        }
        self.others = [
            key for key in self.spec.keys(include_nested=True, leaves_only=True) if key not in self.categorical
        ]

    def fill(self, td: Any) -> None:
        """Set one step's actions into ``td``."""
        import torch

        if self.others:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(int(self.rng.integers(2**62)))
                sample = self.spec.rand()
            for key in self.others:
                td.set(key, sample.get(key))
        for key, spec in self.categorical.items():
            values = self.rng.integers(int(spec.space.n), size=tuple(spec.shape))
            td.set(key, torch.as_tensor(values, dtype=spec.dtype, device=spec.device))


def check_faces_agree(scenario: Scenario | ScenarioSpec | str, seed: int = 0, episodes: int = 2) -> str | None:
    """The batched face (num_envs=1) and the PettingZoo face, both seeded with ``seed + episode`` and driven with the
    same random actions, give every agent the same observation, reward, termination and truncation at every step
    until the episode ends (agents are matched to (group, index) through the batched env's ``group_map``)."""
    scenario = _as_scenario(scenario)
    if scenario.spec.batched_env is None:
        return f"scenario {scenario.id!r} has no batched face"
    subject = _Subject("check_faces_agree", scenario, seed)
    import torch

    cap = _step_cap(strategies_of(scenario.spec), scenario.params)
    with subject.guard("building the faces"):
        pz = scenario.make_parallel_env()
        batched = scenario.make_batched_env(num_envs=1)
    group_map = _group_map(pz, batched)
    slots = _agent_slots(subject, pz, group_map)
    groups = list(group_map)
    action_specs = {group: batched.full_action_spec[group, "action"] for group in groups}

    def compare(t: int, episode: int, pz_out: _Step, td: Any) -> None:
        where = f"{'after the reset' if t == 0 else f'at step {t}'} of episode {episode}"
        batched_obs = {group: td.get((group, "observation"))[0].detach().cpu().numpy() for group in groups}
        for agent, observation in pz_out.observations.items():
            if agent not in slots:
                continue  # extra keys such as "common"
            group, index = slots[agent]
            mine, theirs = np.asarray(observation), batched_obs[group][index]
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


def _group_map(pz: Any, batched: Any) -> dict[str, list[str]]:
    """The batched face's ``group_map``, or torchrl's default grouping: by the name's prefix before the last "_"."""
    group_map = getattr(batched, "group_map", None)
    if group_map is None:
        group_map = {}
        for agent in pz.possible_agents:
            group_map.setdefault(agent.rsplit("_", 1)[0], []).append(agent)
    return {group: list(names) for group, names in group_map.items()}


def _agent_slots(subject: _Subject, pz: Any, group_map: dict[str, list[str]]) -> dict[str, tuple[str, int]]:
    """agent name -> (group, index in the group) on the batched face."""
    slots = {name: (group, index) for group, names in group_map.items() for index, name in enumerate(names)}
    for agent in pz.possible_agents:
        if agent not in slots:
            raise subject.fail(
                f"agent {agent!r} of the parallel face is in no group of the batched face's group_map {group_map}"
            )
    return slots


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
    for episode in range(episodes):
        total = 0.0
        steps = _play(subject, env, episode, cap)
        for step in steps[1:]:
            if not step.rewards:
                continue
            rewards = {agent: float(r) for agent, r in step.rewards.items()}
            if team:
                first, value = next(iter(rewards.items()))
                for agent, other in rewards.items():
                    if not _close(value, other):
                        raise subject.fail(
                            f"at step {step.step} of episode {episode}, agent {agent!r} gets reward {other!r} but "
                            f"{first!r} gets {value!r}, although the scenario declares a team reward"
                        )
                total += value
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


CHECKS: dict[str, Callable[..., str | None]] = {
    "check_parallel_api": check_parallel_api,
    "check_same_seed_same_episode": check_same_seed_same_episode,
    "check_faces_agree": check_faces_agree,
    "check_episode_limit": check_episode_limit,
    "check_reward_bounds": check_reward_bounds,
    "check_termination_rule": check_termination_rule,
}
"""Every check, in the order ``check_conformance`` runs them."""


def check_conformance(scenario: Scenario | ScenarioSpec | str, seed: int = 0) -> list[str]:
    """Run every check that applies to ``scenario`` with ``seed``; the names of those that ran, in order (a check
    that does not apply, such as the faces check of a scenario without a batched face, is left out)."""
    scenario = _as_scenario(scenario)
    return [name for name, check in CHECKS.items() if check(scenario, seed=seed) is None]


def check_scenario(
    spec: ScenarioSpec | str,
    *,
    params: st.SearchStrategy[dict[str, Any]] | Mapping[str, Any] | None = None,
    max_examples: int = 20,
    seed_strategy: st.SearchStrategy[int] | None = None,
) -> list[str]:
    """THE one call: ``check_conformance`` under Hypothesis over generated parameter sets and seeds.

    ``spec`` is a ``ScenarioSpec`` or a registered scenario id; ``params`` a strategy of parameter sets (or one
    mapping), by default the scenario's own ``scenario_params(spec)`` (just its parameters when it declares no
    strategies); ``seed_strategy`` defaults to ``st.integers(0, 2**31 - 1)``. A generated parameter set that the
    parallel env factory refuses with a ValueError, or whose generation itself raises ValueError, is rejected
    (``hypothesis.event("invalid: ...")``), never a failure; only the simplest failure is reported, as one
    AssertionError with Hypothesis's failing example (params, seed) in its notes. The settings keep the active
    Hypothesis profile's database and derandomization (``CI=true`` loads the ``ci`` profile). Returns the names of
    the checks that ran in at least one example.
    """
    spec = _as_spec(spec)
    if params is None:
        strategy = scenario_params(spec)
    elif isinstance(params, Mapping):
        strategy = st.just(dict(params))
    else:
        strategy = params
    strategy = _invalid_rejected(strategy)
    seeds = st.integers(0, 2**31 - 1) if seed_strategy is None else seed_strategy
    ran: set[str] = set()

    @settings(
        max_examples=max_examples,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
        report_multiple_bugs=False,  # one AssertionError (the simplest failure), not an ExceptionGroup
    )
    @given(params=strategy, seed=seeds)
    def conformance_example(params: dict[str, Any], seed: int) -> None:
        scenario = Scenario(spec, params)
        reason = _invalid_reason(scenario)
        if reason is not None:
            event(f"invalid: {reason}")
            reject()
        ran.update(check_conformance(scenario, seed=seed))

    # One example database entry (and one derandomized sequence) per scenario, as Hypothesis does for parametrized
    # tests; an unknown attribute to another Hypothesis version, which then shares one key across scenarios.
    conformance_example.hypothesis.inner_test._hypothesis_internal_add_digest = (
        f"pytest_marl.testing.check_scenario:{spec.id}".encode()
    )
    conformance_example()
    return [name for name in CHECKS if name in ran]


@st.composite
def _invalid_rejected(draw: st.DrawFn, strategy: st.SearchStrategy[dict[str, Any]]) -> dict[str, Any]:
    """``strategy``, with a draw that raises ValueError (a strategy that validates what it draws through the
    scenario's own parameter checks) rejected as an invalid parameter set too."""
    try:
        return draw(strategy)
    except ValueError as exc:
        event(f"invalid: {exc or type(exc).__name__} (while generating)")
        reject()


def _invalid_reason(scenario: Scenario) -> str | None:
    """The parallel factory's ValueError message when it refuses the parameters, else None."""
    try:
        env = scenario.make_parallel_env()
    except ValueError as exc:
        return str(exc) or type(exc).__name__
    env.close()
    return None
