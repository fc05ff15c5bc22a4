"""Case selection (``pytest_marl.plugin.selection``) as pure logic: a ``Selection`` and a registry in, the cases out,
without a pytest run. What runs by default, what a name list keeps, each bad input's one sentence, and seeds that
do not depend on what else was selected (so not on which xdist worker runs a case)."""

from __future__ import annotations

import dataclasses

import pytest

from pytest_marl.core.budgets import BUDGETS
from pytest_marl.core.case import stable_seed
from pytest_marl.core.registry import Registry, default_registry
from pytest_marl.plugin.selection import (
    Selection,
    SelectionError,
    pick,
    select_cases,
    split_names,
    unmatched_keys,
    variation_json,
)


@pytest.fixture(scope="module")
def registry() -> Registry:
    return default_registry()


def ids(cases) -> list[str]:
    return [case.id for case in cases]


def test_by_default_every_scenario_but_the_examples_and_every_algorithm_but_the_variants(registry) -> None:
    cases, _ = select_cases(registry, Selection(budget="smoke", budgets=BUDGETS))
    assert {case.scenario.id for case in cases} == {"sar-v0"}  # the example-* scenarios run only when named
    names = {case.algorithm.name for case in cases}
    assert "ppo" in names and "sweep" in names and "random" in names
    assert not names & {"dqn_vdn", "dqn_qmix", "dqn_recurrent", "ppo_search"}  # variants: only when named
    # smoke tunes with every method that searches; a reference policy has no HPO axis
    assert "sar-v0-ppo-basha" in ids(cases) and "sar-v0-ppo-random" in ids(cases)
    assert "sar-v0-ppo-defaults" not in ids(cases)
    assert "sar-v0-sweep" in ids(cases) and not any(i.startswith("sar-v0-sweep-") for i in ids(cases))
    assert all(case.reference is None for case in cases)  # smoke has no reference policy


def test_the_ci_budget_trains_the_configuration_beside_its_reference(registry) -> None:
    cases, _ = select_cases(registry, Selection(budget="ci", budgets=BUDGETS, algorithms=("ppo", "sweep")))
    assert ids(cases) == ["sar-v0-ppo-defaults", "sar-v0-sweep"]
    ppo, sweep = cases
    assert ppo.reference is not None and ppo.reference.name == "random" and sweep.reference is None
    assert ppo.scenario.params["grid_width"] == 5  # the budget's grid


def test_names_keep_their_order_without_repeats() -> None:
    assert split_names(["ppo,dqn", " sac ", "", "ppo"]) == ["ppo", "dqn", "sac", "ppo"]
    known = {"a": 1, "b": 2, "c": 3}
    assert pick("--x", ["c", "a", "c"], known, "thing") == ["c", "a"]
    assert pick("--x", [], known, "thing") == ["a", "b", "c"]


def test_cases_come_scenario_then_algorithm_then_method_in_the_order_asked(registry) -> None:
    selection = Selection(budget="smoke", budgets=BUDGETS, algorithms=("sweep", "ppo"), hpo_methods=("random", "basha"))
    assert ids(select_cases(registry, selection)[0]) == ["sar-v0-sweep", "sar-v0-ppo-random", "sar-v0-ppo-basha"]


def test_a_case_seed_depends_on_the_seed_and_its_id_alone(registry) -> None:
    alone = select_cases(registry, Selection(budget="smoke", budgets=BUDGETS, algorithms=("ppo",), seed=5))[0]
    among = select_cases(registry, Selection(budget="smoke", budgets=BUDGETS, algorithms=("dqn", "ppo"), seed=5))[0]
    seeds = {case.id: case.seed for case in among}
    assert all(seeds[case.id] == case.seed == stable_seed(5, case.id) for case in alone)
    other = select_cases(registry, Selection(budget="smoke", budgets=BUDGETS, algorithms=("ppo",), seed=6))[0]
    assert [c.seed for c in other] != [c.seed for c in alone]


