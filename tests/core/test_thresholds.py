"""Threshold parsing, resolution order (scenario defaults, then config patterns in file order) and failure lines."""

from __future__ import annotations

import math

import pytest

from pytest_marl.core.thresholds import Threshold, parse_threshold, resolve_thresholds

SUMMARY = {
    "mean_episode_length": 50.0,
    "mean_episode_length_se": 1.5,
    "mean_episode_reward": 20.0,
    "mean_episode_reward_se": 2.0,
    "success_rate": 0.5,
    "success_rate_se": 0.035,
}


@pytest.mark.parametrize(
    ("text", "op", "value"), [(">= 0.5", ">=", 0.5), ("<=70", "<=", 70.0), ("> -1", ">", -1.0), ("< 1e3", "<", 1000.0)]
)
def test_parse(text: str, op: str, value: float) -> None:
    threshold = parse_threshold("success_rate", text, "here")
    assert (threshold.op, threshold.value) == (op, value)


def test_off_removes() -> None:
    assert parse_threshold("success_rate", " off ", "here") is None


@pytest.mark.parametrize("text", ["0.5", ">= half", "== 0.5", ">= nan", ">= inf", 0.5])
def test_bad_text_is_one_clear_sentence(text: object) -> None:
    with pytest.raises(ValueError, match="for success_rate in here"):
        parse_threshold("success_rate", text, "here")


def test_unknown_metric_lists_the_known_ones() -> None:
    with pytest.raises(
        ValueError, match=r"unknown metric 'reward'.*mean_episode_length, mean_episode_reward, success_rate"
    ):
        parse_threshold("reward", ">= 1", "here")


def test_a_miss_names_metric_value_se_threshold_and_gap() -> None:
    message = Threshold("mean_episode_length", "<=", 45.0, "config").fails(SUMMARY)
    assert message == "mean_episode_length 50 ± 1.5 missed threshold <= 45 by 5 (from config)"
    assert Threshold("mean_episode_length", "<=", 55.0).fails(SUMMARY) is None
    assert Threshold("success_rate", ">", 0.5).fails(SUMMARY) is not None  # strict comparison


def test_nan_always_misses() -> None:
    assert Threshold("success_rate", ">=", 0.0).fails({**SUMMARY, "success_rate": math.nan}) is not None


def test_resolution_order() -> None:
    overrides = {
        "sar-v0-*": {"success_rate": ">= 0.2", "mean_episode_length": "<= 60"},
        "sar-v0-sweep": {"success_rate": ">= 0.4", "mean_episode_reward": "off"},
        "other-v0-*": {"success_rate": ">= 0.99"},
    }
    defaults = {"success_rate": ">= 0.05", "mean_episode_reward": ">= 1"}
    chosen = {
        str(t)
        for t in resolve_thresholds(
            "sar-v0-sweep", scenario_defaults=defaults, scenario_id="sar-v0", overrides=overrides
        )
    }
    assert chosen == {"success_rate >= 0.4", "mean_episode_length <= 60"}
    chosen = {
        str(t)
        for t in resolve_thresholds(
            "sar-v0-random", scenario_defaults=defaults, scenario_id="sar-v0", overrides=overrides
        )
    }
    assert chosen == {"success_rate >= 0.2", "mean_episode_length <= 60", "mean_episode_reward >= 1"}


def test_budget_qualified_keys_hold_at_that_budget_only() -> None:
    overrides = {"sar-v0-ppo-*@paper": {"success_rate": ">= 0.3"}, "*@smoke": {"mean_episode_length": "<= 70"}}
    at_paper = {
        str(t)
        for t in resolve_thresholds(
            "sar-v0-ppo-basha", scenario_defaults={}, scenario_id="sar-v0", overrides=overrides, budget="paper"
        )
    }
    at_smoke = {
        str(t)
        for t in resolve_thresholds(
            "sar-v0-ppo-basha", scenario_defaults={}, scenario_id="sar-v0", overrides=overrides, budget="smoke"
        )
    }
    assert at_paper == {"success_rate >= 0.3"}
    assert at_smoke == {"mean_episode_length <= 70"}


