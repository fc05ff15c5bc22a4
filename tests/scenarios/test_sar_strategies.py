"""The sar-v0 strategies: every generated parameter set is valid, and each variation family moves what it says."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import find, given, settings
from hypothesis import strategies as st
from pytest_marl_scenarios.sar import SAR_V0
from pytest_marl_scenarios.sar.params import SARParams
from pytest_marl_scenarios.sar.strategies import VARIATIONS, params

from pytest_marl.strategies import scenario_params, valid_variation, variations


@settings(max_examples=300, deadline=None)
@given(params(max_agents=5, max_side=6))
def test_every_generated_parameter_set_is_valid(drawn: dict) -> None:
    built = SARParams.from_mapping(drawn)
    assert 1 <= built.n_targets <= built.grid_width * built.grid_height - len(built.hr_start_view_cells())


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_variation_families_move_what_they_name(data: st.DataObject) -> None:
    grid = data.draw(VARIATIONS["grid_size"]({}))
    assert set(grid) == {"grid_width", "grid_height"} and all(15 <= v <= 25 for v in grid.values())
    starts = data.draw(VARIATIONS["start_cells"]({}))
    assert [len(starts["lr_start"]), len(starts["hr_start"])] == [1, 1]
    assert valid_variation(SAR_V0, starts) is None
    assert 49 <= data.draw(VARIATIONS["episode_length"]({}))["episode_length"] <= 91
    width, height = data.draw(VARIATIONS["sensors"]({}))["lr_footprint"]
    assert 1 <= width <= 6 and 1 <= height <= 4
    assert 1 <= data.draw(variations(SAR_V0, "targets"))["n_targets"] <= 3


def test_unknown_families_and_invalid_variations_are_one_sentence() -> None:
    unknown = "scenario 'sar-v0' has no variation family 'gravity'; it has: episode_length, grid_size"
    with pytest.raises(ValueError, match=unknown):
        variations(SAR_V0, "gravity")
    assert valid_variation(SAR_V0, {"grid_width": 0}) == "grid_width must be in 1..1024 (got 0)"


@settings(max_examples=20, deadline=None)
@given(scenario_params(SAR_V0))
def test_scenario_params_draws_the_declared_family(drawn: dict) -> None:
    # sar-v0 names its strategies, so it is checked over complete, valid parameter sets, not just its own ({}).
    assert set(drawn) == {field.name for field in dataclasses.fields(SARParams)}
    assert valid_variation(SAR_V0, drawn) is None


def test_scenario_params_varies_the_scenario() -> None:
    defaults = SARParams()
    smaller = find(
        scenario_params(SAR_V0), lambda drawn: drawn.get("grid_width", defaults.grid_width) < defaults.grid_width
    )
    assert valid_variation(SAR_V0, smaller) is None
