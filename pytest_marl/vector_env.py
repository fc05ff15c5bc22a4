"""The batched face the suite builds for a scenario that registers only a PettingZoo ``ParallelEnv`` (or a
Gymnasium env, as a one-agent scenario): N copies of the env stepped as one torchrl ``EnvBase``.

A scenario needs nothing but ``parallel_env``; when its spec names no ``batched_env``, ``Scenario.make_batched_env``
returns a ``VectorParallelEnv`` in the key layout every built-in learner and the evaluator read (the same as
``sar-v0``'s own face; docs/scenarios.md draws it):

- agents are grouped as torchrl's PettingZoo wrapper groups them, by name prefix (``agent_0``, ``agent_1`` ->
  group ``agent``; ``lr_0``, ``hr_0`` -> ``lr``, ``hr``), a prefix whose agents differ in their spaces split into one
  group per agent; ``group_map`` names each group's agents in order;
- ``(group, "observation")``: ``(N, agents, size)`` float32, each agent's observation flattened
  (``gymnasium.spaces.flatten``: a Box as its entries, a Discrete one-hot); ``(group, "action")``: ``(N, agents)``
  int64 over the agents' ``Discrete`` actions, or ``(N, agents, size)`` float32 within a ``Box``'s bounds (a
  ``Bounded`` spec; an action that is not finite or lies outside them is refused with the agent and the bound named);
  ``("next", group, "reward")``: ``(N, agents, 1)``;
- ``done``, ``terminated``, ``truncated``: ``(N, 1)``, for the whole team: an environment is done when every agent
  is; ``terminated`` when it ended and some agent terminated (the evaluator's "success"), ``truncated`` otherwise.
  An agent that leaves early keeps its last observation and gets reward 0 until the environment is done; stepping a
  done environment changes nothing (the evaluator steps every environment until all are done).

- groups a fixed opponent plays (``ScenarioSpec.opponents``: ``opponents={group: policy}`` here) are not in the
  observation or action specs, so a learner never sees them; their agents act by that policy, and their rewards are
  still in the reward spec (``("next", group, "reward")``) for the evaluator to report each team's return. A random
  opponent draws from a generator per environment seeded with the environment's seeded reset.

Seeding (what ``check_faces_agree`` tests): ``set_seed(s)`` makes the next reset of environment i call
``reset(seed=s + i)``; later resets of it are unseeded and continue that env's own generator, as a PettingZoo env
does. (torchrl's ``PettingZooWrapper.set_seed`` seeds one reset only, and a batched wrapper over several such envs
gives them all the same seed.) Sub-envs are built once per (factory, parameters) and lent to each batched face
(``SUB_ENVS``): an evaluation that builds a 200-env face every time reuses the same 200 envs instead of building
and closing them again; a face gives its sub-envs back when it is closed or collected.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Callable, Hashable, Mapping
from typing import Any

import numpy as np
import torch
from pettingzoo import ParallelEnv
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

__all__ = ["SUB_ENVS", "GymnasiumAgent", "VectorParallelEnv", "group_agents", "gymnasium_env", "random_opponent"]

SUB_ENVS: dict[Hashable, list[Any]] = defaultdict(list)
"""Idle sub-envs, per (factory, parameters) key, waiting to be lent to the next batched face."""


def group_agents(env: Any) -> dict[str, list[str]]:
    """Group name -> agents, in ``possible_agents`` order: by name prefix (``name_<i>``, as torchrl groups), a
    prefix whose agents' observation or action spaces differ split into one group per agent."""
    prefixes: dict[str, list[str]] = {}
    for agent in env.possible_agents:
        match = re.fullmatch(r"(.+?)_?(\d+)", agent)
        prefixes.setdefault(match.group(1) if match else agent, []).append(agent)
    groups: dict[str, list[str]] = {}
    for prefix, agents in prefixes.items():
        spaces = {(repr(env.observation_space(a)), repr(env.action_space(a))) for a in agents}
        if len(spaces) == 1:
            groups[_key(prefix)] = agents
        else:
            groups.update({_key(a): [a] for a in agents})
    return groups


def _key(name: str) -> str:
    return re.sub(r"\W", "_", name)


