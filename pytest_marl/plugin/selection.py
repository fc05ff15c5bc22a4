"""Which cases a suite run has: the scenarios x algorithms x HPO methods asked for (or the project's defaults), at one
budget, each with its seed, thresholds, robustness plan and reference, and a skip reason for each pair that cannot run.

Pure logic: ``select_cases(registry, selection)`` reads a ``Selection`` (the command line's selection options and
the project's settings, gathered once by ``Selection.from_config``) and a registry, and imports neither torch nor
the runner. Bad input is a ``SelectionError``: one sentence naming what was wrong and what would be valid, which the
session raises as a ``pytest.UsageError``. Tested directly in ``tests/plugin/test_selection.py``.
"""

from __future__ import annotations

import dataclasses
import fnmatch
import json
from collections.abc import Iterable, Mapping
from typing import Any

from ..core import options
from ..core.budgets import Budget
from ..core.case import Case, case_id, stable_seed
from ..core.registry import Registry
from ..core.thresholds import resolve_thresholds
from ..spec import ScenarioSpec


class SelectionError(ValueError):
    """A selection that names what does not exist or cannot run together, in one sentence."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class Selection:
    """What one suite run asks for. Empty name lists mean the defaults: the project's ``[tool.pytest_marl]`` lists,
    else every registered scenario but the examples, every algorithm but the variants, and the budget's HPO methods
    (else every one that searches)."""

    budget: str
    """The budget profile's name (``--marl-budget``)."""
    budgets: Mapping[str, Budget]
    """Every known profile: the built-ins with the project's ``[tool.pytest_marl.budgets]``."""
    scenarios: tuple[str, ...] = ()
    algorithms: tuple[str, ...] = ()
    hpo_methods: tuple[str, ...] = ()
    settings: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """The project's ``[tool.pytest_marl]`` table (scenario and algorithm lists, thresholds, robustness)."""
    episodes: int | None = None
    """Evaluation episodes per case (``--marl-episodes``); None: the budget's."""
    variations: tuple[str, ...] = ()
    """``--marl-variation`` JSON objects of scenario parameters, as given."""
    variation_count: int | None = None
    """``--marl-variations``: generated variations per case; None: the project's robustness settings."""
    seed: int = 0
    """``--marl-seed``: every case's seed derives from it and the case id alone."""

    @classmethod
    def from_config(cls, config: Any) -> Selection:
        from .config import project_budget_table, project_settings

        return cls(
            budget=config.getoption(options.BUDGET_OPTION),
            budgets=project_budget_table(config),
            scenarios=tuple(split_names(config.getoption(options.SCENARIOS_OPTION))),
            algorithms=tuple(split_names(config.getoption(options.ALGORITHMS_OPTION))),
            hpo_methods=tuple(split_names(config.getoption(options.HPO_OPTION))),
            settings=project_settings(config),
            episodes=config.getoption(options.EPISODES_OPTION),
            variations=tuple(config.getoption(options.VARIATION_OPTION)),
            variation_count=config.getoption(options.VARIATIONS_OPTION),
            seed=config.getoption(options.SEED_OPTION),
        )


