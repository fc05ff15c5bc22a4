"""Evaluation: statistics, episode accounting (team reward once per step) and seeding."""

from __future__ import annotations

import statistics

import pytest
import torch

from pytest_marl import get_scenario
from pytest_marl.core.stats import mean_and_se
from pytest_marl.evaluation import EvaluationResult, evaluate


class AlwaysUp:
    def reset(self, num_envs: int) -> None:
        self.num_envs = num_envs

    def act(self, observations):
        return {g: torch.zeros(obs.shape[:2], dtype=torch.int64) for g, obs in observations.items()}


def test_mean_and_se_match_the_statistics_module() -> None:
    values = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]
    mean, se = mean_and_se(values)
    assert mean == pytest.approx(statistics.mean(values))
    assert se == pytest.approx(statistics.stdev(values) / len(values) ** 0.5)


def test_summary() -> None:
    summary = EvaluationResult([70, 10, 70, 30], [0.0, 60.25, 0.5, 40.0], [False, True, False, True]).summary()
    assert summary["episodes"] == 4
    assert summary["mean_episode_length"] == 45
    assert summary["success_rate"] == 0.5
    assert summary["success_rate_se"] == pytest.approx((0.25 / 4) ** 0.5)


def test_episode_accounting_on_sar() -> None:
    # Both agents fly straight up from (10, 10): UAV_HR finds the target only if it sits in column 10 above it.
    result = evaluate(AlwaysUp(), get_scenario("sar-v0"), episodes=400, seed=3)
    assert 0 < sum(result.successes) < 400
    for length, reward, success in zip(result.lengths, result.rewards, result.successes):
        assert 1 <= length <= 70
        if success:
            assert length <= 10
            bonus = reward - (70 - length)  # the rest is UAV_LR's 0.25 per step, counted once per step
            assert 0 <= bonus <= 0.25 * length and (bonus / 0.25) == pytest.approx(round(bonus / 0.25))
        else:
            assert length == 70
            assert (reward / 0.25) == pytest.approx(round(reward / 0.25))


def test_same_seed_same_result_other_seed_other_result() -> None:
    from pytest_marl_algorithms.random_policy import RandomPolicy

    scenario = get_scenario("sar-v0")
    runs = [evaluate(RandomPolicy({"lr": 4, "hr": 4}, seed=s), scenario, 64, seed=s) for s in (1, 1, 2)]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_zero_episodes_is_rejected() -> None:
    with pytest.raises(ValueError, match="evaluation episodes must be >= 1"):
        evaluate(AlwaysUp(), get_scenario("sar-v0"), episodes=0, seed=0)
