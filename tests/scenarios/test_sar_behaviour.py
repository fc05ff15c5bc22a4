"""``search_behaviour``: the cue-and-verify measures on policies whose search is known by construction."""

from __future__ import annotations

import pytest
import torch
from pytest_marl_scenarios.sar.behaviour import search_behaviour
from pytest_marl_scenarios.sar.params import UP

from pytest_marl import get_scenario
from pytest_marl.core.registry import default_registry


class AlwaysUp:
    """Both UAVs fly up from the centre side by side and then stay against the top wall."""

    def reset(self, num_envs: int) -> None:
        pass

    def act(self, observations):
        return {g: torch.full(o.shape[:-1], UP, dtype=torch.int64) for g, o in observations.items()}


def test_a_team_flying_up_together_is_cued_one_step_before_each_verification() -> None:
    """From (10, 10) both UAVs visit the 11 cells of column 10 up to the wall. The UAV_LR sees the row ahead of the
    UAV_HR's (its view is rows y-1..y), so every target the UAV_HR verifies was cued exactly one step before, and
    only targets in column 10 (10 of the 399 candidate cells) are verified."""
    scenario = get_scenario("sar-v0")
    result = search_behaviour(AlwaysUp(), scenario, episodes=2000, seed=3)
    # 11 cells in every episode but those verified on the way up, which end after fewer
    assert result.cells["lr"] == result.cells["hr"]
    assert 11.0 - 10 * result.success_rate <= result.cells["lr"] < 11.0
    assert result.success_without_cue == 0.0
    assert result.cue_to_verification == 1.0
    assert result.success_rate == pytest.approx(10 / 399, abs=0.012)
    assert result.success_rate <= result.cue_rate


def test_the_sweep_verifies_its_cues_and_random_does_not() -> None:
    """The scripted sweep keeps its UAV_HR beside its UAV_LR: nearly every cue is verified; a uniformly random team
    verifies few of its cues and covers fewer cells per agent."""
    scenario = get_scenario("sar-v0")
    algorithms = default_registry().algorithms
    sweep = search_behaviour(algorithms["sweep"].load()(scenario, {}, 0).policy(), scenario, 300, 1)
    random = search_behaviour(algorithms["random"].load()(scenario, {}, 0).policy(), scenario, 300, 1)
    assert sweep.success_after_cue > 0.85 > 0.3 > random.success_after_cue
    assert sweep.cells["lr"] > random.cells["lr"] + 5
    assert 0 < random.cue_rate < sweep.cue_rate


def test_a_scenario_without_screeners_gets_one_sentence() -> None:
    scenario = get_scenario("example-mpe-spread-v0")
    with pytest.raises(ValueError, match="sar-family scenarios"):
        search_behaviour(AlwaysUp(), scenario, episodes=2)
