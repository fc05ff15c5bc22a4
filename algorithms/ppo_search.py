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

Where the scenario has no search geometry (the example scenarios: MPE's spread and tag, Knights-Archers-Zombies;
no ``sar`` tag), there is no map to keep and the memory is off; the coordination there is MAPPO's centralised critic
(Yu et al. 2022, ``pytest_marl.learn.centralised_value_critic``): each agent's value reads its own observation and
every agent's of its group, while each actor acts on its own. On ``sar-v0`` each group holds one agent, so that
critic is the group's own and the case trains exactly as with the memory alone (the search map is the same for
both UAVs, and every observation already holds every agent's cell and flag). ``search_memory = True`` named
explicitly on a scenario without a geometry is refused in one sentence.

Everything else is ``ppo``'s: ``ClipPPOLoss`` + GAE, one actor and one critic per group, the same observation
transforms and search region (Table 2) plus the memory's local square. The scenario's reward and every evaluation
stay the paper's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import optuna
from pytest_marl_algorithms.ppo import PPO, PPOConfig

from pytest_marl.api import Scenario
from pytest_marl.learn.search import SEARCH_TAG

__all__ = ["SearchPPO", "SearchPPOConfig"]


@dataclasses.dataclass
class SearchPPOConfig(PPOConfig):
    search_memory: bool = True
    """The team's search memory, read by the actor and the critic (``ppo``'s option, on here)."""
    learning_rate: float = 3e-3
    """Adam step size: ``ppo``'s at the ``long`` budget (with the memory, 53.79 ± 0.84 at 1M steps over 4 seeds; 1e-3
    gave 52.16 ± 0.81, not separated: docs/beyond-the-paper)."""

    centralised_critic: bool = True
    """MAPPO's centralised critic over the agents of each group (``ppo``'s option, on here)."""


class SearchPPO(PPO):
    """``ppo_search``: ``ppo`` with the search memory (where the scenario has a search geometry) and the centralised
    critic on by default."""

    name = "ppo_search"
    Config = SearchPPOConfig

    def __init__(self, scenario: Scenario, hyperparameters: Mapping[str, Any], seed: int) -> None:
        if "search_memory" not in hyperparameters and SEARCH_TAG not in scenario.spec.tags:
            hyperparameters = {**hyperparameters, "search_memory": False}  # no geometry, no map to keep
        super().__init__(scenario, hyperparameters, seed)

    @staticmethod
    def suggest(trial: optuna.Trial) -> dict[str, Any]:
        """``ppo``'s search region, plus the size of the memory's local square."""
        return {**PPO.suggest(trial), "search_window": trial.suggest_int("search_window", 2, 6)}
