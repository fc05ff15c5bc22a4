"""The dynamics of the search-and-rescue scenario, written once, and the batched torch kernel that runs them.

What an episode is (the seed paper, section 4.1, generalised to several agents and targets):

- each step every agent moves one cell (0 up, 1 down, 2 left, 3 right); a move off the grid leaves it in place;
- step t (t = 1 after the first move) pays the team ``hr_reward_weight * (L_e - t)`` for every target that a UAV_HR
  sees for the first time, plus ``lr_reward_weight`` for every still-unverified target that at least one UAV_LR sees:
  with one target this is the paper's equation (1);
- a target seen by a UAV_HR is verified; the episode terminates when every target is verified and is truncated at
  t = L_e; an agent's observation flag is up when an unverified (before this step) target is in its view.

The geometry lives in lookup tables (``SARTables``) built once from the parameters: where a move leads, which relative
target offsets each agent's footprint covers, the scaled coordinates of each cell. The reward and termination rules
are the small functions below, written with plain operators so the same code runs on Python numbers and on tensors.
``SARBatch`` steps N environments at once as tensors (the torchrl face and the trainers use it); the PettingZoo face
(``parallel_env.py``) applies the same tables and rules to one environment with Python numbers, because a torch
kernel at N = 1 is dominated by per-operation overhead. ``tests/scenarios/test_sar_faces.py`` checks that the two
agree step by step.
"""

from __future__ import annotations

from typing import Any

import torch

from .params import DOWN, LEFT, RIGHT, UP, SARParams, footprint_offsets

__all__ = ["DOWN", "LEFT", "MOVES", "RIGHT", "UP", "SARBatch", "SARTables"]

MOVES = ((0, -1), (0, 1), (-1, 0), (1, 0))
"""(dx, dy) for each action: up is y - 1, x grows to the right."""


def verification_value(params: SARParams, t: int) -> float:
    """What one target earns when a UAV_HR first sees it at step t: ``hr_reward_weight * (L_e - t)``."""
    return params.hr_reward_weight * (params.episode_length - t)


def team_reward(params: SARParams, value: Any, newly_verified: Any, cued: Any) -> Any:
    """The team reward of a step: equation (1) of the paper, per target. Works on numbers and on tensors.

    ``value`` is ``verification_value`` of the step, ``newly_verified`` the number of targets a UAV_HR saw for the
    first time, ``cued`` the number of unverified targets that at least one UAV_LR sees.
    """
    return value * newly_verified + params.lr_reward_weight * cued


def is_truncated(params: SARParams, t: Any, terminated: Any) -> Any:
    """Truncation at t = L_e, unless the same step verified the last target."""
    return (
        (t >= params.episode_length) & ~terminated
        if isinstance(t, torch.Tensor)
        else (t >= params.episode_length and not terminated)
    )


