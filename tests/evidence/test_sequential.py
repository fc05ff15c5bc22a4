"""The sequential test of a learner's re-trained seeds (``Budget.more_seeds_for``): the first look fails a case at
a fifth of alpha, passes it far from a regression, and otherwise asks for more seeds, which are then compared at
the rest of alpha (``gate.first_look``, ``gate.sequential_alpha``, ``gate.sequential_decision``)."""

from __future__ import annotations

import dataclasses
import random

import pytest

from pytest_marl.core.budgets import BUDGETS
from pytest_marl.core.case import Case
from pytest_marl.core.registry import default_registry
from pytest_marl.evidence import gate
from pytest_marl.evidence.baselines import Baseline, save


def ci_case(name: str = "ppo") -> Case:
    registry, ci = default_registry(), BUDGETS["ci"]
    return Case(
        scenario=ci.scenario(registry.scenarios["sar-v0"]),
        algorithm=registry.algorithms[name],
        hpo_method=registry.hpo_methods["defaults"],
        budget=ci,
        eval_episodes=ci.eval_episodes,
        seed=0,
        thresholds=(),
    )


def seeds(mean: float, count: int, rng: random.Random) -> dict[str, list[float]]:
    """``count`` seed means of a learner around ``mean`` (sd 0.5), with a reward and success that follow it."""
    lengths = [mean + rng.gauss(0.0, 0.5) for _ in range(count)]
    return {"lengths": lengths, "rewards": [20.0 - x for x in lengths], "successes": [0.9] * count}


def stored(case: Case, tmp_path, rng: random.Random) -> None:
    """A 30-seed baseline of ``case`` at 10 steps (sd 0.5), random 2 steps longer on the same episodes."""
    final = seeds(10.0, 30, rng)
    final["lengths"] = [10.0 + (x - sum(final["lengths"]) / 30) for x in final["lengths"]]  # mean exactly 10
    save(
        Baseline(
            case=case.id,
            scenario=case.scenario.id,
            algorithm=case.algorithm.name,
            hpo=case.hpo,
            budget=case.budget.name,
            unit="trial",
            samples={key: [] for key in ("rewards", "lengths", "successes")},  # no study at ci: no trials
            final=final,
            summary={
                "reference_seeds_mean_episode_length": [12.0] * 30,
                "reference_seeds_mean_reward": [8.0] * 30,
                "reference_seeds_success_rate": [0.3] * 30,
            },
            provenance={},
            scenario_params=dict(case.scenario.params),
        ),
        tmp_path,
    )


def test_the_decision_fails_passes_far_from_a_regression_and_else_asks_for_more() -> None:
    def comparison(p: float, fails: bool = False, alpha: float = 0.0016) -> gate.Comparison:
        return gate.Comparison(
            metric="mean_episode_length",
            verdict="regressed" if fails else gate.NO_CHANGE,
            baseline_mean=10.0,
            baseline_se=0.1,
            current_mean=10.5,
            current_se=0.2,
            p_value=p,
            message="",
            alpha=alpha,
        )

    assert gate.sequential_decision([comparison(0.001, fails=True)], 0.002) == "fail"
    assert gate.sequential_decision([comparison(0.5)], 0.002) == "pass"
    assert gate.sequential_decision([], 0.002) == "pass"
    # p 0.1 at the lead metric's 0.0016 is 0.125 at the look's 0.002: near enough to look again
    assert gate.sequential_decision([comparison(0.1)], 0.002) == gate.MORE
    # a metric at a tenth of the look's level: its p of 0.03 counts as 0.3, far
    assert gate.sequential_decision([comparison(0.03, alpha=0.0002)], 0.002) == "pass"


def test_the_looks_levels_sum_to_alpha_and_a_budget_without_more_seeds_keeps_alpha() -> None:
    case = ci_case()
    first = case.budget.seeds("ppo")
    assert case.budget.more_seeds("ppo") > 0
    assert gate.sequential_alpha(case, first, 0.01) == pytest.approx(0.002)
    assert gate.sequential_alpha(case, first + case.budget.more_seeds("ppo"), 0.01) == pytest.approx(0.008)
    assert sum(gate.SEQUENTIAL_SHARES) == pytest.approx(1.0)
    fixed = dataclasses.replace(case, budget=dataclasses.replace(case.budget, more_seeds_for={}))
    assert gate.sequential_alpha(fixed, first, 0.01) == 0.01
    assert case.budget.more_seeds("ppo", recording=True) == 0  # a baseline trains its seeds at once


def test_the_first_look_against_a_stored_baseline(tmp_path) -> None:
    case, rng = ci_case(), random.Random(0)
    stored(case, tmp_path, rng)
    settings = gate.gate_settings({})
    look = {}
    for label, mean in (("same", 10.0), ("a little worse", 10.5), ("much worse", 11.5)):
        current = seeds(mean, 5, random.Random(1))
        current["lengths"] = [x - sum(current["lengths"]) / 5 + mean for x in current["lengths"]]
        look[label] = gate.first_look(case, current, root=tmp_path, settings=settings)
    assert look == {"same": "pass", "a little worse": gate.MORE, "much worse": "fail"}
    # no stored baseline: nothing to decide, so no more seeds
    elsewhere = tmp_path / "none"
    assert gate.first_look(case, seeds(11.5, 5, rng), root=elsewhere, settings=settings) == "pass"


def test_the_first_look_fails_a_missed_threshold_without_more_seeds(tmp_path) -> None:
    from pytest_marl.core.thresholds import parse_threshold

    case = dataclasses.replace(ci_case(), thresholds=(parse_threshold("mean_episode_length", "<= 9", "test"),))
    assert gate.first_look(case, seeds(10.0, 5, random.Random(2)), root=tmp_path, settings=gate.gate_settings({})) == (
        "fail"
    )


def test_more_seeds_for_is_validated_in_one_sentence_and_a_baseline_must_hold_them() -> None:
    ci = BUDGETS["ci"]
    with pytest.raises(ValueError, match="more_seeds_for must map algorithm names to integers >= 1, the seeds added"):
        dataclasses.replace(ci, more_seeds_for={"ppo": 0})
    with pytest.raises(ValueError, match=r"baseline_seeds.ppo = 10 is fewer than the 15 seeds a run of it may"):
        dataclasses.replace(ci, more_seeds_for={"ppo": 10}, baseline_seeds={"ppo": 10})
    assert dataclasses.replace(ci, more_seeds_for={"ppo": 3}, baseline_seeds={}).more_seeds("ppo") == 3
    assert "10 more when the first are undecided against the baseline (sequential)" in ci.line()