@pytest.mark.parametrize(
    ("selection", "message"),
    [
        (
            {"algorithms": ("ppo", "nope")},
            r"--marl-algorithms: unknown algorithm 'nope'; known algorithms: a2c, a3c, .*, sweep$",
        ),
        ({"scenarios": ("sar-v9",)}, r"--marl-scenarios: unknown scenario 'sar-v9'; known scenarios: .*sar-v0"),
        ({"hpo_methods": ("grid",)}, r"--marl-hpo: unknown HPO method 'grid'; known HPO methods: basha, defaults"),
        ({"budget": "huge"}, r"--marl-budget: unknown profile 'huge'; known: ci, smoke, examples, paper"),
        (
            {"budget": "ci", "hpo_methods": ("basha",)},
            r"--marl-hpo basha: the 'ci' budget has no study \(trials = 0\), so there is nothing to search",
        ),
        ({"variations": ("{bad",)}, r"--marl-variation '\{bad' is not JSON .*give an object of scenario parameters"),
        ({"variations": ("[1]",)}, r"--marl-variation must be a JSON object of scenario parameters, not '\[1\]'"),
        (
            {"variations": ('{"grid_width": -3}',)},
            r"--marl-variation '\{\"grid_width\": -3\}': scenario sar-v0 cannot be built with it \(",
        ),
        ({"variation_count": -1}, r"--marl-variations must be >= 0 \(got -1\)"),
        (
            {"settings": {"algorithms": ["ppo", "ppo2"]}},
            r"\[tool.pytest_marl\] algorithms: unknown algorithm 'ppo2'",
        ),
    ],
)
def test_a_bad_selection_is_one_sentence_naming_what_is_valid(registry, selection, message) -> None:
    request = Selection(**{"budget": "smoke", "budgets": BUDGETS, **selection})
    with pytest.raises(SelectionError, match=message) as raised:
        select_cases(registry, request)
    assert "\n" not in str(raised.value)


def test_the_projects_lists_are_the_default_and_the_options_win(registry) -> None:
    settings = {"algorithms": ["sweep"], "scenarios": ["sar-v0"]}
    assert ids(select_cases(registry, Selection(budget="smoke", budgets=BUDGETS, settings=settings))[0]) == [
        "sar-v0-sweep"
    ]
    chosen = Selection(budget="smoke", budgets=BUDGETS, settings=settings, algorithms=("random",))
    assert ids(select_cases(registry, chosen)[0]) == ["sar-v0-random"]


def test_an_algorithm_that_cannot_run_on_a_scenario_is_selected_with_its_skip_reason(registry) -> None:
    selection = Selection(
        budget="smoke", budgets=BUDGETS, scenarios=("example-mpe-spread-v0",), algorithms=("ppo_search", "sweep")
    )
    cases, skips = select_cases(registry, selection)
    assert "example-mpe-spread-v0-sweep" in ids(cases)
    assert "sar" in skips["example-mpe-spread-v0-sweep"]  # the sweep needs the search-and-rescue scenario
    assert "example-mpe-spread-v0-ppo_search-basha" not in skips  # its memory is off there, its critic is not


def test_thresholds_of_the_project_reach_only_the_cases_they_name(registry) -> None:
    settings = {"thresholds": {"sar-v0-sweep": {"mean_episode_length": "<= 60"}}}
    cases, _ = select_cases(
        registry, Selection(budget="smoke", budgets=BUDGETS, settings=settings, algorithms=("sweep", "random"))
    )
    by_id = {case.id: [str(t) for t in case.thresholds] for case in cases}
    assert any("<= 60" in t for t in by_id["sar-v0-sweep"])
    assert not any("<= 60" in t for t in by_id["sar-v0-random"])


def test_a_key_matching_no_case_at_any_budget_is_unmatched(registry) -> None:
    table = {"sar-v0-sweep": {}, "sar-v0-*": {}, "sar-v0-ppo-basha@smoke": {}, "sar-v0-swep": {}, "x@smoke": {}}
    assert unmatched_keys(table, registry, BUDGETS) == ["sar-v0-swep", "x@smoke"]


def test_a_budget_with_a_reference_that_is_not_registered_is_refused(registry) -> None:
    budgets = {**BUDGETS, "odd": dataclasses.replace(BUDGETS["ci"], name="odd", reference="oracle")}
    with pytest.raises(SelectionError, match=r"budget 'odd' compares learners with 'oracle', which is not a regis"):
        select_cases(registry, Selection(budget="odd", budgets=budgets))


def test_a_variation_is_a_json_object() -> None:
    assert variation_json('{"grid_width": 15}') == {"grid_width": 15}
