"""A third-party algorithm package, as a user would write one: a light spec module plus the algorithm.

It is "installed" by the ``marl_thirdparty-0.1.dist-info`` folder beside it (what pip writes), whose
``entry_points.txt`` registers ``SPEC`` in the ``pytest_marl.algorithms`` group. Tests put this folder on sys.path.
"""

from pytest_marl import AlgorithmSpec

SPEC = AlgorithmSpec(
    name="greedy_hr",
    factory="marl_thirdparty.algorithm:GreedyHR",
    description="third-party test learner: learns which way the verifier should drift",
)
