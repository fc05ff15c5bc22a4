"""The sar-v0 strategies: every generated parameter set is valid, and each variation family moves what it says."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pytest_marl_scenarios.sar import SAR_V0
from pytest_marl_scenarios.sar.params import SARParams

from pytest_marl.strategies import sar_params, sar_variations, scenario_params, valid_variation, variations


@settings(max_examples=300, deadline=None)
@given(sar_params(max_agents=5, max_side=6))
def test_every_generated_parameter_set_is_valid(params: dict) -> None:
    built = SARParams.from_mapping(params)
    assert 1 <= built.n_targets <= built.grid_width * built.grid_height - len(built.hr_start_view_cells())


@settings(max_examples=50, deadline=None)
@given(st.data())
def test_variation_families_move_what_they_name(data: st.DataObject) -> None:
    grid = data.draw(sar_variations("grid_size"))
    assert set(grid) == {"grid_width", "grid_height"} and all(15 <= v <= 25 for v in grid.values())
    starts = data.draw(sar_variations("start_cells"))
    assert [len(starts["lr_start"]), len(starts["hr_start"])] == [1, 1]
    assert valid_variation(SAR_V0, starts) is None
    assert 49 <= data.draw(sar_variations("episode_length"))["episode_length"] <= 91
    width, height = data.draw(sar_variations("sensors"))["lr_footprint"]
    assert 1 <= width <= 6 and 1 <= height <= 4
    assert 1 <= data.draw(variations(SAR_V0, "targets"))["n_targets"] <= 3


def test_unknown_families_and_invalid_variations_are_one_sentence() -> None:
    with pytest.raises(ValueError, match="sar-v0 has no variation family 'gravity'; it has: episode_length, grid_size"):
        sar_variations("gravity")
    assert valid_variation(SAR_V0, {"grid_width": 0}) == "grid_width must be in 1..1024 (got 0)"
    assert scenario_params(SAR_V0) is not None
