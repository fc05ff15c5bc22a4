"""The PettingZoo face of the SAR scenario: one environment, agents ``lr_0.., hr_0..``, the PettingZoo Parallel API.

It applies ``core.SARTables`` and the reward rules of ``core`` to one environment with Python numbers (a torch kernel
at N = 1 would spend its time in per-operation overhead); resets go through ``SARTables.sample_targets``, the same
function the batched face uses, so a seed places the same targets in both faces.

``infos[agent]`` carries ``t``, the agent's grid ``position`` and, for the whole team, ``verified`` (how many targets
a UAV_HR has seen). The observation of every agent is its own (x, y, flag) followed by the other agents', positions
scaled to [0, 1].
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .core import SARTables, is_truncated, team_reward, verification_value
from .params import SARParams


class SARParallelEnv(ParallelEnv):
    """The seed paper's search-and-rescue grid as a PettingZoo ``ParallelEnv`` (``sar-v0`` with default params)."""

    metadata = {"name": "sar_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(self, params: SARParams | None = None, render_mode: str | None = None) -> None:
        if render_mode not in (None, "ansi"):
            raise ValueError(f"render_mode must be None or 'ansi' (got {render_mode!r})")
        self.params = params = params or SARParams()
        self.render_mode = render_mode
        self.max_cycles = params.episode_length  # L_e, under PettingZoo's name (what learner-side features read)
        self.tables = SARTables(params)
        self.possible_agents = list(params.agent_names)
        self.agents: list[str] = []
        size = params.observation_size
        # One space object per agent, so seeding one agent's action space does not reseed the others'.
        self.observation_spaces = {
            a: spaces.Box(0.0, 1.0, shape=(size,), dtype=np.float32) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(4) for a in self.possible_agents}
        # Observation of agent a: its own features, then the others' in agent order.
        n = params.n_agents
        self._order = [[a] + [b for b in range(n) if b != a] for a in range(n)]
        self._generator = torch.Generator().manual_seed(int(np.random.SeedSequence().entropy % (2**63)))
        self._cells: list[int] = []
        self._targets: list[int] = []
        self._pending: list[bool] = []
        self._flags: list[bool] = []
        self.t = 0

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        if seed is not None:
            self._generator.manual_seed(int(seed))
            for i, agent in enumerate(self.possible_agents):
                self.action_spaces[agent].seed(int(seed) + i)
        tables = self.tables
        self.agents = list(self.possible_agents)
        self.t = 0
        self._cells = list(tables.start_cells)
        self._targets = tables.sample_targets(self._generator, 1)[:, 0].tolist()
        self._pending = [True] * len(self._targets)
        self._flags = [any(self._sees(a, k) for k in range(len(self._targets))) for a in range(len(self._cells))]
        return self._observations(), self._infos()

    def _sees(self, agent: int, target: int) -> bool:
        tables = self.tables
        return tables.view[tables.view_base[agent] + tables.offset + self._targets[target] - self._cells[agent]]

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        params, tables = self.params, self.tables
        next_cell = tables.next_cell
        cells = self._cells
        for a, agent in enumerate(self.possible_agents):
            action = int(actions[agent])
            if not 0 <= action < 4:
                raise ValueError(f"action for {agent} must be in 0..3 (up, down, left, right), got {action}")
            cells[a] = next_cell[cells[a] * 4 + action]
        self.t += 1
        n_lr, n_targets = params.n_lr, len(self._targets)
        flags = [False] * len(cells)
        hr_hits = [False] * n_targets
        lr_hits = [False] * n_targets
        for k in range(n_targets):
            if not self._pending[k]:
                continue
            for a in range(len(cells)):
                if self._sees(a, k):
                    flags[a] = True
                    if a < n_lr:
                        lr_hits[k] = True
                    else:
                        hr_hits[k] = True
        self._flags = flags
        reward = float(team_reward(params, verification_value(params, self.t), sum(hr_hits), sum(lr_hits)))
        for k, hit in enumerate(hr_hits):
            if hit:
                self._pending[k] = False
        terminated = not any(self._pending)
        truncated = bool(is_truncated(params, self.t, terminated))
        observations = self._observations()
        infos = self._infos()
        agents = self.agents
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observations(self) -> dict[str, np.ndarray]:
        xy, cells, flags = self.tables.cell_xy, self._cells, self._flags
        features = [(*xy[c], float(f)) for c, f in zip(cells, flags)]
        return {
            agent: np.array([v for b in self._order[a] for v in features[b]], dtype=np.float32)
            for a, agent in enumerate(self.possible_agents)
        }

    def _infos(self) -> dict[str, dict]:
        verified = sum(not p for p in self._pending)
        return {
            agent: {"t": self.t, "position": self.tables.xy_of(self._cells[a]), "verified": verified}
            for a, agent in enumerate(self.possible_agents)
        }

    def target_cells(self) -> list[tuple[int, int]]:
        """Ground truth for checks and renderers, never part of an observation: every target's (x, y) cell."""
        return [self.tables.xy_of(cell) for cell in self._targets]

    def state(self) -> np.ndarray:
        """Global state: every agent's scaled (x, y, flag), then every target's scaled (x, y, verified)."""
        xy = self.tables.cell_xy
        agents = [v for c, f in zip(self._cells, self._flags) for v in (*xy[c], float(f))]
        targets = [v for c, p in zip(self._targets, self._pending) for v in (*xy[c], float(not p))]
        return np.array(agents + targets, dtype=np.float32)

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        w, h = self.params.grid_width, self.params.grid_height
        rows = [["."] * w for _ in range(h)]
        for c, p in zip(self._targets, self._pending):
            x, y = self.tables.xy_of(c)
            rows[y][x] = "T" if p else "t"
        for a, c in enumerate(self._cells):
            x, y = self.tables.xy_of(c)
            rows[y][x] = "L" if a < self.params.n_lr else "H"
        return "\n".join("".join(r) for r in rows)

    def close(self) -> None:
        pass


def make_parallel_env(**params: Any) -> SARParallelEnv:
    """Factory named by the ``sar-v0`` spec: keyword parameters as in ``SARParams``."""
    render_mode = params.pop("render_mode", None)
    return SARParallelEnv(SARParams.from_mapping(params), render_mode=render_mode)
