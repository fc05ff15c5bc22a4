"""Built-in algorithms of pytest-marl, installed as the package ``pytest_marl_algorithms``.

The specs below are what the ``pytest_marl.algorithms`` entry points in ``pyproject.toml`` register, exactly as a
third party would register its own. They name each implementation as a ``"module:attr"`` string, so listing and
selecting cases imports no torch. One file per algorithm, readable top to bottom.
"""

from __future__ import annotations

from pytest_marl.spec import AlgorithmSpec

RANDOM = AlgorithmSpec(
    name="random",
    factory="pytest_marl_algorithms.random_policy:RandomAlgorithm",
    description="uniformly random actions for every agent (reference: the floor every learner must beat)",
    learns=False,
)

SWEEP = AlgorithmSpec(
    name="sweep",
    factory="pytest_marl_algorithms.sweep:SweepAlgorithm",
    description="scripted search: UAV_LR sweeps lanes, UAV_HR searches and goes to UAV_LR's cue (reference)",
    learns=False,
    requires=("sar",),
)

PPO = AlgorithmSpec(
    name="ppo",
    factory="pytest_marl_algorithms.ppo:PPO",
    description="Proximal Policy Optimisation, one actor-critic per agent group (torchrl ClipPPOLoss + GAE)",
    on_policy=True,
)

DQN = AlgorithmSpec(
    name="dqn",
    factory="pytest_marl_algorithms.dqn:DQN",
    description="DQN with Ape-X exploration and prioritized replay, one Q-network per agent group (torchrl DQNLoss)",
    on_policy=False,
)
