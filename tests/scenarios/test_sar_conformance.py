"""sar-v0 through the conformance library (pytest_marl.testing), over its generated family of parameter sets.

- ``check_scenario(SAR_V0)`` (the one call a user writes) passes over generated variations, by spec and by id;
- one property test per check over ``sar_params()`` and a seed, so a failure names
  the check: the PettingZoo API, the same seed replaying the same episode on both faces, the faces agreeing step by
  step, no episode past L_e and truncation exactly at L_e, every episode's team reward within
  [0, max_episode_reward], termination exactly when every target has been inside a UAV_HR's footprint;
- on the default parameters ``check_conformance`` runs every check (nothing is skipped for sar-v0).
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pytest_marl_scenarios.sar import SAR_V0
from pytest_marl_scenarios.sar.strategies import params as sar_params

from pytest_marl.api import Scenario
from pytest_marl.testing import (
    CHECKS,
    check_conformance,
    check_episode_limit,
    check_faces_agree,
    check_parallel_api,
    check_reward_bounds,
    check_same_seed_same_episode,
    check_scenario,
    check_termination_rule,
)

SEEDS = st.integers(0, 2**31 - 1)
CHEAP = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
"""PettingZoo-face checks: microseconds a step."""
BATCHED = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
"""Checks that step the torchrl face too (a fraction of a millisecond a step)."""


@st.composite
def small_grids(draw) -> dict:
    """3x3 to 5x5 grids with long episodes, where random walks verify every target (``sar_params(max_side=5)`` would
    mostly draw short episodes and 2x2 grids)."""
    width, height = draw(st.integers(3, 5)), draw(st.integers(3, 5))
    return {
        "grid_width": width,
        "grid_height": height,
        "episode_length": draw(st.integers(10, 60)),
        "n_lr": draw(st.integers(1, 2)),
        "n_hr": draw(st.integers(1, 2)),
        "lr_footprint": [draw(st.integers(1, width)), draw(st.integers(1, height))],
        "hr_footprint": [draw(st.integers(1, 2)), draw(st.integers(1, 2))],  # covers at most 4 of 9 or more cells
        "n_targets": draw(st.integers(1, 2)),
    }


def test_check_scenario_passes_over_generated_variations():
    assert check_scenario(SAR_V0, max_examples=10) == list(CHECKS)


def test_check_scenario_by_id_over_small_grids():
    assert check_scenario("sar-v0", params=small_grids(), max_examples=10) == list(CHECKS)


def test_check_conformance_on_the_defaults_runs_every_check():
    assert check_conformance(Scenario(SAR_V0)) == list(CHECKS)
    assert check_conformance(SAR_V0, seed=12345) == list(CHECKS)


@CHEAP
@given(sar_params(), SEEDS)
def test_parallel_api(params, seed):
    assert check_parallel_api(Scenario(SAR_V0, params), seed=seed) is None


@BATCHED
@given(sar_params(), SEEDS)
def test_same_seed_same_episode(params, seed):
    assert check_same_seed_same_episode(Scenario(SAR_V0, params), seed=seed) is None


@BATCHED
@given(sar_params(), SEEDS)
def test_faces_agree(params, seed):
    assert check_faces_agree(Scenario(SAR_V0, params), seed=seed) is None


@CHEAP
@given(sar_params(), SEEDS)
def test_episode_limit(params, seed):
    assert check_episode_limit(Scenario(SAR_V0, params), seed=seed) is None


@CHEAP
@given(sar_params(), SEEDS)
def test_reward_bounds(params, seed):
    assert check_reward_bounds(Scenario(SAR_V0, params), seed=seed) is None


@CHEAP
@given(sar_params(), SEEDS)
def test_termination_rule(params, seed):
    assert check_termination_rule(Scenario(SAR_V0, params), seed=seed, episodes=5) is None


@CHEAP
@given(small_grids(), SEEDS)
def test_termination_rule_on_small_grids(params, seed):
    """Terminations happen here, so the check compares them, not only their absence."""
    assert check_termination_rule(Scenario(SAR_V0, params), seed=seed, episodes=5) is None
