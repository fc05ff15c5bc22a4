"""The team's search memory: where the target can still be, and where a screener's cue points, computed by each
agent from its own observations (``SearchMap``), kept by the training env (``SearchMemory``) and by ``ModulePolicy``
alike, and read by a learner's networks as ``(group, "search")`` features.

A memoryless policy on ``sar-v0`` cannot know which cells the team has already looked at, nor where the screener's
flag went up three steps ago. Every agent's observation holds every agent's position and flag, so each agent can
keep the same belief map the scripted ``sweep`` keeps: a cell inside an agent's view while its flag is down holds no
unverified target (cleared); the cells of a screener's view while its flag is up are cued. From the map and the
agent's own cell come its features:

- the uncleared cells and the open cues (cued, not cleared) in a ``(2 * window + 1)``-cell square around the agent
  (cells off the grid read as cleared);
- the share of uncleared cells in each of ``blocks`` x ``blocks`` regions of the grid (where the unsearched area is);
- the offset to the nearest open cue, its signs and whether there is one; the offset to the nearest uncleared cell
  and its signs (offsets scaled by the grid's side, so "move towards it" is linear in the input).

It reads only the observations and the scenario's public geometry (``Scenario.geometry()``: the grid, each agent's
footprint, which agents screen and which verify), never the scenario's hidden state (the target). It must not know
the networks that read the features, nor any algorithm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform

from ..core.groups import Group

SEARCH = "search"
"""Group key, ``(group, "search")``, of the search features (float) that ``SearchMemory`` and ``ModulePolicy`` write."""

SEARCH_MAP = "search_map"
"""Group key, ``(group, "search_map")``, of each agent's belief map (bool, ``(..., agents, 2, cells)``: cleared,
cued), the state the features are computed from."""

SEARCH_TAG = "sar"
"""The scenario tag whose geometry (``Scenario.geometry()``: grid, footprints, which agents screen) the search
memory reads; a scenario without it gets a clear error from ``search_map_for``."""


PARTS = ("open_cells", "open_cues", "regions", "nearest_cue", "nearest_open")
"""The search features, in the order ``SearchMap.features`` writes them: the uncleared cells and the open cues in the
square around the agent, the uncleared share of each region, the offset to the nearest open cue (with its signs and
whether there is one) and to the nearest uncleared cell (with its signs)."""


class SearchMap:
    """The tables of one scenario's search memory, and the two functions that use them: ``update`` (the belief maps
    after an observation) and ``features`` (what a network reads).

    ``geometry`` is a ``sar`` scenario's ``Scenario.geometry()`` (``grid_width``, ``grid_height``, ``n_lr``,
    ``agent_names``, ``footprint_of``, ``footprint_offsets``); ``group_agents`` maps each group of the batched face to
    its agents' names, in the order of the group's agent dimension. Agent ``a``'s observation is its own
    (x, y, flag) triple, then every other agent's in the geometry's order."""

    def __init__(
        self,
        geometry: Any,
        group_agents: Mapping[str, Sequence[str]],
        window: int = 4,
        blocks: int = 4,
        parts: Sequence[str] = PARTS,
    ) -> None:
        if window < 0 or blocks < 1:
            raise ValueError(f"search memory: window must be >= 0 and blocks >= 1 (got {window} and {blocks})")
        unknown = [p for p in parts if p not in PARTS]
        if unknown or not parts:
            raise ValueError(
                f"search memory: parts must be one or more of {', '.join(PARTS)} "
                f"(got {', '.join(map(str, parts)) or 'none'})"
            )
        self.parts = tuple(p for p in PARTS if p in parts)
        self.width, self.height = int(geometry.grid_width), int(geometry.grid_height)
        self.window, self.blocks = int(window), int(blocks)
        self.cells = cells = self.width * self.height
        names = list(geometry.agent_names)
        n = len(names)
        ys, xs = torch.meshgrid(torch.arange(self.height), torch.arange(self.width), indexing="ij")
        self.cell_xy = torch.stack((xs.reshape(-1), ys.reshape(-1)), -1)  # (cells, 2), cell = y * width + x
        # One view table per agent: views[a * cells + c] = the cells agent a sees from cell c.
        views = []
        delta = self.cell_xy.unsqueeze(0) - self.cell_xy.unsqueeze(1)  # (from, to, 2)
        for a in range(n):
            dx_low, dx_high, dy_low, dy_high = geometry.footprint_offsets(geometry.footprint_of(a))
            views.append(
                (delta[..., 0] >= dx_low)
                & (delta[..., 0] <= dx_high)
                & (delta[..., 1] >= dy_low)
                & (delta[..., 1] <= dy_high)
            )
        self.views = torch.cat(views)  # (n * cells, cells)
        # For each group: the agent index of every triple of each of its agents' observations.
        self.triples: dict[str, torch.Tensor] = {}
        for group, agents in group_agents.items():
            order = []
            for name in agents:
                if name not in names:
                    raise ValueError(
                        f"search memory: group {group!r} has agent {name!r}, which the scenario's geometry does not "
                        f"name (it names {', '.join(names)})"
                    )
                a = names.index(name)
                order.append([a] + [b for b in range(n) if b != a])
            self.triples[group] = torch.tensor(order)  # (agents in group, n)
        self.verifies = torch.tensor([a >= int(geometry.n_lr) for a in range(n)])  # a verifier's flag is a find
        # The window around each cell, as indices into a map padded with one "off the grid" cell at the end.
        side = 2 * self.window + 1
        offsets = torch.stack(
            torch.meshgrid(
                torch.arange(-self.window, self.window + 1), torch.arange(-self.window, self.window + 1), indexing="ij"
            ),
            -1,
        ).reshape(-1, 2)  # (side**2, 2) as (dy, dx)
        x = self.cell_xy[:, 0:1] + offsets[:, 1]
        y = self.cell_xy[:, 1:2] + offsets[:, 0]
        inside = (x >= 0) & (x < self.width) & (y >= 0) & (y < self.height)
        self.window_index = torch.where(inside, y * self.width + x, torch.full_like(x, cells))  # (cells, side**2)
        self.window_cells = side * side
        block = torch.div(
            self.cell_xy[:, 1] * self.blocks, self.height, rounding_mode="floor"
        ) * self.blocks + torch.div(self.cell_xy[:, 0] * self.blocks, self.width, rounding_mode="floor")
        self.block_of = torch.nn.functional.one_hot(block, self.blocks * self.blocks).float()  # (cells, blocks**2)
        self.block_of = self.block_of / self.block_of.sum(0, keepdim=True).clamp_min(1)
        self.scale = torch.tensor([max(self.width - 1, 1), max(self.height - 1, 1)])
        # distance[c] = the Manhattan distance from cell c to every cell (int16: the nearest-cell parts' argmin reads
        # the same first minimum as over int64, at a fraction of the cost of computing it per step)
        self.distance = (self.cell_xy.unsqueeze(1) - self.cell_xy.unsqueeze(0)).abs().sum(-1).to(torch.int16)
        self._far = 4 * cells  # more than any distance on the grid: what a masked-out cell reads
        if self._far > torch.iinfo(torch.int16).max:
            self.distance = self.distance.to(torch.int32)
        sizes = {
            "open_cells": self.window_cells,
            "open_cues": self.window_cells,
            "regions": self.blocks * self.blocks,
            "nearest_cue": 5,
            "nearest_open": 4,
        }
        self.size = sum(sizes[p] for p in self.parts)

    def empty(self, batch: Sequence[int], group: str) -> torch.Tensor:
        """A fresh belief map for a group: nothing cleared, nothing cued, ``(*batch, agents, 2, cells)``."""
        return torch.zeros((*batch, self.triples[group].shape[0], 2, self.cells), dtype=torch.bool)

    def _decode(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        triples = observation.unflatten(-1, (-1, 3))  # (..., agents, n, 3)
        xy = (triples[..., :2].clamp(0, 1) * self.scale).round().long()
        return xy[..., 1] * self.width + xy[..., 0], triples[..., 2] > 0.5

    def update(self, belief: torch.Tensor, observation: torch.Tensor, group: str) -> torch.Tensor:
        """The group's belief maps after seeing ``observation`` (``(..., agents, 3 * n)``)."""
        cell, flag = self._decode(observation)  # (..., agents, n)
        triples = self.triples[group].to(cell.device)
        seen = self.views[triples * self.cells + cell]  # (..., agents, n, cells)
        verifies = self.verifies[triples]  # (agents, n)
        cleared = (seen & (~flag | verifies).unsqueeze(-1)).any(-2)
        cued = (seen & (flag & ~verifies).unsqueeze(-1)).any(-2)
        return belief | torch.stack((cleared, cued), -2)

    def features(self, belief: torch.Tensor, observation: torch.Tensor) -> torch.Tensor:
        """The search features ``(..., agents, size)`` of each agent from its belief map and its own cell."""
        cell, _ = self._decode(observation)
        own = cell[..., 0]  # (..., agents)
        open_cells = ~belief[..., 0, :]  # (..., agents, cells)
        cues = belief[..., 1, :] & open_cells
        pad = torch.zeros((*open_cells.shape[:-1], 1), dtype=torch.bool, device=open_cells.device)
        index = self.window_index[own]  # (..., agents, window cells)
        own_xy = self.cell_xy[own]  # (..., agents, 2)
        out = []
        for part in self.parts:
            if part in ("open_cells", "open_cues"):
                mask = open_cells if part == "open_cells" else cues
                out.append(torch.cat((mask, pad), -1).gather(-1, index).float())
            elif part == "regions":
                out.append(self._regions(open_cells))
            else:
                mask = cues if part == "nearest_cue" else open_cells
                nearest = self.distance[own].masked_fill(~mask, self._far).argmin(-1)  # (..., agents)
                exists = mask.any(-1, keepdim=True)
                offset = (self.cell_xy[nearest] - own_xy).float() / self.scale * exists
                out += [offset, offset.sign()] + ([exists.float()] if part == "nearest_cue" else [])
        return torch.cat(out, -1)

    def _regions(self, open_cells: torch.Tensor) -> torch.Tensor:
        """The uncleared share of each region, ``(..., agents, blocks**2)``: a matrix product, whose rounding
        depends on how many rows it is given (see ``features_of_rows``)."""
        return open_cells.float() @ self.block_of

    def features_of_rows(self, belief: torch.Tensor, observation: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """``features(belief, observation)[rows]`` to the last bit, for a few ``rows`` of a flat batch
        (``(batch, agents, ...)``), at a fraction of its cost: every part is computed for those rows alone except the
        regions', a matrix product whose rounding depends on how many rows it has (on fewer than 8 it differed
        here), which is taken over the whole batch as ``features`` takes it."""
        out = self.features(belief[rows], observation[rows])
        if "regions" in self.parts:
            sizes = {"open_cells": self.window_cells, "open_cues": self.window_cells}
            start = sum(sizes.get(p, 0) for p in self.parts[: self.parts.index("regions")])
            out[..., start : start + self.blocks * self.blocks] = self._regions(~belief[..., 0, :])[rows]
        return out


def search_map_for(
    scenario: Any, *, group_agents: Mapping[str, Sequence[str]], window: int, blocks: int, parts: Sequence[str] = PARTS
) -> SearchMap:
    """The ``SearchMap`` of a scenario that declares a search geometry (the ``sar`` tag); one sentence otherwise."""
    if SEARCH_TAG not in scenario.spec.tags:
        raise ValueError(
            f"the search memory reads a search-and-rescue geometry (grid, footprints, screeners and verifiers), which "
            f"scenario {scenario.id!r} does not declare (a scenario that does has the tag {SEARCH_TAG!r}, as sar-v0); "
            "set search_memory = False on it"
        )
    return SearchMap(scenario.geometry(), group_agents, window, blocks, parts)


class SearchMemory(Transform):
    """Keeps each group's belief map (``(group, "search_map")``) from step to step, cleared where an environment
    resets, and writes its features (``(group, "search")``): the training env's half of the search memory,
    ``ModulePolicy`` keeping the other when the policy is evaluated."""

    def __init__(self, groups: Sequence[Group], search: SearchMap) -> None:
        self.groups, self.search = list(groups), search
        keys = [(g.name, k) for g in self.groups for k in (SEARCH_MAP, SEARCH)]
        super().__init__(in_keys=[(g.name, "observation") for g in self.groups], out_keys=keys)

    def _write(self, td: TensorDictBase, group: str, belief: torch.Tensor) -> None:
        observation = td.get((group, "observation"))
        td.set((group, SEARCH_MAP), belief)
        td.set((group, SEARCH), self.search.features(belief, observation))

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        for group in self.groups:
            observation = tensordict_reset.get((group.name, "observation"))
            batch = observation.shape[:-2]
            previous = None if tensordict is None else tensordict.get((group.name, SEARCH_MAP), None)
            if reset is not None and previous is None and reset.numel() == batch.numel():
                # A partial reset from a rollout (``step_and_maybe_reset`` passes the reset signal alone): torchrl
                # keeps the step's memory where an environment did not reset (``_update_during_reset``), so only
                # the environments that reset are computed; the others hold an empty map and zero features.
                self._write_rows(tensordict_reset, group.name, observation, reset.reshape(-1))
                continue
            fresh = self.search.update(self.search.empty(batch, group.name), observation, group.name)
            if reset is not None and previous is not None:  # a partial reset: the others keep their memory
                fresh = torch.where(reset.reshape(-1, *[1] * (fresh.dim() - 1)), fresh, previous)
            self._write(tensordict_reset, group.name, fresh)
        return tensordict_reset

    def _write_rows(self, td: TensorDictBase, group: str, observation: torch.Tensor, reset: torch.Tensor) -> None:
        """The fresh memory of the environments flagged in ``reset`` (flat over the batch), computed for them
        alone: the same numbers, row by row, as computing the whole batch (``tests/learn/test_search_memory.py``)."""
        batch = observation.shape[:-2]
        flat = observation.reshape(-1, *observation.shape[-2:])
        rows = reset.nonzero().squeeze(-1)
        belief = self.search.empty((flat.shape[0],), group)
        belief[rows] = self.search.update(self.search.empty((rows.numel(),), group), flat[rows], group)
        features = torch.zeros((*flat.shape[:-1], self.search.size), dtype=observation.dtype, device=flat.device)
        features[rows] = self.search.features_of_rows(belief, flat, rows).to(observation.dtype)
        td.set((group, SEARCH_MAP), belief.reshape(*batch, *belief.shape[1:]))
        td.set((group, SEARCH), features.reshape(*batch, *features.shape[1:]))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for group in self.groups:
            observation = next_tensordict.get((group.name, "observation"))
            belief = self.search.update(tensordict.get((group.name, SEARCH_MAP)), observation, group.name)
            self._write(next_tensordict, group.name, belief)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Any) -> Any:
        from torchrl.data import Binary, Unbounded

        for group in self.groups:
            spec = observation_spec[(group.name, "observation")]
            batch = spec.shape[:-1]
            observation_spec[(group.name, SEARCH_MAP)] = Binary(
                n=self.search.cells, shape=(*batch, 2, self.search.cells), dtype=torch.bool, device=spec.device
            )
            observation_spec[(group.name, SEARCH)] = Unbounded(
                shape=(*batch, self.search.size), dtype=torch.float32, device=spec.device
            )
        return observation_spec
