"""Conformance checks for a scenario: run them on your own scenario, over its generated parameter sets, in one call.

A scenario registered with pytest-marl promises more than "it imports": its PettingZoo face follows the Parallel
API, the same seed replays the same episode, its batched torchrl face (if any) agrees with the PettingZoo face step by
step, and the invariants its ``ScenarioStrategies`` declares hold. One call checks all of that under Hypothesis, over
the scenario's generated parameter sets and random seeds::

    from pytest_marl.testing import check_scenario

    def test_my_scenario_conforms():
        check_scenario("my-grid-v0")  # or the ScenarioSpec itself; params=<strategy> to narrow the family

The checks (each also runs on its own on one ``Scenario``, spec or registered id, and a seed; ``CHECKS`` names them
in order, ``check_conformance`` runs every one that applies and returns the names of those that ran):

- ``check_parallel_api``: PettingZoo's ``parallel_api_test`` and the types of an episode's outputs;
- ``check_same_seed_same_episode``: the same seed replays the same episode;
- ``check_faces_agree``: the batched face agrees with the PettingZoo face step by step;
- ``check_episode_limit``: no episode lasts past the declared limit, truncation comes exactly there;
- ``check_reward_bounds``: each episode's reward lies within the declared bounds;
- ``check_termination_rule``: the env terminates exactly when the declared rule says so;
- ``check_team_reward``: where ``team_reward`` says so, every agent of a team gets the same reward at each step.

A failure is an ``AssertionError`` of one sentence naming the check, the scenario id, its parameters and the seed.
Modules: ``driver`` (``check_scenario``) -> ``checks`` and ``invariants`` -> ``harness`` (seeded episodes). Importing
this package imports numpy and Hypothesis only; PettingZoo's test helpers, gymnasium and torch are imported when a
check needs them.
"""

from __future__ import annotations

from .checks import CHECKS, check_conformance, check_faces_agree, check_parallel_api, check_same_seed_same_episode
from .driver import check_scenario
from .invariants import check_episode_limit, check_reward_bounds, check_team_reward, check_termination_rule

__all__ = [
    "CHECKS",
    "check_conformance",
    "check_episode_limit",
    "check_faces_agree",
    "check_parallel_api",
    "check_reward_bounds",
    "check_same_seed_same_episode",
    "check_scenario",
    "check_team_reward",
    "check_termination_rule",
]