class VectorParallelEnv(EnvBase):
    """``num_envs`` copies of a PettingZoo ``ParallelEnv`` as one torchrl env; see the module docstring."""

    batch_locked = True

    def __init__(
        self,
        make_env: Callable[[], Any],
        num_envs: int = 1,
        device: str | torch.device = "cpu",
        pool_key: Hashable | None = None,
        what: str = "the scenario",
        opponents: Mapping[str, str] | None = None,
        action_space: str | None = None,
    ) -> None:
        from gymnasium import spaces

        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self._what = what
        self._pool_key = pool_key
        pool = SUB_ENVS[pool_key] if pool_key is not None else []
        self.envs = [pool.pop() if pool else make_env() for _ in range(num_envs)]
        self._lent = pool_key is not None
        probe = self.envs[0]
        every_group = group_agents(probe)
        opponents = dict(opponents or {})
        unknown = sorted(set(opponents) - set(every_group))
        if unknown:
            raise ValueError(
                f"{what}: its teams name agent group(s) {', '.join(unknown)}, but its agents form the groups "
                f"{', '.join(every_group)}"
            )
        self.group_map = {g: agents for g, agents in every_group.items() if g not in opponents}
        self.opponent_map = {g: agents for g, agents in every_group.items() if g in opponents}
        self._every_group = every_group  # the learners' groups and the opponents', for rewards
        self._opponent_policy = {
            a: _opponent_policy(opponents[g], what) for g, agents in self.opponent_map.items() for a in agents
        }
        self._rngs = [np.random.default_rng(i) for i in range(num_envs)]
        self._opponent_obs: list[dict[str, Any]] = [{} for _ in range(num_envs)]
        self._agents = list(probe.possible_agents)
        self._spaces = {a: probe.observation_space(a) for a in self._agents}
        self._sizes = {a: int(spaces.flatdim(self._spaces[a])) for a in self._agents}
        self._action_spaces = {a: probe.action_space(a) for a in self._agents}
        kinds = {a: _action_kind(a, space, what) for a, space in self._action_spaces.items()}
        if action_space is not None:
            wrong = [a for a, kind in kinds.items() if kind != action_space]
            if wrong:
                raise ValueError(
                    f"{what} declares {action_space} actions (ScenarioSpec.action_space), but agent {wrong[0]!r} "
                    f"has action space {self._action_spaces[wrong[0]]}: declare action_space="
                    f"{kinds[wrong[0]]!r}, or register the env with {action_space} actions"
                )
        n = num_envs
        self._bounds = {  # continuous agents: (low, high) of their Box, float32 as the action entries are
            a: (space.low.astype(np.float32), space.high.astype(np.float32))
            for a, space in self._action_spaces.items()
            if kinds[a] == "continuous"
        }
        self._obs = {g: np.zeros((n, len(ag), self._sizes[ag[0]]), np.float32) for g, ag in self.group_map.items()}
        self._done = np.ones(n, dtype=bool)
        self._ended_terminated = np.zeros(n, dtype=bool)
        self._pending_seeds: list[int | None] = [None] * n
        self.observation_spec = Composite(
            {
                g: Composite(
                    observation=Unbounded((n, len(ag), self._sizes[ag[0]]), dtype=torch.float32, device=self.device),
                    shape=(n, len(ag)),
                )
                for g, ag in self.group_map.items()
            },
            shape=(n,),
        )
        self.action_spec = Composite(
            {
                g: Composite(action=self._action_entry(ag[0], (n, len(ag))), shape=(n, len(ag)))
                for g, ag in self.group_map.items()
            },
            shape=(n,),
        )
        self.reward_spec = Composite(
            {
                g: Composite(reward=Unbounded((n, len(ag), 1), device=self.device), shape=(n, len(ag)))
                for g, ag in every_group.items()
            },
            shape=(n,),
        )
        self.done_spec = Composite(
            done=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            terminated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            truncated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=self.device),
            shape=(n,),
        )

    def _action_entry(self, agent: str, shape: tuple[int, ...]) -> Any:
        """A group's action spec: ``Categorical`` over a ``Discrete`` space's actions ``(envs, agents)`` int64, or
        ``Bounded`` by a ``Box``'s bounds ``(envs, agents, size)`` float32."""
        if agent not in self._bounds:
            return Categorical(int(self._action_spaces[agent].n), shape=shape, dtype=torch.int64, device=self.device)
        low, high = (torch.from_numpy(b.reshape(-1)).expand(*shape, b.size) for b in self._bounds[agent])
        return Bounded(
            low.clone(), high.clone(), shape=(*shape, low.shape[-1]), dtype=torch.float32, device=self.device
        )

    def _agent_action(self, agent: str, value: np.ndarray, env: int) -> Any:
        """One agent's action for its PettingZoo env: an int of a ``Discrete`` space, or a float32 array of a
        ``Box``'s shape, checked to be finite and within the bounds."""
        space = self._action_spaces[agent]
        if agent not in self._bounds:
            return int(value.reshape(-1)[0])
        low, high = self._bounds[agent]
        action = np.asarray(value, dtype=np.float32).reshape(space.shape)
        if not np.isfinite(action).all():
            raise ValueError(
                f"{self._what}: agent {agent!r} (environment {env}) was given action {_text(action, True)}, which "
                f"is not finite; its actions must lie within [{_text(low)}, {_text(high)}]"
            )
        outside = (action < low) | (action > high)
        if outside.any():
            k = int(np.flatnonzero(outside.reshape(-1))[0])
            raise ValueError(
                f"{self._what}: agent {agent!r} (environment {env}) was given action {_text(action, True)}, whose "
                f"entry {k} ({action.reshape(-1)[k]:g}) is outside its bounds [{low.reshape(-1)[k]:g}, "
                f"{high.reshape(-1)[k]:g}]; its actions must lie within [{_text(low)}, {_text(high)}]"
            )
        return action

    # ------------------------------------------------------------------ torchrl's hooks

    def _set_seed(self, seed: int | None) -> None:
        self._pending_seeds = [None if seed is None else int(seed) + i for i in range(self.batch_size[0])]

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        n = self.batch_size[0]
        mask = np.ones(n, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(n).cpu().numpy()
        for i in np.flatnonzero(mask):
            seed, self._pending_seeds[i] = self._pending_seeds[i], None
            observations, _ = self.envs[i].reset(seed=seed)
            if seed is not None:
                self._rngs[i] = np.random.default_rng([seed, 1])  # the opponents' draws, apart from the env's own
            self._write_observations(i, observations)
            self._done[i] = self._ended_terminated[i] = False
        false = torch.zeros((n, 1), dtype=torch.bool, device=self.device)
        out: dict[str, Any] = {
            g: self._group_td(g, observation=torch.from_numpy(o.copy())) for g, o in self._obs.items()
        }
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = self.batch_size[0]
        actions = {
            g: tensordict.get((g, "action")).reshape(n, len(ag), -1).cpu().numpy() for g, ag in self.group_map.items()
        }
        everyone = self._every_group
        rewards = {g: np.zeros((n, len(ag), 1), np.float32) for g, ag in everyone.items()}
        was_done = self._done.copy()  # an environment already done stays so, with its ending, and changes nothing
        terminated = was_done & self._ended_terminated
        truncated = was_done & ~self._ended_terminated
        steps = [  # every action checked before any env steps, so a refused one leaves the batch as it was
            {
                a: self._agent_action(a, actions[g][i, k], i)
                for g, ag in self.group_map.items()
                for k, a in enumerate(ag)
                if a in env.agents
            }
            if not was_done[i]
            else None
            for i, env in enumerate(self.envs)
        ]
        for i, env in enumerate(self.envs):
            step = steps[i]
            if step is None:
                continue
            live = set(env.agents)
            for agent, policy in self._opponent_policy.items():
                if agent in live:
                    observation = self._opponent_obs[i].get(agent)
                    step[agent] = policy(agent, observation, env.action_space(agent), self._rngs[i])
            observations, reward, terms, truncs, _ = env.step(step)
            self._write_observations(i, observations)
            for g, ag in everyone.items():
                for k, agent in enumerate(ag):
                    rewards[g][i, k, 0] = float(reward.get(agent, 0.0))
            ended = all(terms.get(a, False) or truncs.get(a, False) for a in live) or not env.agents
            if ended:
                self._done[i] = True
                terminated[i] = self._ended_terminated[i] = any(terms.get(a, False) for a in live)
                truncated[i] = not terminated[i]
        out: dict[str, Any] = {
            g: self._group_td(g, observation=torch.from_numpy(o.copy()), reward=torch.from_numpy(rewards[g]))
            for g, o in self._obs.items()
        }
        out.update({g: self._group_td(g, reward=torch.from_numpy(rewards[g])) for g in self.opponent_map})
        term = torch.from_numpy(terminated).unsqueeze(-1)
        trunc = torch.from_numpy(truncated).unsqueeze(-1)
        out.update(done=term | trunc, terminated=term, truncated=trunc)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _write_observations(self, i: int, observations: dict[str, Any]) -> None:
        from gymnasium import spaces

        if self._opponent_policy:
            self._opponent_obs[i] = {a: observations[a] for a in self._opponent_policy if a in observations}

        for g, agents in self.group_map.items():
            for k, agent in enumerate(agents):
                if agent in observations:
                    space, value = self._spaces[agent], observations[agent]
                    if isinstance(space, spaces.Box):  # the common case, without flatten's dispatch
                        self._obs[g][i, k] = np.asarray(value).reshape(-1)
                    else:
                        self._obs[g][i, k] = spaces.flatten(space, value)

    def _group_td(self, group: str, **entries: torch.Tensor) -> TensorDict:
        agents = len(self._every_group[group])
        return TensorDict(entries, batch_size=(*self.batch_size, agents), device=self.device)

    # ------------------------------------------------------------------ lending the sub-envs

    def close(self, *, raise_if_closed: bool = True) -> None:
        self._give_back()
        super().close(raise_if_closed=False)

    def _give_back(self) -> None:
        if self.__dict__.get("_lent") and SUB_ENVS is not None:  # None: the interpreter is shutting down
            self._lent = False
            SUB_ENVS[self._pool_key].extend(self.envs)

    def __del__(self) -> None:
        self._give_back()


def random_opponent(agent: str, observation: Any, action_space: Any, rng: np.random.Generator) -> Any:
    """The ``"random"`` opponent: uniform over the agent's ``Discrete`` actions, or uniform within its ``Box``'s
    bounds, drawn from the environment's opponent generator (seeded with its seeded reset)."""
    from gymnasium import spaces

    if isinstance(action_space, spaces.Box):
        return rng.uniform(action_space.low, action_space.high).astype(action_space.dtype)
    return int(action_space.start + rng.integers(action_space.n))


def _action_kind(agent: str, space: Any, what: str) -> str:
    """``discrete`` for a ``Discrete`` space, ``continuous`` for a bounded ``Box``; one sentence for anything else."""
    from gymnasium import spaces

    if isinstance(space, spaces.Discrete):
        return "discrete"
    if isinstance(space, spaces.Box) and np.isfinite(space.low).all() and np.isfinite(space.high).all():
        return "continuous"
    raise ValueError(
        f"{what}: agent {agent!r} has action space {space}, but the suite's learners and evaluator act in Discrete "
        "spaces or Box spaces with finite bounds; register the env with such actions or wrap it"
    )


def _text(values: np.ndarray, every: bool = False) -> str:
    """A bound (one number where every entry has it) or an action, its entries to 4 significant digits."""
    entries = values.reshape(-1).tolist()
    if len(set(entries)) == 1 and not every:
        return f"{entries[0]:.4g}"
    return "(" + ", ".join(f"{v:.4g}" for v in entries) + ")"


def _opponent_policy(reference: str, what: str) -> Callable[..., Any]:
    if reference == "random":
        return random_opponent
    from .spec import resolve

    return resolve(reference, what=f"opponent of {what}")


class GymnasiumAgent(ParallelEnv):
    """A Gymnasium env as a one-agent PettingZoo ``ParallelEnv`` (agent ``agent_0``): a Gymnasium environment
    registered as a scenario is played and trained through this, and so through ``VectorParallelEnv``."""

    metadata: dict[str, Any] = {"name": "gymnasium_agent"}

    def __init__(self, env: Any) -> None:
        self.env = env
        self.render_mode = getattr(env, "render_mode", None)
        self.possible_agents = ["agent_0"]
        self.agents: list[str] = []

    def observation_space(self, agent: str) -> Any:
        return self.env.observation_space

    def action_space(self, agent: str) -> Any:
        return self.env.action_space

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        observation, info = self.env.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return {"agent_0": observation}, {"agent_0": info}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        observation, reward, terminated, truncated, info = self.env.step(actions["agent_0"])
        if terminated or truncated:
            self.agents = []
        wrap = lambda value: {"agent_0": value}  # noqa: E731
        return wrap(observation), wrap(float(reward)), wrap(bool(terminated)), wrap(bool(truncated)), wrap(info)

    def render(self) -> Any:
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def gymnasium_env(env_id: str, **kwargs: Any) -> GymnasiumAgent:
    """``gymnasium.make(env_id, **kwargs)`` as a one-agent ``ParallelEnv``: the ``parallel_env`` of a Gymnasium
    scenario, ``ScenarioSpec(id="example-cartpole-v1", parallel_env="pytest_marl.vector_env:gymnasium_env",
    params={"env_id": "CartPole-v1"})``."""
    import gymnasium

    return GymnasiumAgent(gymnasium.make(env_id, **kwargs))
