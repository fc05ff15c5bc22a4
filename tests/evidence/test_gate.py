"""The regression gate: catches a real regression, never fires on an unchanged policy re-run with other seeds."""

from __future__ import annotations

import random
import re

import pytest
from pytest_marl_algorithms.random_policy import RandomAlgorithm
from pytest_marl_algorithms.sweep import SweepAlgorithm

from pytest_marl import get_scenario
from pytest_marl.core.metrics import BY_NAME
from pytest_marl.evaluation import evaluate
from pytest_marl.evidence.gate import (
    DEFAULT_ALPHA,
    DEFAULT_MIN_EFFECT,
    check_case,
    compare,
    compare_samples,
    gate_settings,
    reference_failure,
)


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
    assert comparison.p_value < 1e-6 and comparison.verdict == "below the minimum effect"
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


def test_without_common_episode_variance_the_test_is_scipys_welch() -> None:
    from scipy import stats

    from pytest_marl.core.stats import worse_p_value

    a, b = [1.0, 2.0, 3.5, 4.0], [0.0, 1.0, 2.0, 2.5, 1.5]
    assert worse_p_value(a, b, higher_is_better=True) == pytest.approx(
        stats.ttest_ind(b, a, equal_var=False, alternative="less").pvalue
    )
    # a shared variance only widens the comparison
    assert worse_p_value(a, b, higher_is_better=True, baseline_common=0.5, current_common=0.5) > worse_p_value(
        a, b, higher_is_better=True
    )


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
    from pytest_marl.evidence.gate import compare_case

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
    from pytest_marl.evidence.gate import compare_case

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
    from pytest_marl.core.metrics import declared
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


def test_a_difference_short_of_its_bar_says_no_significant_change_with_p_and_the_bar() -> None:
    """Not "unchanged": a test that does not reach its bar shows no change at that level, which is weaker than
    showing there was none. The message carries the p-value and the bar it was held to."""
    baseline = [10.0, 11.0, 9.0, 10.5, 9.5]
    current = [10.4, 11.2, 9.6, 10.9, 9.9]  # worse by 0.4, p about 0.27
    comparison = compare("mean_episode_length", baseline, current, alpha=0.005)
    assert comparison.verdict == "no significant change" and not comparison.fails
    assert comparison.alpha == 0.005
    assert re.search(r"mean_episode_length no significant change: .* p = 0\.\d+ for 'worse'", comparison.message)
    assert "a regression needs p < 0.005 and a difference >= " in comparison.message


def test_the_case_note_names_the_comparison_closest_to_its_bar(tmp_path) -> None:
    from pytest_marl.evidence.baselines import Baseline, save

    base = {"rewards": [1.0, 1.2, 0.8, 1.1, 0.9], "lengths": [60.0, 61.0, 59.0, 60.5, 59.5], "successes": [1] * 5}
    save(
        Baseline(
            case="c",
            scenario="sar-v0",
            algorithm="sweep",
            hpo=None,
            budget="ci",
            samples=base,
            summary={},
            provenance={},
        ),
        tmp_path,
    )
    now = {"rewards": [1.0, 1.2, 0.8, 1.1, 0.9], "lengths": [61.0, 62.0, 60.0, 61.5, 60.5], "successes": [1] * 5}
    check = check_case(
        root=tmp_path, case_id="c", scenario_id="sar-v0", scenario_params={}, budget="ci", unit="episode", samples=now
    )
    assert check.status == "no significant change", check.note
    # the lengths came closest (worse by 1.0); alpha 0.01 over the 2 metrics with samples' spread (successes: none)
    closest = r"closest to its bar: mean_episode_length p = [\d.e-]+ for 'worse' against p < 0\.00\d+"
    assert re.search(closest, check.note)