class SARTables:
    """The scenario's geometry as flat lookup tables, shared by both faces.

    A cell (x, y) is stored as ``y * pitch + x`` with ``pitch = 2 * grid_width``: the wide pitch makes the difference
    of two cell indices encode (dx, dy) without wrapping, so "is target k in agent a's view" is one table look-up at
    ``view_base[a] + target_cell - agent_cell``.
    """

    def __init__(self, params: SARParams) -> None:
        self.params = params
        w, h = params.grid_width, params.grid_height
        self.pitch = pitch = 2 * w
        self.n_cells_padded = h * pitch
        # next_cell[cell * 4 + action]
        next_cell = [0] * (self.n_cells_padded * 4)
        for y in range(h):
            for x in range(w):
                for action, (dx, dy) in enumerate(MOVES):
                    nx, ny = x + dx, y + dy
                    if not (0 <= nx < w and 0 <= ny < h):
                        nx, ny = x, y
                    next_cell[(y * pitch + x) * 4 + action] = ny * pitch + nx
        self.next_cell = next_cell
        # One view table per footprint kind, indexed by offset + (target - agent).
        self.offset = (h - 1) * pitch + (w - 1)
        span = 2 * self.offset + 1
        views = []
        for footprint in (params.lr_footprint, params.hr_footprint):
            dx_low, dx_high, dy_low, dy_high = footprint_offsets(footprint)
            table = [False] * span
            for dy in range(dy_low, dy_high + 1):
                for dx in range(dx_low, dx_high + 1):
                    if -(w - 1) <= dx <= w - 1 and -(h - 1) <= dy <= h - 1:
                        table[self.offset + dy * pitch + dx] = True
            views.append(table)
        self.view = views[0] + views[1]
        self.view_base = [0 if a < params.n_lr else span for a in range(params.n_agents)]
        # Scaled coordinates in [0, 1] for observations.
        sx, sy = max(w - 1, 1), max(h - 1, 1)
        self.cell_xy = [(0.0, 0.0)] * self.n_cells_padded
        for y in range(h):
            for x in range(w):
                self.cell_xy[y * pitch + x] = (x / sx, y / sy)
        self.start_cells = [self.cell_of(*params.start_of(a)) for a in range(params.n_agents)]
        excluded = {self.cell_of(x, y) for x, y in params.hr_start_view_cells()}
        self.target_candidates = [
            self.cell_of(x, y) for y in range(h) for x in range(w) if self.cell_of(x, y) not in excluded
        ]
        self._candidates = torch.tensor(self.target_candidates, dtype=torch.int64)  # built once: resets are hot

    def cell_of(self, x: int, y: int) -> int:
        return y * self.pitch + x

    def xy_of(self, cell: int) -> tuple[int, int]:
        return cell % self.pitch, cell // self.pitch

    def sample_targets(self, generator: torch.Generator, n_envs: int) -> torch.Tensor:
        """(n_targets, n_envs) distinct target cells, uniform over the cells outside every UAV_HR's starting view.

        Both faces reset through this one function, so the same seed places the same targets.
        """
        candidates = self._candidates
        n_targets = self.params.n_targets
        if n_targets == 1:
            picks = torch.randint(len(candidates), (1, n_envs), generator=generator)
        else:
            picks = torch.rand((n_envs, len(candidates)), generator=generator).argsort(dim=1)[:, :n_targets].T
        return candidates[picks]


def _any(x: torch.Tensor, dim: int) -> torch.Tensor:
    # A reduction over a size-1 dimension is a view; skipping the kernel call matters at one agent per type.
    return x.select(dim, 0) if x.shape[dim] == 1 else x.any(dim)


def _count(x: torch.Tensor, dim: int) -> torch.Tensor:
    return x.select(dim, 0) if x.shape[dim] == 1 else x.sum(dim)


