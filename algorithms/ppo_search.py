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
no ``sar`` tag), there is no map to keep and the memory is off: ``ppo_search`` is then ``ppo`` at its own step size.
``search_memory = True`` named explicitly there is refused in one sentence. A coordination part for those scenarios
was measured and not kept: MAPPO's centralised critic (Yu et al. 2022, ``ppo``'s option ``centralised_critic``),
each agent's value reading every agent's observation of its group, did worse on the discrete spread and no better on
the continuous one (at ``examples``, 5 seeds each: -60.23 with it against -56.99 without, p = 0.023; -61.88 against
-61.56), so it keeps ``ppo``'s default, off. On ``sar-v0`` it would change nothing: each group holds one agent.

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


class SearchPPO(PPO):
    """``ppo_search``: ``ppo`` with the search memory on by default, where the scenario has a search geometry."""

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
