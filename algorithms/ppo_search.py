"""``ppo_search``: ``ppo``'s learner with the team's search memory, the strong reference on search-and-rescue scenarios.

A variant of ``ppo``, not the paper's algorithm. The paper's learners are memoryless: on ``sar-v0`` their policy sees
each UAV's cell and flag now, not which cells the team has already looked at, nor where the screener's flag went up.
A team that searches well needs both: memory (where have we looked?) and coordination (the verifier must go where the
screener's cue was). Here every agent keeps the same belief map that the scripted ``sweep`` keeps, from its own
observations and the scenario's public geometry (``pytest_marl.learn.search``): cells an agent saw with its flag
down are cleared, the cells of a screener's view with its flag up are cued. Each actor and critic reads, beside the
observation, the uncleared cells and open cues around its agent, the unsearched share of each region of the grid,
and the offsets to the nearest open cue and the nearest uncleared cell (``SearchMap.features``). The coordination is
in the memory: the verifier reads the screener's cue as a place to go.

Everything else is ``ppo``'s: ``ClipPPOLoss`` + GAE, one actor and one critic per group, the same observation
transforms and search region (Table 2) plus the memory's two sizes. No centralised critic: on ``sar-v0`` every
agent's observation already holds every agent's cell and flag, and the belief maps of both agents are the same map,
so a critic over both would read nothing the group's critic does not. The scenario's reward and every evaluation
stay the paper's. It needs a scenario with a search geometry (the ``sar`` tag); ``--marl-list`` says so.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import optuna
from pytest_marl_algorithms.ppo import PPO, PPOConfig

__all__ = ["SearchPPO", "SearchPPOConfig"]


@dataclasses.dataclass
class SearchPPOConfig(PPOConfig):
    search_memory: bool = True
    """The team's search memory, read by the actor and the critic (``ppo``'s option, on here)."""
    learning_rate: float = 3e-3
    """Adam step size: ``ppo``'s at the ``long`` budget (with the memory, 53.79 ± 0.84 at 1M steps over 4 seeds; 1e-3
    gave 52.16 ± 0.81, not separated: docs/beyond-the-paper)."""


class SearchPPO(PPO):
    """``ppo_search``: ``ppo`` with the search memory on by default."""

    name = "ppo_search"
    Config = SearchPPOConfig

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """``ppo``'s search region, plus the size of the memory's local square."""
        return {**PPO.suggest(trial), "search_window": trial.suggest_int("search_window", 2, 6)}
