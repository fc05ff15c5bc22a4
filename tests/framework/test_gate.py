"""The regression gate: catches a real regression, never fires on an unchanged policy re-run with other seeds."""

from __future__ import annotations

import random

import pytest
from pytest_marl_algorithms.random_policy import RandomAlgorithm
from pytest_marl_algorithms.sweep import SweepAlgorithm

from pytest_marl import get_scenario
from pytest_marl.evaluation import evaluate
from pytest_marl.gate import DEFAULT_ALPHA, DEFAULT_MIN_EFFECT, compare, compare_samples


def test_a_sabotaged_policy_is_caught() -> None:
    scenario = get_scenario("sar-v0")
    baseline = evaluate(SweepAlgorithm(scenario, {}, 0).policy(), scenario, 200, seed=1)
    sabotaged = evaluate(RandomAlgorithm(scenario, {}, 0).policy(), scenario, 200, seed=2)
    reward = compare("mean_episode_reward", baseline.rewards, sabotaged.rewards)
    length = compare("mean_episode_length", baseline.lengths, sabotaged.lengths)
    assert reward.fails and length.fails
    # the message's numbers are the two evaluations' own, formatted as the gate formats them
    now, then = sabotaged.summary(), baseline.summary()
    worse_by = then["mean_episode_reward"] - now["mean_episode_reward"]
    assert reward.message == (
        f"mean_episode_reward regressed: {now['mean_episode_reward']:.4g} ± {now['mean_episode_reward_se']:.2g} now "
        f"vs {then['mean_episode_reward']:.4g} ± {then['mean_episode_reward_se']:.2g} in the baseline, "
        f"worse by {worse_by:.4g} (one-sided Welch p = {reward.p_value:.2g} for 'worse'; "
        f"a regression needs p < {DEFAULT_ALPHA:g} and a difference >= {DEFAULT_MIN_EFFECT['mean_episode_reward']:g})"
    )
    assert reward.p_value < DEFAULT_ALPHA and worse_by >= DEFAULT_MIN_EFFECT["mean_episode_reward"]
    # the other way round is an improvement, reported but never a failure
    better = compare("mean_episode_reward", sabotaged.rewards, baseline.rewards)
    assert better.verdict == "improved" and not better.fails


def test_no_false_alarm_on_re_runs_with_other_seeds() -> None:
    scenario = get_scenario("sar-v0")
    policy = RandomAlgorithm(scenario, {}, 0).policy()
    runs = [evaluate(policy, scenario, 200, seed=seed) for seed in range(40)]
    samples = [{"rewards": r.rewards, "lengths": r.lengths, "successes": [int(s) for s in r.successes]} for r in runs]
    alarms = sum(any(c.fails for c in compare_samples(a, b)) for a, b in zip(samples, samples[1:]))
    # 39 case-level comparisons at alpha = 0.01 (Bonferroni over the 3 metrics): about 0.4 alarms expected, and
    # 3 or more would happen by chance less than 1% of the time (benchmarks/gate_false_alarms.py measures the rate).
    assert alarms <= 2


def test_a_significant_but_tiny_difference_does_not_fail() -> None:
    rng = random.Random(0)
    baseline = [rng.gauss(10.0, 1.0) for _ in range(20000)]
    current = [rng.gauss(9.9, 1.0) for _ in range(20000)]
    comparison = compare("mean_episode_reward", baseline, current)
    assert comparison.p_value < 1e-6 and comparison.verdict == "unchanged"
    assert compare("mean_episode_reward", baseline, current, min_effect=0.05).fails


def test_direction_follows_the_metric() -> None:
    shorter = [40.0, 41.0, 39.0, 40.5] * 10
    longer = [60.0, 61.0, 59.0, 60.5] * 10
    assert compare("mean_episode_length", shorter, longer).fails
    assert compare("mean_episode_length", longer, shorter).verdict == "improved"


@pytest.mark.parametrize(
    ("metric", "baseline", "message"),
    [("reward", [1.0, 2.0], "unknown metric 'reward'"), ("success_rate", [1.0], "at least 2 samples on each side")],
)
def test_bad_input_is_one_sentence(metric: str, baseline: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        compare(metric, baseline, [1.0, 0.0])
