"""``sweep``: a scripted search for the SAR scenario, the reference every learner should beat (no learning).

UAV_LR agents sweep the grid in vertical lanes one footprint wide (a vertical step reveals a whole footprint row, so
lanes run up and down), serpentine, starting with the lane under their start cell. Every agent's view updates a
shared map of what is known: cells seen with the flag down are cleared; cells a UAV_LR sees with its flag up become
cues. UAV_HR agents walk to the nearest uncleared cue cell when there is one and otherwise to the nearest uncleared
cell, so they search the middle of the map while the screener works outwards.

Everything is decoded from the observations (positions scaled to [0, 1] and flags), so the policy sees exactly what a
learner sees, and it runs on N environments at once. What it knows of the grid (its size, the footprints, the start
cells, what each action means) it reads from ``Scenario.geometry()``, the scenario's own public description; it
imports nothing from the scenario's package.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from pytest_marl.api import Scenario, TrainingRun

Geometry = Any
"""``Scenario.geometry()`` of a ``sar`` scenario: grid, team, footprints, starts, ``ACTIONS``, ``footprint_offsets``."""


def lane_route(params: Geometry, lanes: list[int], start: tuple[int, int]) -> list[tuple[int, int]]:
    """Waypoints (x, y) that sweep the given lane columns serpentine, beginning with the lane nearest the start."""
    _, _, dy_low, dy_high = params.footprint_offsets(params.lr_footprint)
    top = min(-dy_low, params.grid_height - 1)  # the lowest y that still sees row 0
    bottom = max(params.grid_height - 1 - dy_high, 0)  # the highest y that still sees the last row
    first = min(range(len(lanes)), key=lambda i: abs(lanes[i] - start[0]))
    order = [lanes[first], *lanes[first + 1 :], *reversed(lanes[:first])]
    route, at_top = [(order[0], top)], True  # the start lane is swept upwards first, its lower part at the end
    for x in [*order[1:], order[0]]:
        route += [(x, top), (x, bottom)] if at_top else [(x, bottom), (x, top)]
        at_top = not at_top
    return route


def lanes_for(params: Geometry) -> list[list[int]]:
    """Lane columns split into one contiguous block per UAV_LR."""
    width = params.lr_footprint[0]
    dx_low = params.footprint_offsets(params.lr_footprint)[0]
    columns = [min(k * width - dx_low, params.grid_width - 1) for k in range((params.grid_width + width - 1) // width)]
    n = params.n_lr
    return [columns[i * len(columns) // n : (i + 1) * len(columns) // n] or columns[-1:] for i in range(n)]


def step_towards(actions: Mapping[str, int], position: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """Action that moves from ``position`` towards ``goal`` ((..., 2) x, y), horizontally first."""
    dx, dy = goal[..., 0] - position[..., 0], goal[..., 1] - position[..., 1]
    vertical = torch.where(dy > 0, actions["down"], actions["up"])
    return torch.where(dx > 0, actions["right"], torch.where(dx < 0, actions["left"], vertical))


class SweepPolicy:
    def __init__(self, params: Geometry) -> None:
        self.params = params
        routes = [lane_route(params, lanes, params.lr_start[i]) for i, lanes in enumerate(lanes_for(params))]
        longest = max(len(r) for r in routes)
        # Pad short routes by repeating their last waypoint, so all fit one tensor (n_lr, longest, 2).
        self.routes = torch.tensor([r + r[-1:] * (longest - len(r)) for r in routes])
        self.route_lengths = torch.tensor([len(r) for r in routes])
        ys, xs = torch.meshgrid(torch.arange(params.grid_height), torch.arange(params.grid_width), indexing="ij")
        self.cell_xy = torch.stack((xs.reshape(-1), ys.reshape(-1)), dim=-1)  # (cells, 2)
        self.footprints = [params.footprint_offsets(params.footprint_of(a)) for a in range(params.n_agents)]
        self.reset(1)

    def reset(self, num_envs: int) -> None:
        cells = self.params.grid_width * self.params.grid_height
        self.waypoint = torch.zeros((num_envs, self.params.n_lr), dtype=torch.int64)
        self.cleared = torch.zeros((num_envs, cells), dtype=torch.bool)
        self.cued = torch.zeros((num_envs, cells), dtype=torch.bool)

    def _decode(self, observations: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Positions (N, n_agents, 2) and flags (N, n_agents) from each agent's own slot of its observation."""
        own = torch.cat((observations["lr"][..., :3], observations["hr"][..., :3]), dim=1)
        scale = torch.tensor([max(self.params.grid_width - 1, 1), max(self.params.grid_height - 1, 1)])
        return (own[..., :2] * scale).round().long(), own[..., 2] > 0.5

    def _views(self, positions: torch.Tensor) -> torch.Tensor:
        """(N, n_agents, cells) bool: the cells each agent sees."""
        views = []
        for a, (dx_low, dx_high, dy_low, dy_high) in enumerate(self.footprints):
            delta = self.cell_xy.unsqueeze(0) - positions[:, a].unsqueeze(1)  # (N, cells, 2)
            dx, dy = delta[..., 0], delta[..., 1]
            views.append((dx >= dx_low) & (dx <= dx_high) & (dy >= dy_low) & (dy <= dy_high))
        return torch.stack(views, dim=1)

    def act(self, observations: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        n_lr = self.params.n_lr
        positions, flags = self._decode(observations)
        views = self._views(positions)
        self.cleared |= (views & ~flags.unsqueeze(-1)).any(1)
        self.cleared |= (views[:, n_lr:] & flags[:, n_lr:].unsqueeze(-1)).any(1)  # a UAV_HR verified what it sees
        self.cued |= (views[:, :n_lr] & flags[:, :n_lr].unsqueeze(-1)).any(1)

        # UAV_LR: follow the lane route, advancing when a waypoint is reached (and starting over at its end).
        goal = self.routes[torch.arange(n_lr), self.waypoint]  # (N, n_lr, 2)
        reached = (goal == positions[:, :n_lr]).all(-1)
        self.waypoint = torch.where(reached, (self.waypoint + 1) % self.route_lengths, self.waypoint)
        goal = self.routes[torch.arange(n_lr), self.waypoint]
        lr_actions = step_towards(self.params.ACTIONS, positions[:, :n_lr], goal)

        # UAV_HR: nearest uncleared cue cell, else nearest uncleared cell.
        cues = self.cued & ~self.cleared
        candidates = torch.where(cues.any(1, keepdim=True), cues, ~self.cleared)
        hr_positions = positions[:, n_lr:]  # (N, n_hr, 2)
        distance = (self.cell_xy.view(1, 1, -1, 2) - hr_positions.unsqueeze(2)).abs().sum(-1)  # (N, n_hr, cells)
        distance = distance.masked_fill(~candidates.unsqueeze(1), torch.iinfo(torch.int64).max)
        hr_goal = self.cell_xy[distance.argmin(-1)]
        hr_actions = step_towards(self.params.ACTIONS, hr_positions, hr_goal)
        return {"lr": lr_actions, "hr": hr_actions}


class SweepAlgorithm:
    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        self.params = scenario.geometry()

    def train(self, run: TrainingRun) -> None:
        pass

    def policy(self) -> SweepPolicy:
        return SweepPolicy(self.params)