def test_trial_distribution_metrics_can_be_gated() -> None:
    threshold = parse_threshold("trials_mean_episode_reward", ">= 5", "here")
    summary = {"trials_mean_episode_reward": 3.0, "trials_mean_episode_reward_se": 0.5}
    assert threshold.fails(summary) == "trials_mean_episode_reward 3 ± 0.5 missed threshold >= 5 by 2 (from here)"


def test_a_learning_threshold_is_the_learners_99_percent_prediction_bound_below_the_references() -> None:
    """By hand: 5 runs 7.5, 8.0, 8.5, 7.0, 8.0 have mean 7.8 and sd sqrt(1.3 / 4) = 0.5701; t(0.99, 4) = 3.7469, and
    sqrt(1/5 + 1/5) = 0.6325, so the bound for a 5-seed mean is 7.8 + 1.3510 = 9.151, rounded up to 9.2."""
    from pytest_marl.core.thresholds import learning_threshold, prediction_margin

    assert prediction_margin(math.sqrt(1.3 / 4), 5, 5) == pytest.approx(1.3510, abs=1e-4)
    value, why = learning_threshold([7.5, 8.0, 8.5, 7.0, 8.0], [12.5, 12.6, 12.4, 12.7, 12.3], seeds=5)
    assert value == 9.2 and "9.15 for the learner (99.0%)" in why
    # more runs measured: a narrower bound for the same spread (t(0.99, 11) = 2.718, sqrt(1/12 + 1/5) = 0.5323)
    assert prediction_margin(1.0, 12, 5) == pytest.approx(2.718 * 0.5323, abs=1e-3)
    # a learner whose bound reaches random's does not separate: no threshold, and the reason says so
    value, why = learning_threshold([11.0, 12.5, 10.5, 12.9, 11.8], [12.5, 12.6, 12.4, 12.7, 12.3], seeds=5)
    assert value is None and why.endswith("does not separate from the reference at this budget")
    assert learning_threshold([8.0], [12.0, 12.5], seeds=5)[0] is None
    # at alpha = 0.001 (the built-in learners' ci thresholds): t(0.999, 4) = 7.1732, 7.8 + 7.1732 x 0.3606 = 10.387
    assert (
        learning_threshold([7.5, 8.0, 8.5, 7.0, 8.0], [12.5, 12.6, 12.4, 12.7, 12.3], seeds=5, alpha=0.001)[0] == 10.4
    )


def test_the_thresholds_command_prints_what_each_stored_learner_baseline_supports(tmp_path, capsys):
    import shutil
    from pathlib import Path

    from pytest_marl.__main__ import main
    from pytest_marl.core.thresholds import learning_threshold
    from pytest_marl.evidence import baselines

    committed = Path(__file__).resolve().parents[2] / "baselines"
    for name in ("sar-v0-ppo-defaults@ci.json", "sar-v0-sac-defaults@ci.json", "sar-v0-random@ci.json"):
        shutil.copy(committed / name, tmp_path / name)
    assert main(["thresholds", "--budget", "ci", "--baselines", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2  # the learners; the reference policy's baseline has no re-training seeds to bound
    # the bound of the mean of the first seeds CI trains (5: the sequential test's first look, where a threshold
    # missed fails the case), from the baseline's 30
    for line, name, seeds in zip(lines, ("ppo", "sac"), (5, 5), strict=True):
        record = baselines.load(tmp_path / f"sar-v0-{name}-defaults@ci.json")
        assert len(record.final["lengths"]) == 30
        value, why = learning_threshold(
            record.final["lengths"], record.summary["reference_seeds_mean_episode_length"], seeds=seeds
        )
        assert line == f"sar-v0-{name}-defaults@ci: mean_episode_length <= {value:g} ({why})"
    assert main(["thresholds", "--budget", "long", "--baselines", str(tmp_path)]) == 0  # none at that budget
    assert capsys.readouterr().out == ""
