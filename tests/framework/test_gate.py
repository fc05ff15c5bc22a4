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
        f"over 200 vs 200 samples, worse by {worse_by:.4g} (one-sided Welch p = {reward.p_value:.2g} for 'worse'; "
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


def _study(rng: random.Random, shift: float = 0.0, trials: int = 4) -> dict[str, list[float]]:
    """One simulated HPO study's trial samples: every trial's mean reward is the algorithm's level, plus its own
    training noise (sd 0.5), plus the luck of the evaluation episodes that all trials of the study share (sd 1.6,
    what 50 episodes of sd 11 give); each trial reports that 1.6 as its standard error."""
    shared = rng.gauss(0, 1.6)
    rewards = [5.0 + shift + shared + rng.gauss(0, 0.5) for _ in range(trials)]
    return {"rewards": rewards, "rewards_se": [1.6] * trials}


def test_trials_sharing_their_evaluation_episodes_do_not_false_alarm() -> None:
    """Re-seeded studies of an unchanged learner: a Welch test over trial means alone takes the episode set's luck
    for a regression (the tracker's issue 12: 10% false alarms); counting the shared variance keeps the rate under
    alpha. The shared term is what makes the difference: without the ``_se`` samples the rate is far higher."""
    rng = random.Random(0)
    studies = [_study(rng) for _ in range(400)]
    pairs = list(zip(studies[::2], studies[1::2], strict=True))
    counted = sum(compare_samples(b, c, alpha=0.05)[0].fails for b, c in pairs) / len(pairs)
    ignored = sum(
        compare_samples({"rewards": b["rewards"]}, {"rewards": c["rewards"]}, alpha=0.05)[0].fails for b, c in pairs
    ) / len(pairs)
    assert counted <= 0.05 < 0.15 < ignored, (counted, ignored)


def test_trial_comparisons_say_how_many_training_runs_each_side_had() -> None:
    rng = random.Random(1)
    comparison = compare_samples(_study(rng, trials=5), _study(rng, shift=-9.0, trials=4), unit="training run")[0]
    assert comparison.fails and comparison.current_n == 4 and comparison.baseline_n == 5
    assert "over 4 vs 5 training runs (each side's SE includes its shared evaluation episodes)" in comparison.message


def test_without_shared_variance_the_test_is_scipys_welch() -> None:
    from scipy import stats

    from pytest_marl.stats import worse_p_value

    a, b = [1.0, 2.0, 3.5, 4.0], [0.0, 1.0, 2.0, 2.5, 1.5]
    assert worse_p_value(a, b, True) == pytest.approx(stats.ttest_ind(b, a, equal_var=False, alternative="less").pvalue)
    # a shared variance only widens the comparison
    assert worse_p_value(a, b, True, 0.5, 0.5) > worse_p_value(a, b, True)


def test_a_baseline_recorded_without_standard_errors_is_given_the_current_sides() -> None:
    rng = random.Random(2)
    baseline, current = _study(rng), _study(rng)
    both = compare_samples(baseline, current)[0]
    old = compare_samples({"rewards": baseline["rewards"]}, current)[0]
    assert old.p_value == pytest.approx(both.p_value)


def _seeds(rng: random.Random, mean: float, n: int) -> dict:
    """A learner's re-trained best on ``n`` seeds: each seed's mean episode length (spread 0.6 between seeds)."""
    return {"lengths": [rng.gauss(mean, 0.6) for _ in range(n)]}


def test_a_learners_re_trained_best_is_a_second_family_at_half_the_level() -> None:
    """Trials that learn nothing (as most of a wide search region's draws do) cannot show that the best
    configuration got worse; its re-training seeds can. The gate compares both, each at alpha / 2."""
    from pytest_marl.gate import compare_case

    rng = random.Random(3)
    trials = {"lengths": [16.4, 16.6, 16.5, 16.3], "lengths_se": [0.2] * 4}
    worse = compare_case(
        trials, trials, baseline_final=_seeds(rng, 11.0, 5), current_final=_seeds(rng, 14.0, 5), unit="trial"
    )
    assert [(c.family, c.fails) for c in worse] == [("trials", False), ("final", True)]
    assert worse[1].message.startswith("re-trained best: mean_episode_length regressed:")
    assert "over 5 vs 5 re-training seeds" in worse[1].message and "p < 0.005 " in worse[1].message
    # one seed on a side (the smoke budget's): only the trials are compared, at the full level
    alone = compare_case(
        trials, trials, baseline_final=_seeds(rng, 11.0, 1), current_final=_seeds(rng, 14.0, 5), unit="trial"
    )
    assert [c.family for c in alone] == ["trials"] and "p < 0.01 " in alone[0].message
    # a reference policy has no re-trained best, whatever it is handed
    assert [c.family for c in compare_case(trials, trials, current_final=_seeds(rng, 14.0, 5))] == [""]


def test_re_training_seeds_of_an_unchanged_learner_do_not_false_alarm() -> None:
    from pytest_marl.gate import compare_case

    rng = random.Random(4)
    trials = {"lengths": [16.4, 16.6, 16.5], "lengths_se": [0.2] * 3}
    pairs = 400
    alarms = sum(
        any(
            c.fails
            for c in compare_case(
                trials, trials, baseline_final=_seeds(rng, 12.0, 3), current_final=_seeds(rng, 12.0, 3), unit="trial"
            )
        )
        for _ in range(pairs)
    )
    assert alarms / pairs <= DEFAULT_ALPHA, alarms


def test_the_gate_reads_the_scenarios_declared_metrics_and_directions() -> None:
    """A scenario's ``metrics`` say what is gated and which way is better: on a CartPole-like declaration a longer
    episode is an improvement and success is not compared; undeclared, only the reward is."""
    from pytest_marl.metrics import declared
    from pytest_marl.spec import ScenarioSpec

    pole = ScenarioSpec(
        id="pole-v0",
        parallel_env="a:b",
        metrics={"mean_episode_reward": "higher", "mean_episode_length": "higher"},
    )
    baseline = {"rewards": [20.0, 22.0, 21.0, 23.0], "lengths": [20, 22, 21, 23], "successes": [1, 1, 1, 1]}
    current = {"rewards": [200.0, 210.0, 190.0, 205.0], "lengths": [200, 210, 190, 205], "successes": [0, 0, 0, 0]}
    verdicts = {c.metric: c.verdict for c in compare_samples(baseline, current, metrics=declared(pole))}
    assert verdicts == {"mean_episode_reward": "improved", "mean_episode_length": "improved"}
    # with sar-v0's measures the same change regressed on length and success
    usual = {c.metric: c.verdict for c in compare_samples(baseline, current)}
    assert usual["mean_episode_length"] == "regressed" and usual["success_rate"] == "regressed"
    bare = ScenarioSpec(id="bare-v0", parallel_env="a:b")
    assert [m.name for m in declared(bare)] == ["mean_episode_reward"]
    with pytest.raises(ValueError, match=r"metrics of 'bad-v0' must map .* to 'higher' or 'lower'.*'longer'"):
        ScenarioSpec(id="bad-v0", parallel_env="a:b", metrics={"mean_episode_length": "longer"})
