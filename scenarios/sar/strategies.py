"""Hypothesis strategies of ``sar-v0`` parameters (see ``pytest_marl.strategies`` for the contract).

``params()`` draws complete, valid parameter sets over every axis the paper's ecosystem scales: grid size, episode
length, numbers of UAV_LR and UAV_HR, footprints, start cells, number of targets and reward weights. ``VARIATIONS``
are the robustness families a case can declare; each draws overrides around a base parameter set, and may draw an
invalid combination on purpose (a start cell off a smaller grid, more targets than free cells): the suite filters
those with ``SARParams``' own one-sentence reason. The invariants below restate the rules of ``core`` from the
positions alone, so the conformance checks of ``pytest_marl.testing`` test the env against an independent reading.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from hypothesis import strategies as st

from pytest_marl.strategies import ScenarioStrategies

from .params import SARParams, footprint_offsets

Params = dict[str, Any]


def _cell(width: int, height: int) -> st.SearchStrategy[list[int]]:
    return st.tuples(st.integers(0, width - 1), st.integers(0, height - 1)).map(list)


def _starts(count: int, width: int, height: int) -> st.SearchStrategy[Any]:
    """None (the centre), one cell for every agent of the type, or one cell per agent."""
    return st.one_of(st.none(), _cell(width, height), st.lists(_cell(width, height), min_size=count, max_size=count))


@st.composite
def _params(
    draw: st.DrawFn,
    max_side: int = 24,
    max_length: int = 120,
    max_agents: int = 3,
    max_targets: int = 4,
) -> Params:
    width, height = draw(st.integers(2, max_side)), draw(st.integers(2, max_side))
    n_lr, n_hr = draw(st.integers(1, max_agents)), draw(st.integers(1, max_agents))
    values: Params = {
        "grid_width": width,
        "grid_height": height,
        "episode_length": draw(st.integers(1, max_length)),
        "n_lr": n_lr,
        "n_hr": n_hr,
        "lr_footprint": [draw(st.integers(1, width)), draw(st.integers(1, height))],
        "hr_footprint": [draw(st.integers(1, min(width, 3))), draw(st.integers(1, min(height, 3)))],
        "lr_start": draw(_starts(n_lr, width, height)),
        "hr_start": draw(_starts(n_hr, width, height)),
        "hr_reward_weight": draw(st.floats(0.0, 5.0, allow_nan=False)),
        "lr_reward_weight": draw(st.floats(0.0, 2.0, allow_nan=False)),
    }
    free = _free_cells(values)
    if free < 1:  # the verifiers' start views cover the grid: no cell left for a target
        values["hr_footprint"] = [1, 1]
        free = _free_cells(values)
    if free < 1:  # every cell holds a verifier (up to max_agents of them on a tiny grid): start them together
        values["hr_start"] = None
        free = _free_cells(values)
    values["n_targets"] = draw(st.integers(1, max(1, min(max_targets, free))))
    return values


def _free_cells(values: Params) -> int:
    """Cells outside every UAV_HR start view, where a target can go (n_targets = 1 always validates the rest)."""
    try:
        return values["grid_width"] * values["grid_height"] - len(
            SARParams.from_mapping({**values, "n_targets": 1}).hr_start_view_cells()
        )
    except ValueError:  # SARParams itself refuses a set whose start views leave no free cell
        return 0


def params(**ranges: Any) -> st.SearchStrategy[Params]:
    """Valid parameter sets; ``ranges`` narrow them: ``max_side``, ``max_length``, ``max_agents``, ``max_targets``."""
    return _params(**ranges)


def _side(base: int, spread: float) -> st.SearchStrategy[int]:
    return st.integers(max(1, round(base * (1 - spread))), max(1, round(base * (1 + spread))))


def grid_size(base: Mapping[str, Any], spread: float = 0.25) -> st.SearchStrategy[Params]:
    """Width and height each within ±25% of the base (start cells kept: off a smaller grid they are filtered)."""
    p = SARParams.from_mapping(base)
    return st.fixed_dictionaries(
        {"grid_width": _side(p.grid_width, spread), "grid_height": _side(p.grid_height, spread)}
    )


def start_cells(base: Mapping[str, Any]) -> st.SearchStrategy[Params]:
    """Every UAV starts on its own random cell."""
    p = SARParams.from_mapping(base)
    w, h = p.grid_width, p.grid_height
    return st.fixed_dictionaries(
        {
            "lr_start": st.lists(_cell(w, h), min_size=p.n_lr, max_size=p.n_lr),
            "hr_start": st.lists(_cell(w, h), min_size=p.n_hr, max_size=p.n_hr),
        }
    )


def targets(base: Mapping[str, Any]) -> st.SearchStrategy[Params]:
    """One to three targets instead of the base's number (each found target ends its own search)."""
    return st.fixed_dictionaries({"n_targets": st.integers(1, 3)})


def episode_length(base: Mapping[str, Any], spread: float = 0.3) -> st.SearchStrategy[Params]:
    """L_e within ±30% of the base: less time (and a smaller verification reward) or more."""
    return st.fixed_dictionaries({"episode_length": _side(SARParams.from_mapping(base).episode_length, spread)})


def sensors(base: Mapping[str, Any]) -> st.SearchStrategy[Params]:
    """A degraded or improved screener: the UAV_LR footprint from 1x1 to two cells wider and taller than the base."""
    p = SARParams.from_mapping(base)
    width, height = p.lr_footprint
    return st.fixed_dictionaries(
        {"lr_footprint": st.tuples(st.integers(1, width + 2), st.integers(1, height + 2)).map(list)}
    )


VARIATIONS: dict[str, Callable[[Mapping[str, Any]], st.SearchStrategy[Params]]] = {
    "grid_size": grid_size,
    "start_cells": start_cells,
    "targets": targets,
    "episode_length": episode_length,
    "sensors": sensors,
}
"""The robustness families: keep the agent set (a trained policy's observation size) and change the world."""


def episode_limit(values: Mapping[str, Any]) -> int:
    return SARParams.from_mapping(values).episode_length


def episode_reward_bounds(values: Mapping[str, Any]) -> tuple[float, float]:
    """Rewards are never negative; at most every target verified at t = 1 plus every cue bonus at every step."""
    return 0.0, SARParams.from_mapping(values).max_episode_reward()


def termination_rule(values: Mapping[str, Any]) -> Callable[[Any, dict], bool]:
    """Terminated exactly when every target has been inside some UAV_HR's footprint at the reset or a step since."""
    p = SARParams.from_mapping(values)
    dx_low, dx_high, dy_low, dy_high = footprint_offsets(p.hr_footprint)
    hr_agents = [f"hr_{i}" for i in range(p.n_hr)]
    seen: set[tuple[int, int]] = set()

    def terminated(env: Any, infos: dict) -> bool:
        targets = [tuple(cell) for cell in getattr(env, "unwrapped", env).target_cells()]
        for agent in hr_agents:
            if agent in infos:
                x, y = infos[agent]["position"]
                seen.update(
                    (tx, ty)
                    for tx, ty in targets
                    if x + dx_low <= tx <= x + dx_high and y + dy_low <= ty <= y + dy_high
                )
        return all(target in seen for target in targets)

    return terminated


STRATEGIES = ScenarioStrategies(
    params=params,
    variations=VARIATIONS,
    episode_limit=episode_limit,
    episode_reward_bounds=episode_reward_bounds,
    termination_rule=termination_rule,
)