def test_a_learner_that_does_not_beat_the_reference_fails_with_one_sentence() -> None:
    summary = {
        "reference": "random",
        "reference_metric": "mean_episode_length",
        "mean_episode_length": 66.81,
        "reference_mean_episode_length": 66.69,
        "reference_seeds_mean_episode_length": [66.0, 67.0, 66.5, 66.9, 67.05],
        "reference_p_mean_episode_length": 0.66,
    }
    sentence = reference_failure(summary, 0.01)
    assert sentence is not None
    assert sentence.startswith(
        "mean_episode_length 66.81 over 5 training runs is not significantly better than random's 66.69 on the same "
        "episodes (one-sided Welch p = 0.66; the bar: p < 0.01)"
    )
    assert reference_failure({**summary, "reference_p_mean_episode_length": 0.004}, 0.01) is None
    assert reference_failure({"mean_episode_length": 60.0}, 0.01) is None  # not run beside a reference


def test_the_reference_rule_is_on_by_default_and_the_project_can_spare_cases() -> None:
    assert gate_settings({}).holds_to_reference("sar-v0-a2c-basha", "long")
    assert not gate_settings({"beat_reference": False}).holds_to_reference("sar-v0-a2c-basha", "long")
    spared = gate_settings({"reference_exempt": ["sar-v0-a2c-*@long", "sar-v0-sac-*"]})
    assert not spared.holds_to_reference("sar-v0-a2c-basha", "long")
    assert spared.holds_to_reference("sar-v0-a2c-basha", "ci")
    assert not spared.holds_to_reference("sar-v0-sac-defaults", "ci")
    with pytest.raises(ValueError, match=r"reference_exempt must be a list of case-id patterns"):
        gate_settings({"reference_exempt": "sar-v0-*"})
    with pytest.raises(ValueError, match=r"beat_reference must be true or false \(got 'no'\)"):
        gate_settings({"beat_reference": "no"})


def test_the_prediction_test_is_students_t_with_the_baselines_degrees_of_freedom() -> None:
    """By hand: baseline 1, 2, 3 (mean 2, sd 1), one current value 4, lower is better: t = 2 / sqrt(1 + 1/3) =
    1.7321 with 2 degrees of freedom, whose upper tail is (1 - t / sqrt(t^2 + 2)) / 2 = 0.11270."""
    from pytest_marl.core.stats import prediction_p_value

    assert prediction_p_value([1.0, 2.0, 3.0], [4.0], higher_is_better=False) == pytest.approx(0.112702, abs=1e-6)
    assert prediction_p_value([1.0, 2.0, 3.0], [4.0], higher_is_better=True) == pytest.approx(1 - 0.112702, abs=1e-6)
    assert prediction_p_value([2.0, 2.0], [2.5], higher_is_better=False) == 0.0  # no spread: any worse value


def test_the_lead_metric_is_tested_at_most_of_alpha_and_the_others_share_the_rest() -> None:
    """A weighted Bonferroni split: with the three sar-v0 metrics at alpha 0.01 the length gets 0.008 and the reward
    and success rate 0.001 each (the levels sum to alpha); a metric compared alone gets the whole alpha; a scenario
    that does not gate the length leads with its first metric."""
    from pytest_marl.core.metrics import BY_NAME, GATED
    from pytest_marl.evidence.gate import alpha_split

    assert alpha_split(GATED, 0.01) == pytest.approx(
        {"mean_episode_reward": 0.001, "mean_episode_length": 0.008, "success_rate": 0.001}
    )
    assert alpha_split([BY_NAME["success_rate"]], 0.01) == {"success_rate": 0.01}
    two = alpha_split([BY_NAME["mean_episode_reward"], BY_NAME["success_rate"]], 0.01)
    assert two == pytest.approx({"mean_episode_reward": 0.008, "success_rate": 0.002})
    both = {"rewards": [1.0, 2.0, 3.0], "lengths": [4.0, 5.0, 6.0], "successes": [0.1, 0.2, 0.3]}
    levels = {c.metric: c.alpha for c in compare_samples(both, both, alpha=0.01)}
    assert levels == pytest.approx({"mean_episode_reward": 0.001, "mean_episode_length": 0.008, "success_rate": 0.001})


