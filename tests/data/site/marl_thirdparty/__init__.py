"""A third-party algorithm package, as a user would write one: a light spec module plus the algorithms.

It is "installed" by the ``marl_thirdparty-0.1.dist-info`` folder beside it (what pip writes), whose
``entry_points.txt`` registers ``SPEC`` and ``LAB_PPO`` in the ``pytest_marl.algorithms`` group. Tests put this
folder on sys.path.
"""

from pytest_marl import AlgorithmSpec

SPEC = AlgorithmSpec(
    name="greedy_hr",
    factory="marl_thirdparty.algorithm:GreedyHR",
    description="third-party test learner: learns which way the verifier should drift",
)

LAB_PPO = AlgorithmSpec(
    name="lab_ppo",
    factory="marl_thirdparty.algorithm:LabPPO",
    description="third-party test learner: a lab's PPO variant (pytest-marl's ppo with batches of its own)",
    on_policy=True,
)
