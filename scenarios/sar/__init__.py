"""The seed paper's search-and-rescue scenario: two heterogeneous UAVs on a 20x20 grid searching for a target.

``SPECS`` is what the ``sar`` entry point registers. It imports nothing heavy: the faces are named as strings and
imported only when a case or ``pytest_marl.make_env("sar-v0")`` needs them.
"""

from __future__ import annotations

from pytest_marl.spec import ScenarioSpec

SAR_V0 = ScenarioSpec(
    id="sar-v0",
    parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
    batched_env="pytest_marl_scenarios.sar.torchrl_env:make_batched_env",
    replay="pytest_marl_scenarios.sar.replay:record_replay",
    strategies="pytest_marl_scenarios.sar.strategies:STRATEGIES",
    geometry="pytest_marl_scenarios.sar.params:geometry",
    params={},
    # Floors that any working policy clears (uniform random: 10% success, reward 3.1 on 200 episodes) and that a
    # degenerate one (an agent stuck against a wall) misses; cases tighten them in [tool.pytest_marl.thresholds].
    thresholds={"success_rate": ">= 0.05", "mean_episode_reward": ">= 1.0"},
    # the paper's measures: a shorter search is better, and success is every target verified before L_e
    metrics={"mean_episode_reward": "higher", "mean_episode_length": "lower", "success_rate": "higher"},
    description="seed paper, sec. 4.1: 20x20 grid, UAV_LR (4x2 view) + UAV_HR (1x1), one target, L_e = 70",
    # positions: each agent's observation is (x, y, flag) triples scaled to [0, 1] (pytest_marl.learn.POSITIONS_TAG)
    tags=("sar", "discrete", "grid", "positions"),
)

SPECS = [SAR_V0]