def test_a_small_grids_partial_regression_fails_when_the_floor_is_a_share_of_the_lead() -> None:
    """By hand: the baseline's seeds 10.0 +- 0.1 beside random's 11.8 (a lead of 1.8 steps); now 10.5 +- 0.1, worse
    by 0.5 at p far below the bar. Under the metric's 1-step minimum effect that is "below the minimum effect"; with
    the floor at 0.2 of the lead (0.36 steps) it regressed, and the message says where its floor came from."""
    from pytest_marl.evidence.gate import leads_over_reference

    base = [9.9, 10.1, 10.0, 9.95, 10.05]
    now = [10.4, 10.6, 10.5, 10.45, 10.55]
    reference = {"lengths": [11.7, 11.9, 11.8, 11.75, 11.85]}
    leads = leads_over_reference({"lengths": base}, reference, [BY_NAME["mean_episode_length"]])
    assert leads == {"mean_episode_length": pytest.approx(1.8)}
    plain = compare_samples({"lengths": base}, {"lengths": now}, unit="training run")
    assert [c.verdict for c in plain] == ["below the minimum effect"]
    scaled = compare_samples({"lengths": base}, {"lengths": now}, unit="training run", leads=leads)
    assert [c.verdict for c in scaled] == ["regressed"] and scaled[0].min_effect == pytest.approx(0.36)
    assert "a difference >= 0.36 (0.2 of the baseline's lead over the reference, 1.8)" in scaled[0].message
    # a learner behind its reference (a negative lead) keeps the metric's own minimum effect
    behind = compare_samples({"lengths": base}, {"lengths": now}, leads={"mean_episode_length": -1.0})
    assert behind[0].min_effect == 1.0
    # the same share of the reward's lead: higher is better, so the lead is mine - theirs
    reward = leads_over_reference({"rewards": [5.0, 6.0]}, {"rewards": [3.0, 3.0]}, [BY_NAME["mean_episode_reward"]])
    assert reward == {"mean_episode_reward": pytest.approx(2.5)}


def test_min_effect_lead_is_a_gate_setting_with_one_sentence_for_a_bad_value() -> None:
    assert gate_settings({}).min_effect_lead == 0.2
    assert gate_settings({"min_effect_lead": 0.5}).min_effect_lead == 0.5
    with pytest.raises(ValueError, match=r"min_effect_lead must be a number >= 0, a share of the learner's lead"):
        gate_settings({"min_effect_lead": -1})


def test_check_case_caps_the_re_trained_seeds_floor_from_the_stored_baselines_reference(tmp_path) -> None:
    """The stored baseline's own reference seeds set the floor (``lead_fraction``, which ``judge_baseline`` passes
    for a learner that repeats under a seed); without it the metric's min_effect holds."""
    from pytest_marl.evidence.baselines import Baseline, save

    trials = {"rewards": [1.0, 1.1], "lengths": [10.0, 10.1], "successes": [0.5, 0.5]}
    base = [9.9, 10.1, 10.0, 9.95, 10.05]
    save(
        Baseline(
            case="c",
            scenario="sar-v0",
            algorithm="ppo",
            hpo=None,
            budget="ci",
            unit="trial",
            samples=trials,
            final={"lengths": base, "rewards": [1.0] * 5, "successes": [0.5] * 5},
            summary={"reference_seeds_mean_episode_length": [11.7, 11.9, 11.8, 11.75, 11.85]},
            provenance={},
        ),
        tmp_path,
    )
    now = {"lengths": [10.4, 10.6, 10.5, 10.45, 10.55], "rewards": [1.0] * 5, "successes": [0.5] * 5}
    common = dict(root=tmp_path, case_id="c", scenario_id="sar-v0", scenario_params={}, budget="ci", unit="trial")
    plain = check_case(**common, samples=trials, final=now)
    assert not plain.failures
    assert {c.metric: c.verdict for c in plain.comparisons}["mean_episode_length"] == "below the minimum effect"
    scaled = check_case(**common, samples=trials, final=now, lead_fraction=0.2)
    assert scaled.status == "regressed", scaled.note
    assert "0.2 of the baseline's lead over the reference, 1.8" in scaled.failures[0]
