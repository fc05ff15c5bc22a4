"""Hypothesis strategies for scenario parameters: the generated family of variations a scenario is checked over.

A scenario opts in by naming a ``ScenarioStrategies`` in its spec (``ScenarioSpec.strategies = "module:attr"``);
``sar-v0``'s lives in ``pytest_marl_scenarios.sar.strategies`` (``params(**ranges)`` and ``VARIATIONS``). The framework
reaches a scenario's strategies only through its spec (``strategies_of``). What a scenario provides:

- ``params()``: a strategy of complete, valid parameter sets (for the conformance checks of ``pytest_marl.testing``);
- ``variations``: named families (``"grid_size"``, ``"start_cells"``, ...), each ``family(base) -> strategy`` of
  parameter overrides around the base parameters, for the robustness checks of a case. A family may draw an
  invalid combination (a start cell off a smaller grid, say): ``valid_variation`` filters it with the scenario's own
  one-sentence reason, never a crash;
- optional invariants the conformance checks hold generated scenarios to: the episode length limit, the bounds of an
  episode's team reward, and when an episode must terminate.

``actions(space)`` and ``invalid_actions(space)`` draw what an agent of a Gymnasium space may and may not be given
(a ``Discrete`` index; a ``Box`` array within or outside its bounds), for property tests of a scenario's faces.

Importing this module imports Hypothesis, not torch; use it in tests and robustness checks, not at plugin start-up.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

from hypothesis import strategies as st

from .spec import ScenarioSpec, resolve

Params = dict[str, Any]


@dataclasses.dataclass(frozen=True)
class ScenarioStrategies:
    params: Callable[[], st.SearchStrategy[Params]]
    """Complete, valid parameter sets (every key a parameter of the scenario's env factories)."""
    variations: Mapping[str, Callable[[Mapping[str, Any]], st.SearchStrategy[Params]]] = dataclasses.field(
        default_factory=dict
    )
    """Family name -> (base parameters) -> strategy of overrides; the overrides may be invalid (filtered later)."""
    episode_limit: Callable[[Mapping[str, Any]], int] | None = None
    """The most steps an episode may last under these parameters."""
    episode_reward_bounds: Callable[[Mapping[str, Any]], tuple[float, float]] | None = None
    """(lowest, highest) team reward one episode can earn under these parameters."""
    termination_rule: Callable[[Mapping[str, Any]], Callable[[Any, dict], bool]] | None = None
    """(parameters) -> a fresh per-episode tracker, called with (PettingZoo env, infos) after the reset and after
    every step; it returns True exactly when the episode must have terminated by then. Write it from the rule, not
    from the env's own bookkeeping, so the check is independent."""


def strategies_of(spec: ScenarioSpec) -> ScenarioStrategies | None:
    """The scenario's ``ScenarioStrategies``, or None when it declares none."""
    if spec.strategies is None:
        return None
    found = resolve(spec.strategies, what=f"strategies of scenario {spec.id!r}")
    if not isinstance(found, ScenarioStrategies):
        raise TypeError(
            f"scenario {spec.id!r}: strategies {spec.strategies!r} is a {type(found).__name__}, "
            "not a pytest_marl.strategies.ScenarioStrategies"
        )
    return found


def scenario_params(spec: ScenarioSpec) -> st.SearchStrategy[Params]:
    """Generated parameter sets of ``spec`` (its declared ``params()``), or just its own parameters when it has no
    strategies: every scenario can be checked, a scenario with strategies over a whole family."""
    found = strategies_of(spec)
    return found.params() if found is not None else st.just(dict(spec.params))


def variations(spec: ScenarioSpec, family: str, base: Mapping[str, Any] | None = None) -> st.SearchStrategy[Params]:
    """Overrides of one named variation family around ``base`` (default: the spec's parameters)."""
    found = strategies_of(spec)
    known = sorted(found.variations) if found is not None else []
    if family not in known:
        raise ValueError(
            f"scenario {spec.id!r} has no variation family {family!r}; "
            f"it has: {', '.join(known) or 'none (its spec names no strategies)'}"
        )
    return found.variations[family](dict(spec.params if base is None else base))


def valid_variation(spec: ScenarioSpec, params: Mapping[str, Any]) -> str | None:
    """None when the scenario accepts ``params``, else its one-sentence reason (a ValueError's message)."""
    from .api import Scenario

    try:
        Scenario(spec, dict(params)).make_parallel_env().close()
    except ValueError as exc:
        return str(exc)
    return None


def actions(space: Any) -> st.SearchStrategy[Any]:
    """Every action an agent of this Gymnasium space may take: an int of a ``Discrete`` (from its ``start``), or a
    float32 array of a bounded ``Box``'s shape with each entry within its bounds (the bounds themselves included);
    what a conformance or property test drives a scenario's faces with."""
    import numpy as np
    from gymnasium import spaces
    from hypothesis.extra import numpy as hnp

    if isinstance(space, spaces.Discrete):
        return st.integers(int(space.start), int(space.start + space.n - 1))
    if isinstance(space, spaces.Box) and np.isfinite(space.low).all() and np.isfinite(space.high).all():
        low, high = space.low.astype(np.float32), space.high.astype(np.float32)
        unit = hnp.arrays(np.float32, space.shape, elements=st.floats(0, 1, width=32))
        # low + (high - low) * u, clipped: float32 rounding may land a hair outside a bound
        return unit.map(lambda u: np.clip(low + (high - low) * u, low, high).astype(np.float32))
    raise ValueError(f"actions: {space} is neither a Discrete space nor a Box with finite bounds")


def invalid_actions(space: Any) -> st.SearchStrategy[Any]:
    """Actions a bounded ``Box`` refuses: a valid action with one entry moved outside its bounds (by any amount
    above float32's resolution there) or made NaN or infinite."""
    import numpy as np
    from gymnasium import spaces

    if not isinstance(space, spaces.Box):
        raise ValueError(f"invalid_actions: {space} is not a Box")
    size = int(np.prod(space.shape))
    low, high = space.low.reshape(-1).astype(np.float32), space.high.reshape(-1).astype(np.float32)

    def spoil(valid: Any, entry: int, how: str, by: float) -> Any:
        values = np.array(valid, dtype=np.float32).reshape(-1)
        span = float(high[entry] - low[entry]) or 1.0
        values[entry] = {
            "below": np.float32(low[entry] - span * by),
            "above": np.float32(high[entry] + span * by),
            "nan": np.float32("nan"),
            "inf": np.float32(np.inf),
        }[how]
        return values.reshape(space.shape)

    return st.builds(
        spoil,
        actions(space),
        st.integers(0, size - 1),
        st.sampled_from(["below", "above", "nan", "inf"]),
        st.floats(1e-3, 1e3),
    )
