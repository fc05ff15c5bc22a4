"""The Hypothesis driver of the conformance checks: ``check_scenario``, every check over generated parameter sets.

``check_scenario(spec)`` runs ``check_conformance`` under Hypothesis over the scenario's generated parameter sets (or
a strategy or mapping of one's own) and random seeds; a parameter set the scenario refuses with a ValueError is
rejected as invalid, never a failure, and only the simplest failure is reported.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hypothesis import HealthCheck, event, given, reject, settings
from hypothesis import strategies as st

from ..api import Scenario
from ..spec import ScenarioSpec
from ..strategies import scenario_params
from .checks import CHECKS, check_conformance
from .harness import _as_spec


def check_scenario(
    spec: ScenarioSpec | str,
    *,
    params: st.SearchStrategy[dict[str, Any]] | Mapping[str, Any] | None = None,
    max_examples: int = 20,
    seed_strategy: st.SearchStrategy[int] | None = None,
) -> list[str]:
    """THE one call: ``check_conformance`` under Hypothesis over generated parameter sets and seeds.

    ``spec`` is a ``ScenarioSpec`` or a registered scenario id; ``params`` a strategy of parameter sets (or one
    mapping), by default the scenario's own ``scenario_params(spec)`` (just its parameters when it declares no
    strategies); ``seed_strategy`` defaults to ``st.integers(0, 2**31 - 1)``. A generated parameter set that the
    parallel env factory refuses with a ValueError, or whose generation itself raises ValueError, is rejected
    (``hypothesis.event("invalid: ...")``), never a failure; only the simplest failure is reported, as one
    AssertionError with Hypothesis's failing example (params, seed) in its notes. The settings keep the active
    Hypothesis profile's database and derandomization (``CI=true`` loads the ``ci`` profile). Returns the names of
    the checks that ran in at least one example.
    """
    spec = _as_spec(spec)
    if params is None:
        strategy = scenario_params(spec)
    elif isinstance(params, Mapping):
        strategy = st.just(dict(params))
    else:
        strategy = params
    strategy = _invalid_rejected(strategy)
    seeds = st.integers(0, 2**31 - 1) if seed_strategy is None else seed_strategy
    ran: set[str] = set()

    @settings(
        max_examples=max_examples,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow],
        report_multiple_bugs=False,  # one AssertionError (the simplest failure), not an ExceptionGroup
    )
    @given(params=strategy, seed=seeds)
    def conformance_example(params: dict[str, Any], seed: int) -> None:
        scenario = Scenario(spec, params)
        reason = _invalid_reason(scenario)
        if reason is not None:
            event(f"invalid: {reason}")
            reject()
        ran.update(check_conformance(scenario, seed=seed))

    # One example database entry (and one derandomized sequence) per scenario, as Hypothesis does for parametrized
    # tests; an unknown attribute to another Hypothesis version, which then shares one key across scenarios.
    conformance_example.hypothesis.inner_test._hypothesis_internal_add_digest = (
        f"pytest_marl.testing.check_scenario:{spec.id}".encode()
    )
    conformance_example()
    return [name for name in CHECKS if name in ran]


@st.composite
def _invalid_rejected(draw: st.DrawFn, strategy: st.SearchStrategy[dict[str, Any]]) -> dict[str, Any]:
    """``strategy``, with a draw that raises ValueError (a strategy that validates what it draws through the
    scenario's own parameter checks) rejected as an invalid parameter set too."""
    try:
        return draw(strategy)
    except ValueError as exc:
        event(f"invalid: {exc or type(exc).__name__} (while generating)")
        reject()


def _invalid_reason(scenario: Scenario) -> str | None:
    """The parallel factory's ValueError message when it refuses the parameters, else None."""
    try:
        env = scenario.make_parallel_env()
    except ValueError as exc:
        return str(exc) or type(exc).__name__
    env.close()
    return None