class SARBatch:
    """N independent environments stepped together as tensors (the batched kernel).

    State is stored agent-major, ``(n_agents, N)`` and ``(n_targets, N)``, so per-agent slices are contiguous, and
    cell indices are stored times four ("slots"): ``slot + action`` then indexes the move table, ``slot + flag`` the
    observation table, and the per-step work is a dozen tensor operations whatever the grid size.
    ``observations()`` returns ``(N, n_agents, 3 * n_agents)`` in agent order (every UAV_LR, then every UAV_HR).
    """

    def __init__(self, params: SARParams, num_envs: int, device: str | torch.device = "cpu") -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1 (got {num_envs!r})")
        self.params = params
        self.tables = tables = SARTables(params)
        self.num_envs = num_envs
        self.device = torch.device(device)
        self.generator = torch.Generator().manual_seed(0)
        long = dict(dtype=torch.int64, device=self.device)
        n_agents, n_slots = params.n_agents, 4 * tables.n_cells_padded
        self._next_slot = torch.tensor([4 * c for c in tables.next_cell], **long)
        # view4[4 * (offset + target - agent)] for each footprint kind, back to back.
        view = torch.zeros(4 * len(tables.view), dtype=torch.bool)
        view[::4] = torch.tensor(tables.view)
        self._view = view.to(self.device)
        self._view_base = torch.tensor([4 * (b + tables.offset) for b in tables.view_base], **long).unsqueeze(1)
        # observation_table[slot + flag] = (x, y, flag)
        feature = torch.zeros((n_slots, 3), dtype=torch.float32)
        xy = torch.tensor(tables.cell_xy, dtype=torch.float32)
        feature[0::4, :2] = xy
        feature[1::4, :2] = xy
        feature[1::4, 2] = 1.0
        self._feature = feature.to(self.device)
        self._start = torch.tensor([4 * c for c in tables.start_cells], **long).unsqueeze(1)
        # Observation of agent a: its own (x, y, flag), then the other agents' in agent order.
        order = [[a] + [b for b in range(n_agents) if b != a] for a in range(n_agents)]
        self._observation_order = torch.tensor(order, **long)
        self.slots = self._start.expand(n_agents, num_envs).clone()
        self.target_slots = torch.zeros((params.n_targets, num_envs), **long)
        self.pending = torch.ones((params.n_targets, num_envs), dtype=torch.bool, device=self.device)
        self.t = torch.zeros(num_envs, **long)
        # verification_value(t) for t = 0 .. L_e, looked up rather than recomputed each step
        values = [verification_value(params, t) for t in range(params.episode_length + 1)]
        self._value_of_step = torch.tensor(values, dtype=torch.float32, device=self.device)
        self.flags = torch.zeros((n_agents, num_envs), dtype=torch.bool, device=self.device)
        self.terminated = torch.zeros(num_envs, dtype=torch.bool, device=self.device)

    def seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Reset every environment, or those where ``mask`` (shape (N,), bool) is True."""
        index = None if mask is None else mask.nonzero().squeeze(1)
        count = self.num_envs if index is None else int(index.numel())
        if count == 0:
            return
        targets = 4 * self.tables.sample_targets(self.generator, count).to(self.device)
        slots = self._start.expand(self.params.n_agents, count)
        every = slice(None) if index is None else index
        self.slots[:, every] = slots
        self.target_slots[:, every] = targets
        self.pending[:, every] = True
        self.t[every] = 0
        self.terminated[every] = False
        self.flags[:, every] = self._sees(slots, targets).any(1)

    def _sees(self, slots: torch.Tensor, target_slots: torch.Tensor) -> torch.Tensor:
        """(n_agents, n_targets, n) bool: target k is in agent a's footprint."""
        query = (self._view_base - slots).unsqueeze(1) + target_slots.unsqueeze(0)
        return self._view.index_select(0, query.reshape(-1)).view(query.shape)

    def step(self, actions: torch.Tensor) -> torch.Tensor:
        """Apply ``actions`` (n_agents, N) int64 and return the team reward (N,) float32.

        Afterwards ``t``, ``terminated``, ``truncated()`` and ``observations()`` describe the new state.
        Stepping an environment that is already done is allowed (its reward is meaningless); reset it instead.
        """
        params = self.params
        self.slots = self._next_slot.index_select(0, (self.slots + actions).view(-1)).view_as(self.slots)
        self.t += 1
        value = self._value_of_step.index_select(0, self.t.clamp(max=params.episode_length))
        seen = self._sees(self.slots, self.target_slots) & self.pending  # unverified targets in view
        self.flags = _any(seen, 1)
        hr_hits = _any(seen[params.n_lr :], 0)
        lr_hits = _any(seen[: params.n_lr], 0)
        reward = team_reward(params, value, _count(hr_hits, 0), _count(lr_hits, 0))
        self.pending ^= hr_hits  # hits are a subset of pending: xor clears them
        self.terminated = ~_any(self.pending, 0)
        return reward

    def truncated(self) -> torch.Tensor:
        return is_truncated(self.params, self.t, self.terminated)

    def done(self) -> torch.Tensor:
        return self.terminated | (self.t >= self.params.episode_length)

    def observations(self) -> torch.Tensor:
        """(N, n_agents, 3 * n_agents) float32: own (x, y, flag) first, then the others'."""
        n_agents = self.params.n_agents
        keys = (self.slots + self.flags).T[:, self._observation_order]  # (N, agent, slot in observation)
        return self._feature.index_select(0, keys.reshape(-1)).view(self.num_envs, n_agents, 3 * n_agents)

    def positions(self) -> torch.Tensor:
        """(N, n_agents, 2) int64 grid coordinates (x, y)."""
        return self._xy(self.slots)

    def target_positions(self) -> torch.Tensor:
        """(N, n_targets, 2) int64 grid coordinates (x, y)."""
        return self._xy(self.target_slots)

    def verified(self) -> torch.Tensor:
        """(N, n_targets) bool: target k has been seen by a UAV_HR."""
        return ~self.pending.T

    def _xy(self, slots: torch.Tensor) -> torch.Tensor:
        cells = slots // 4
        pitch = self.tables.pitch
        return torch.stack((cells % pitch, cells // pitch), dim=-1).permute(1, 0, 2)
