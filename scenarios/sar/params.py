"""Parameters of the search-and-rescue scenario (the seed paper, section 4.1), validated once.

Every number of the paper's set-up is a field here with the paper's value as its default. Both faces of the
scenario (the PettingZoo ``ParallelEnv`` and the batched torchrl ``EnvBase``) are built from a ``SARParams``, so a
bad value is rejected in one place with one sentence naming the parameter and its valid range.

Footprints are ``(width, height)`` rectangles anchored on the agent's cell: they cover the columns
``x - width // 2 .. x - width // 2 + width - 1`` and the rows ``y - height // 2 .. y - height // 2 + height - 1``
(clipped at the border). With the defaults this is the paper's set-up: UAV_LR sees the columns x-2..x+1 and the rows
y-1..y, UAV_HR sees only its own cell.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Mapping, Sequence
from typing import Any

Cell = tuple[int, int]


def _agent_starts(name: str, value: Any, count: int, width: int, height: int) -> tuple[Cell, ...]:
    """Normalise a start spec (one (x, y) for all agents of a type, or one per agent) and check it is on the grid."""
    if _is_cell(value):
        cells = (tuple(int(v) for v in value),) * count
    elif isinstance(value, Sequence) and not isinstance(value, str) and all(_is_cell(c) for c in value):
        if len(value) != count:
            raise ValueError(
                f"{name} lists {len(value)} start cells but there are {count} agents of that type: "
                f"give one (x, y) for all of them or exactly {count}"
            )
        cells = tuple(tuple(int(v) for v in c) for c in value)
    else:
        raise ValueError(f"{name} must be an (x, y) cell or a sequence of {count} such cells (got {value!r})")
    for x, y in cells:
        if not (0 <= x < width and 0 <= y < height):
            raise ValueError(
                f"{name} ({x}, {y}) is off the {width}x{height} grid: x must be in 0..{width - 1} "
                f"and y in 0..{height - 1}"
            )
    return cells  # type: ignore[return-value]


def _is_cell(value: Any) -> bool:
    return (
        isinstance(value, Sequence)
        and not isinstance(value, str)
        and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    )


def _check_int(name: str, value: Any, low: int, high: int | None = None, why: str = "") -> int:
    valid = f">= {low}" if high is None else f"in {low}..{high}"
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer {valid} (got {value!r}){why}")
    value = int(value)  # numpy integers are fine; store a plain int
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name} must be {valid} (got {value}){why}")
    return value


UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
"""The actions: 0 up (y - 1), 1 down (y + 1), 2 left (x - 1), 3 right (x + 1)."""


def footprint_offsets(footprint: tuple[int, int]) -> tuple[int, int, int, int]:
    """(dx_low, dx_high, dy_low, dy_high): the inclusive offsets a footprint covers around its agent's cell."""
    width, height = footprint
    dx_low, dy_low = -(width // 2), -(height // 2)
    return dx_low, dx_low + width - 1, dy_low, dy_low + height - 1


@dataclasses.dataclass(frozen=True)
class SARParams:
    """One configuration of the search-and-rescue grid; the defaults are the seed paper's ``sar-v0``."""

    grid_width: int = 20
    """Cells per row (the paper's 1609 px map with 80 px cells)."""
    grid_height: int = 20
    """Cells per column."""
    episode_length: int = 70
    """L_e: the episode is truncated at step t = L_e; it also sets the verification reward L_e - t."""
    n_lr: int = 1
    """Number of UAV_LR agents (wide, low-resolution screeners), named lr_0, lr_1, ..."""
    n_hr: int = 1
    """Number of UAV_HR agents (narrow, high-resolution verifiers), named hr_0, hr_1, ..."""
    lr_footprint: tuple[int, int] = (4, 2)
    """(width, height) in cells that a UAV_LR sees (the paper: 320x160 px)."""
    hr_footprint: tuple[int, int] = (1, 1)
    """(width, height) in cells that a UAV_HR sees (the paper: 80x80 px)."""
    lr_start: Any = None
    """(x, y) start cell of every UAV_LR, or one cell per UAV_LR; None means the centre (width // 2, height // 2)."""
    hr_start: Any = None
    """(x, y) start cell of every UAV_HR, or one cell per UAV_HR; None means the centre."""
    n_targets: int = 1
    """Targets placed at each reset on distinct cells outside every UAV_HR's starting view."""
    hr_reward_weight: float = 1.0
    """Weight of the verification reward (L_e - t) earned by each target when a UAV_HR first sees it."""
    lr_reward_weight: float = 0.25
    """Reward per step for each unverified target that at least one UAV_LR sees (the paper's 0.25)."""

    def __post_init__(self) -> None:
        w = _check_int("grid_width", self.grid_width, 1, 1024)
        h = _check_int("grid_height", self.grid_height, 1, 1024)
        why_length = ": L_e is the step at which an episode is truncated"
        object.__setattr__(self, "grid_width", w)
        object.__setattr__(self, "grid_height", h)
        object.__setattr__(
            self, "episode_length", _check_int("episode_length", self.episode_length, 1, None, why_length)
        )
        object.__setattr__(
            self, "n_lr", _check_int("n_lr", self.n_lr, 1, 64, ": the scenario needs at least one UAV_LR")
        )
        object.__setattr__(
            self, "n_hr", _check_int("n_hr", self.n_hr, 1, 64, ": the scenario needs at least one UAV_HR")
        )
        for name in ("lr_footprint", "hr_footprint"):
            value = getattr(self, name)
            if not _is_cell(value) or not (1 <= value[0] <= w and 1 <= value[1] <= h):
                raise ValueError(
                    f"{name} {value!r} must be (width, height) integers that fit in the {w}x{h} grid: "
                    f"width in 1..{w}, height in 1..{h}"
                )
            object.__setattr__(self, name, (int(value[0]), int(value[1])))
        centre = (w // 2, h // 2)
        object.__setattr__(
            self,
            "lr_start",
            _agent_starts("lr_start", centre if self.lr_start is None else self.lr_start, self.n_lr, w, h),
        )
        object.__setattr__(
            self,
            "hr_start",
            _agent_starts("hr_start", centre if self.hr_start is None else self.hr_start, self.n_hr, w, h),
        )
        free = w * h - len(self.hr_start_view_cells())
        if free < 1:
            raise ValueError(
                f"the UAV_HR start views cover all {w * h} cells of the {w}x{h} grid, leaving no cell for a target: "
                "use a larger grid or a smaller hr_footprint"
            )
        why_targets = ": targets need distinct cells outside the UAV_HR start views"
        object.__setattr__(self, "n_targets", _check_int("n_targets", self.n_targets, 1, free, why_targets))
        for name in ("hr_reward_weight", "lr_reward_weight"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not (0 <= value < float("inf")):
                raise ValueError(f"{name} must be a finite number >= 0 (got {value!r})")
            object.__setattr__(self, name, float(value))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> SARParams:
        """Build from user input (keyword arguments, TOML), naming any key that is not a parameter."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"unknown sar parameter(s) {', '.join(unknown)}: valid ones are {', '.join(sorted(known))}"
            )
        return cls(**dict(values))

    ACTIONS = {"up": UP, "down": DOWN, "left": LEFT, "right": RIGHT}
    """What each action index means (``geometry.ACTIONS["up"]``)."""

    @staticmethod
    def footprint_offsets(footprint: tuple[int, int]) -> tuple[int, int, int, int]:
        """(dx_low, dx_high, dy_low, dy_high) that a (width, height) footprint covers around its agent's cell."""
        return footprint_offsets(footprint)

    @property
    def agent_names(self) -> tuple[str, ...]:
        """Agents in their fixed order: every UAV_LR, then every UAV_HR."""
        return tuple(f"lr_{i}" for i in range(self.n_lr)) + tuple(f"hr_{i}" for i in range(self.n_hr))

    @property
    def n_agents(self) -> int:
        return self.n_lr + self.n_hr

    @property
    def observation_size(self) -> int:
        """Each agent observes (x, y, flag) for itself, then for every other agent."""
        return 3 * self.n_agents

    def footprint_of(self, agent_index: int) -> tuple[int, int]:
        return self.lr_footprint if agent_index < self.n_lr else self.hr_footprint

    def start_of(self, agent_index: int) -> Cell:
        return self.lr_start[agent_index] if agent_index < self.n_lr else self.hr_start[agent_index - self.n_lr]

    def hr_start_view_cells(self) -> set[Cell]:
        """Cells any UAV_HR sees at reset; targets are never placed there, so no episode starts solved."""
        dx_low, dx_high, dy_low, dy_high = footprint_offsets(self.hr_footprint)
        return {
            (x, y)
            for sx, sy in self.hr_start
            for x in range(max(0, sx + dx_low), min(self.grid_width, sx + dx_high + 1))
            for y in range(max(0, sy + dy_low), min(self.grid_height, sy + dy_high + 1))
        }

    def max_episode_reward(self) -> float:
        """An upper bound on an episode's team reward: every target verified at t = 1, every LR bonus every step."""
        verify = self.n_targets * self.hr_reward_weight * (self.episode_length - 1)
        return verify + self.n_targets * self.lr_reward_weight * self.episode_length

    def as_dict(self) -> dict[str, Any]:
        """Plain, JSON-friendly values (start cells as lists)."""
        out = dataclasses.asdict(self)
        for key in ("lr_footprint", "hr_footprint"):
            out[key] = list(out[key])
        for key in ("lr_start", "hr_start"):
            out[key] = [list(c) for c in out[key]]
        return out


def geometry(params: Mapping[str, Any]) -> SARParams:
    """``ScenarioSpec.geometry`` of ``sar-v0``: what a scripted policy may read (``Scenario.geometry()``): the
    resolved parameters (grid, team, footprints, starts), ``ACTIONS`` and ``footprint_offsets``."""
    return SARParams.from_mapping(params)
