"""The ranking (``pytest_marl.evidence.ranking``) and the statistics it rests on, pinned on cases small enough to
compute by hand: which learner is best, the probability that a run of one beats a run of another with its interval,
and the share of bootstrap resamples in which each is the best."""

from __future__ import annotations

import pytest

from pytest_marl.core.stats import improvement_interval, probability_best
from pytest_marl.evidence.ranking import rankings, summary_lines


def test_the_interval_of_a_probability_of_improvement_is_its_bootstrap_by_hand():
    # x = [1, 3] against y = [2], lower is better: P = 0.5. Resampling x gives [1, 1] (P = 1) a quarter of the
    # time, [3, 3] (P = 0) a quarter, and a mix (P = 0.5) half: the 95% interval spans 0 to 1.
    assert improvement_interval([1.0, 3.0], [2.0], higher_is_better=False) == (0.0, 1.0)
    # every run of x shorter than every run of y: no resample changes it
    assert improvement_interval([1.0, 2.0], [3.0, 4.0], higher_is_better=False) == (1.0, 1.0)
    assert improvement_interval([1.0, 2.0], [3.0, 4.0], higher_is_better=True) == (0.0, 0.0)
    # seeded: the same runs give the same interval
    runs = ([5.0, 7.0, 6.0, 9.0], [6.5, 8.0, 7.5])
    assert improvement_interval(*runs) == improvement_interval(*runs)


def test_the_probability_of_being_best_splits_ties_and_follows_the_direction():
    assert probability_best([[1.0], [2.0]], higher_is_better=False) == [1.0, 0.0]
    assert probability_best([[1.0], [2.0]], higher_is_better=True) == [0.0, 1.0]
    assert probability_best([[1.0], [1.0]], higher_is_better=False) == [0.5, 0.5]
    # [1, 2] is best unless it resamples to [2, 2] (a quarter of the time), when it ties [2, 2]... which never moves
    shares = probability_best([[1.0, 2.0], [2.0, 2.0]], higher_is_better=False, resamples=20000)
    assert shares[0] == pytest.approx(0.875, abs=0.01) and shares[1] == pytest.approx(0.125, abs=0.01)


def row(case: str, values: list[float], reference: list[float] | None = None, budget: str = "ci") -> dict:
    return {
        "case": case,
        "scenario": "sar-v0",
        "budget": budget,
        "reference": "random",
        "runs": {
            "metric": "mean_episode_length",
            "higher_is_better": False,
            "values": values,
            "reference": reference or [],
        },
    }


def test_cases_are_ranked_best_first_with_the_reference_pooled_over_the_cases_it_was_played_beside():
    rows = {
        "a": row("sar-v0-ppo-defaults", [8.0, 9.0, 8.5], reference=[12.0, 12.5, 12.2]),
        "b": row("sar-v0-dqn-defaults", [7.0, 7.5, 8.0], reference=[12.1, 12.4, 12.3]),
        "c": row("sar-v0-ppo-basha", [20.0, 21.0], budget="long"),
    }
    by_budget = {r.budget: r for r in rankings(rows)}
    ci = by_budget["ci"]
    assert [e.name for e in ci.entries] == ["sar-v0-dqn-defaults", "sar-v0-ppo-defaults", "random (reference)"]
    assert len(ci.entries[2].values) == 6  # both cases' reference runs
    assert ci.improvement(0, 1) == pytest.approx(8.5 / 9)  # dqn's run shorter in 8 of 9 pairs, 1 tie
    assert ci.improvement(1, 2) == 1.0
    assert [e.name for e in by_budget["long"].entries] == ["sar-v0-ppo-basha"]


def test_the_summary_says_which_is_best_and_how_sure_and_stays_silent_without_several_runs():
    rows = {
        "a": row("sar-v0-ppo-defaults", [8.0, 9.0, 8.5], reference=[12.0, 12.5, 12.2]),
        "b": row("sar-v0-dqn-defaults", [7.0, 7.5, 8.0], reference=[12.1, 12.4, 12.3]),
    }
    text = "\n".join(summary_lines(rows))
    assert "sar-v0 at ci: mean_episode_length (lower is better)" in text
    assert "best: sar-v0-dqn-defaults" in text
    assert "with probability 0.94 [" in text  # 8.5 / 9, then its interval
    assert "#1" in text and "#3" in text  # every pair, by rank
    assert summary_lines({"a": row("sar-v0-ppo-basha", [20.0], budget="smoke")}) == []