def select_cases(registry: Registry, selection: Selection) -> tuple[list[Case], dict[str, str]]:
    """The selected cases in order (scenario, then algorithm, then HPO method), and a skip reason for each case whose
    algorithm cannot run on its scenario (a capability the spec declares)."""
    settings = selection.settings
    # what runs without a selection option: the project's [tool.pytest_marl] scenarios / algorithms lists, else
    # every registered one but the example scenarios (tag "example"), which run only when named
    default_scenarios = settings.get("scenarios") or [
        sid for sid, spec in sorted(registry.scenarios.items()) if not opt_in(registry, sid, spec)
    ]
    scenarios = pick(
        options.SCENARIOS_OPTION,
        list(selection.scenarios) or default_scenarios,
        registry.scenarios,
        "scenario",
        source=None if selection.scenarios else "[tool.pytest_marl] scenarios",
    )
    # ... and every registered algorithm but the variants (``variant_of``), which run only when named
    default_algorithms = settings.get("algorithms") or [
        name for name, spec in sorted(registry.algorithms.items()) if spec.variant_of is None
    ]
    algorithms = pick(
        options.ALGORITHMS_OPTION,
        list(selection.algorithms) or default_algorithms,
        registry.algorithms,
        "algorithm",
        source=None if selection.algorithms else "[tool.pytest_marl] algorithms",
    )
    if selection.algorithms:  # a named algorithm that can act in none of the chosen scenarios would run nothing
        for name in algorithms:
            algorithm = registry.algorithms[name]
            if not any(algorithm.acts_in(registry.scenarios[sid]) for sid in scenarios):
                kinds = ", ".join(sorted({registry.scenarios[sid].action_space for sid in scenarios}))
                raise SelectionError(
                    f"{options.ALGORITHMS_OPTION} {name}: it acts in {' and '.join(algorithm.action_spaces)} actions "
                    f"only, and every chosen scenario ({', '.join(scenarios)}) has {kinds} actions, so it has no "
                    f"case; choose a scenario with {' or '.join(algorithm.action_spaces)} actions, or leave it out"
                )
    if selection.budget not in selection.budgets:
        raise SelectionError(
            f"{options.BUDGET_OPTION}: unknown profile {selection.budget!r}; known: {', '.join(selection.budgets)}"
        )
    budget = selection.budgets[selection.budget]
    # without --marl-hpo: the budget's methods (ci: defaults), else every registered method that searches
    hpo_methods = pick(
        options.HPO_OPTION,
        list(selection.hpo_methods)
        or list(budget.hpo_methods)
        or [name for name, method in sorted(registry.hpo_methods.items()) if method.searches],
        registry.hpo_methods,
        "HPO method",
        source=None if selection.hpo_methods else f"budget {budget.name!r} hpo_methods",
    )
    searching = [name for name in hpo_methods if registry.hpo_methods[name].searches]
    if budget.trials == 0 and searching:
        raise SelectionError(
            f"{options.HPO_OPTION} {','.join(searching)}: the {budget.name!r} budget has no study (trials = 0), "
            f"so there is nothing to search; its learner cases train the configuration "
            f"({options.HPO_OPTION} defaults), or give {options.BUDGET_OPTION} smoke (or another budget with "
            f"trials) to tune"
        )
    reference = None
    if budget.reference:
        if budget.reference not in registry.algorithms:
            raise SelectionError(
                f"budget {budget.name!r} compares learners with {budget.reference!r}, which is not a registered "
                f"algorithm; registered: {', '.join(sorted(registry.algorithms))}"
            )
        reference = registry.algorithms[budget.reference]
    episodes = selection.episodes
    if episodes is None:
        episodes = budget.eval_episodes
        if not 1 <= episodes <= options.MAX_EVAL_EPISODES:
            raise SelectionError(
                f"budget {budget.name!r} asks for {episodes:,} evaluation episodes per case: it must be between "
                f"1 and {options.MAX_EVAL_EPISODES:,} (or give {options.EPISODES_OPTION}=E)"
            )
    overrides = settings.get("thresholds", {})
    robustness_settings = settings.get("robustness", {})
    explicit = [variation_json(text) for text in selection.variations]
    check_explicit_variations(explicit, [registry.scenarios[s] for s in scenarios])
    count = selection.variation_count
    if count is not None and count < 0:
        raise SelectionError(f"{options.VARIATIONS_OPTION} must be >= 0 (got {count})")
    cases, skips = [], {}
    for scenario_id in scenarios:
        scenario = budget.scenario(registry.scenarios[scenario_id])
        for name in algorithms:
            algorithm = registry.algorithms[name]
            if not algorithm.acts_in(scenario):
                continue  # not generated: --marl-list says which algorithms act in which kind of action space
            for hpo in hpo_methods if algorithm.learns else [None]:
                cid = case_id(scenario_id, name, hpo)
                try:
                    defaults = scenario.thresholds if budget.gate_learners or not algorithm.learns else {}
                    thresholds = resolve_thresholds(
                        cid,
                        scenario_defaults=defaults,
                        scenario_id=scenario_id,
                        overrides=overrides,
                        budget=budget.name,
                        budget_thresholds=budget.thresholds,
                    )
                    plan = robustness_plan(
                        cid,
                        budget=budget.name,
                        settings=robustness_settings,
                        count=count,
                        explicit=explicit,
                        scenario=scenario,
                    )
                except ValueError as exc:
                    raise SelectionError(str(exc)) from None
                cases.append(
                    Case(
                        scenario=scenario,
                        algorithm=algorithm,
                        hpo_method=registry.hpo_methods[hpo] if hpo else None,
                        budget=budget,
                        eval_episodes=episodes,
                        seed=stable_seed(selection.seed, cid),
                        thresholds=tuple(thresholds),
                        robustness=plan,
                        reference=reference if algorithm.learns else None,
                    )
                )
                reason = algorithm.skip_reason(scenario)
                if reason:
                    skips[cid] = reason
    return cases, skips


def split_names(values: Iterable[str]) -> list[str]:
    """``["ppo,dqn", "sac"]`` (an option given twice, comma lists) -> ``["ppo", "dqn", "sac"]``."""
    return [name.strip() for value in values for name in value.split(",") if name.strip()]


