"""Example scenarios that nobody here wrote: real PettingZoo environments registered with nothing but a
``parallel_env`` factory, trained and evaluated through the batched face the suite builds for them
(``pytest_marl.vector_env``). They show what registering your own environment takes: a ``ScenarioSpec`` like these.

- ``example-mpe-spread-v0``: MPE's ``simple_spread_v4`` (package ``mpe2``), three agents covering three
  landmarks, discrete actions; rewards are partly individual (``team_reward=False``), episodes always run to
  ``max_cycles``.
- ``example-mpe-spread-continuous-v0``: the same with ``continuous_actions=True``: each agent's action is five
  forces in [0, 1] (a ``Box``), so only the learners that act in continuous actions get cases on it (``ppo``,
  ``a2c``, ``pg``, ``a3c``, ``impala`` and ``appo`` with a bounded Gaussian policy, ``sac`` in its continuous form).
- ``example-cartpole-v1``: Gymnasium's ``CartPole-v1`` as a one-agent scenario
  (``pytest_marl.vector_env.gymnasium_env``); its episodes end by termination when the pole falls, so its "success
  rate" is a failure rate: gate on reward.
- ``example-mpe-tag-v0``: MPE's ``simple_tag_v4`` (predator-prey), a competitive env of two teams: two predators
  (group ``adversary``, paid +10 each time one touches the prey) against one prey (group ``agent``, -10 per touch and
  a penalty for leaving the arena). The learner plays the prey against predators that act at random
  (``opponents``): its cases gate the prey's return and report the predators', and the HPO objective is the prey's.
- ``example-kaz-v0``: Butterfly's Knights Archers Zombies (``pettingzoo[butterfly]``, pygame): two archers and two
  knights, heterogeneous agents in two groups as the seed paper's UAVs are, who can die before the episode ends.

Their ids carry the prefix ``example-`` so that they never take a name a user publishes (an installed package's
``mpe-spread-v0`` is that package's).
Each is registered only where its package is installed (``pip install "pytest-marl[examples]"``), and is tagged
``example``: ``pytest --marl-suite`` runs it only when ``--marl-scenarios`` names it.
"""

from __future__ import annotations

import importlib.util
from typing import Any

from pytest_marl.spec import ScenarioSpec


def make_spread(**params: Any) -> Any:
    from mpe2 import simple_spread_v4

    return simple_spread_v4.parallel_env(**{"continuous_actions": False, **params})


def make_tag(**params: Any) -> Any:
    from mpe2 import simple_tag_v4

    return simple_tag_v4.parallel_env(**{"continuous_actions": False, **params})


def make_kaz(**params: Any) -> Any:
    from pettingzoo.butterfly import knights_archers_zombies_v11
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class SpawnClockReset(BaseParallelWrapper):
        """KAZ's ``reset`` leaves its zombie-spawn clock running from the episode before (pettingzoo 1.28), so a
        reused env replays a seed differently from a fresh one; this resets the clock too."""

        def reset(self, seed: int | None = None, options: dict | None = None) -> Any:
            self.env.unwrapped.zombie_spawn_interval.reset()
            return self.env.reset(seed=seed, options=options)

    return SpawnClockReset(knights_archers_zombies_v11.parallel_env(**params))


MPE_SPREAD_V0 = ScenarioSpec(
    id="example-mpe-spread-v0",
    parallel_env="pytest_marl_scenarios.examples:make_spread",
    params={"N": 3, "max_cycles": 25, "local_ratio": 0.5},
    team_reward=False,
    description="example: MPE simple_spread_v4 (mpe2), 3 agents and 3 landmarks, discrete actions, 25 steps",
    tags=("example", "discrete"),
)

MPE_SPREAD_CONTINUOUS_V0 = ScenarioSpec(
    id="example-mpe-spread-continuous-v0",
    parallel_env="pytest_marl_scenarios.examples:make_spread",
    params={"N": 3, "max_cycles": 25, "local_ratio": 0.5, "continuous_actions": True},
    team_reward=False,
    # each agent's action: five forces in [0, 1] (none, left, right, down, up), Box(0, 1, (5,))
    action_space="continuous",
    description="example: MPE simple_spread_v4 (mpe2) with continuous actions, 3 agents and 3 landmarks, 25 steps",
    tags=("example", "continuous"),
)

MPE_TAG_V0 = ScenarioSpec(
    id="example-mpe-tag-v0",
    parallel_env="pytest_marl_scenarios.examples:make_tag",
    params={"num_good": 1, "num_adversaries": 2, "num_obstacles": 1, "max_cycles": 25},
    # the predators share their reward; the one prey has its own: each team's agents get the team's reward
    team_reward=True,
    teams={"prey": ("agent",), "predators": ("adversary",)},
    # zero-sum in the touches: the learner plays the prey against random predators, and is judged by the prey's return
    opponents={"predators": "random"},
    description="example: MPE simple_tag_v4 (mpe2), the learner's prey against 2 random predators, 25 steps",
    tags=("example", "discrete", "competitive"),
)

KAZ_V0 = ScenarioSpec(
    id="example-kaz-v0",
    parallel_env="pytest_marl_scenarios.examples:make_kaz",
    params={"num_archers": 2, "num_knights": 2, "max_cycles": 100, "max_zombies": 4},
    team_reward=False,
    description="example: Butterfly Knights Archers Zombies, 2 archers + 2 knights (two agent types), 100 steps",
    tags=("example", "discrete"),
)


CARTPOLE_V1 = ScenarioSpec(
    id="example-cartpole-v1",
    parallel_env="pytest_marl.vector_env:gymnasium_env",
    params={"env_id": "CartPole-v1"},
    # the longer the pole stays up the better; its "success" (terminated before the limit) is the pole falling
    metrics={"mean_episode_reward": "higher", "mean_episode_length": "higher"},
    description="example: Gymnasium CartPole-v1 as a one-agent scenario (reward = steps balanced, up to 500)",
    tags=("example", "discrete", "gymnasium"),
)


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # a parent package is missing
        return False


SPECS = [
    spec
    for spec, module in (
        (CARTPOLE_V1, "gymnasium"),
        (MPE_SPREAD_V0, "mpe2"),
        (MPE_SPREAD_CONTINUOUS_V0, "mpe2"),
        (MPE_TAG_V0, "mpe2"),
        (KAZ_V0, "pygame"),
    )
    if _installed(module)
]
"""What the ``examples`` entry point registers: the examples whose packages are installed."""
