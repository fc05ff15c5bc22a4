"""The play harness of the conformance checks: seeded episodes on a scenario's faces, and what a failure names.

- ``_as_scenario`` / ``_as_spec``: a check's subject given as a ``Scenario``, a ``ScenarioSpec`` or a registered id;
- ``_Subject``: the check, scenario, parameters and seed a failure names, and the guard that turns the scenario's own
  exceptions into the check's one-sentence ``AssertionError``;
- ``_play``: one episode on the PettingZoo face, reset with ``seed + episode``, driven by ``_RandomActions`` (seeded
  generators of the harness's own), every step recorded as a ``_Step``;
- ``_play_batched``: one episode on the batched torchrl face, driven by ``_BatchedActions``;
- ``_short``, ``_close``, ``_equal``, ``_step_cap``: how values are shown and compared, and how long an episode may run.

Importing this module imports numpy only; gymnasium and torch are imported when an episode is played.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from ..api import Scenario
from ..spec import ScenarioSpec
from ..strategies import ScenarioStrategies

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
    from ..plugin.registration import current_registry

    return current_registry().lookup("scenario", spec)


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


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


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


# ------------------------------------------------------------------------------------------------ the batched face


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