def pick(option: str, asked: list[str], known: Mapping[str, Any], what: str, source: str | None = None) -> list[str]:
    """``asked`` (from ``option``, or from the project's ``source`` list) in order without repeats, or every known
    one when nothing is asked; an unknown name is a ``SelectionError`` listing the known ones."""
    if not asked:
        return sorted(known)
    unknown = [name for name in asked if name not in known]
    if unknown:
        raise SelectionError(
            f"{source or option}: unknown {what} {', '.join(repr(n) for n in unknown)}; "
            f"known {what}s: {', '.join(sorted(known)) or 'none registered'}"
        )
    return list(dict.fromkeys(asked))


def variation_json(text: str) -> dict[str, Any]:
    """One ``--marl-variation`` value: a JSON object of scenario parameters."""
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise SelectionError(
            f"{options.VARIATION_OPTION} {text!r} is not JSON ({exc}); give an object of scenario parameters, "
            "for example '{\"grid_width\": 15}'"
        ) from None
    if not isinstance(value, dict):
        raise SelectionError(f"{options.VARIATION_OPTION} must be a JSON object of scenario parameters, not {text!r}")
    return value


def check_explicit_variations(explicit: list[dict[str, Any]], scenarios: list[ScenarioSpec]) -> None:
    """A variation the user asked for by hand must be one every selected scenario can build: else a
    ``SelectionError`` with the scenario's own reason (a drawn variation that cannot be built is filtered instead)."""
    if not explicit:
        return
    from ..strategies import valid_variation

    for overrides in explicit:
        for scenario in scenarios:
            reason = valid_variation(scenario, {**scenario.params, **overrides})
            if reason is not None:
                raise SelectionError(
                    f"{options.VARIATION_OPTION} '{json.dumps(overrides, sort_keys=True)}': scenario {scenario.id} "
                    f"cannot be built with it ({reason}); give only parameters it accepts, with valid values"
                )


def robustness_plan(
    case: str,
    *,
    budget: str,
    settings: Mapping[str, Any],
    count: int | None,
    explicit: list[dict[str, Any]],
    scenario: ScenarioSpec,
) -> Any:
    """The case's ``robustness.RobustnessPlan`` (None when nothing is declared: robustness.py and Hypothesis stay
    unimported); a ``ValueError`` names a variation family the scenario does not have."""
    if not settings and not explicit:
        return None
    from ..run.robustness import resolve_plan
    from ..strategies import strategies_of

    if explicit and not settings:
        settings = {"*": {"vary": ["explicit"]}}
    plan = resolve_plan(case, budget=budget, settings=settings, count=count, explicit=explicit)
    if plan is not None and not plan.explicit:
        found = strategies_of(scenario)
        known = sorted(found.variations) if found is not None else []
        unknown = [family for family in plan.families if family not in known]
        if unknown:
            raise ValueError(
                f"{plan.source}: scenario {scenario.id} has no variation famil{'ies' if len(unknown) > 1 else 'y'} "
                f"{', '.join(map(repr, unknown))}; it has: {', '.join(known) or 'none (its spec names no strategies)'}"
            )
    return plan


def unmatched_keys(settings: Mapping[str, Any], registry: Registry, budgets: Iterable[str]) -> list[str]:
    """The keys of a ``[tool.pytest_marl.thresholds]``-style table that match no case of any registered scenario,
    algorithm and HPO method at any budget (so a key is not reported merely because this run selects fewer)."""
    ids = [
        case_id(scenario, name, hpo)
        for scenario in registry.scenarios
        for name, algorithm in registry.algorithms.items()
        for hpo in (registry.hpo_methods if algorithm.learns else [None])
    ]
    budgets = list(budgets)
    unmatched = []
    for pattern in settings:
        if "@" in pattern:
            found = any(fnmatch.fnmatchcase(f"{cid}@{budget}", pattern) for cid in ids for budget in budgets)
        else:
            found = any(fnmatch.fnmatchcase(cid, pattern) for cid in ids)
        if not found:
            unmatched.append(pattern)
    return unmatched


def opt_in(registry: Registry, scenario_id: str, spec: Any) -> bool:
    """Whether a scenario runs only when named: tagged ``example`` (every one of the specs, where two collide)."""
    collision = registry.collision("scenario", scenario_id)
    specs = collision.specs if collision is not None else (spec,)
    return all("example" in each.tags for each in specs)


def collision_line(registry: Registry, case: Case) -> str | None:
    """The line naming both sources of a name the case uses that two entry points registered, or None."""
    names = [("scenario", case.scenario.id), ("algorithm", case.algorithm.name)]
    if case.hpo:
        names.append(("hpo_method", case.hpo))
    if case.reference is not None:
        names.append(("algorithm", case.reference.name))
    for kind, key in names:
        collision = registry.collision(kind, key)
        if collision is not None:
            return collision.message
    return None
