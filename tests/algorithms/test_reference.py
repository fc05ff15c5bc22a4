"""The reference policies: random is uniform, sweep covers the grid and clearly beats random."""

from __future__ import annotations

import math

import pytest
import torch
from pytest_marl_algorithms.random_policy import RandomAlgorithm
from pytest_marl_algorithms.sweep import SweepAlgorithm, lane_route, lanes_for
from pytest_marl_scenarios.sar.params import SARParams, footprint_offsets

from pytest_marl import get_scenario
from pytest_marl.evaluation import evaluate

VARIANTS = [
    {},
    {"grid_width": 13, "grid_height": 7},
    {"n_lr": 2, "n_hr": 2, "n_targets": 3},
    {"grid_width": 9, "grid_height": 9, "lr_footprint": (3, 3), "lr_start": (0, 0)},
]


def welch_t(a: list[float], b: list[float]) -> float:
    mean_a, mean_b = sum(a) / len(a), sum(b) / len(b)
    var_a = sum((x - mean_a) ** 2 for x in a) / (len(a) - 1)
    var_b = sum((x - mean_b) ** 2 for x in b) / (len(b) - 1)
    return (mean_a - mean_b) / math.sqrt(var_a / len(a) + var_b / len(b))


@pytest.mark.parametrize("params", VARIANTS)
def test_lane_routes_cover_every_cell(params: dict) -> None:
    p = SARParams(**params)
    dx_low, dx_high, dy_low, dy_high = footprint_offsets(p.lr_footprint)
    covered = set()
    for agent, lanes in enumerate(lanes_for(p)):
        route = [p.lr_start[agent], *lane_route(p, lanes, p.lr_start[agent])]
        for (x0, y0), (x1, y1) in zip(route, route[1:]):
            # the agent moves horizontally first, then vertically, one cell per step
            path = [(x, y0) for x in range(x0, x1 + (1 if x1 >= x0 else -1), 1 if x1 >= x0 else -1)]
            path += [(x1, y) for y in range(y0, y1 + (1 if y1 >= y0 else -1), 1 if y1 >= y0 else -1)]
            for x, y in path:
                covered |= {(x + dx, y + dy) for dx in range(dx_low, dx_high + 1) for dy in range(dy_low, dy_high + 1)}
    grid = {(x, y) for x in range(p.grid_width) for y in range(p.grid_height)}
    assert grid <= covered


def test_sweep_beats_random_on_sar_v0() -> None:
    scenario = get_scenario("sar-v0")
    sweep = evaluate(SweepAlgorithm(scenario, {}, 0).policy(), scenario, 200, seed=11)
    random = evaluate(RandomAlgorithm(scenario, {}, 0).policy(), scenario, 200, seed=11)
    assert welch_t(random.lengths, sweep.lengths) > 5
    assert welch_t(sweep.rewards, random.rewards) > 5
    assert sum(sweep.successes) > 2 * sum(random.successes)


@pytest.mark.parametrize("params", VARIANTS[1:])
def test_sweep_runs_on_variants_and_finds_targets(params: dict) -> None:
    scenario = get_scenario("sar-v0", **params)
    result = evaluate(SweepAlgorithm(scenario, {}, 0).policy(), scenario, 100, seed=5)
    assert sum(result.successes) > 20


def test_random_actions_are_uniform() -> None:
    policy = RandomAlgorithm(get_scenario("sar-v0"), {}, seed=0).policy()
    observations = {"lr": torch.zeros(5000, 1, 6), "hr": torch.zeros(5000, 1, 6)}
    counts = torch.bincount(policy.act(observations)["hr"].flatten(), minlength=4).double()
    chi_square = float(((counts - 1250) ** 2 / 1250).sum())
    assert chi_square < 16.3  # p = 0.001 for 3 degrees of freedom
