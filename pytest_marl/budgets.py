"""Budget profiles: how much training, tuning and evaluation a case gets (``--marl-budget``)."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Budget:
    name: str
    trials: int
    """HPO trials per learning case (the paper: 100 per algorithm and HPO method)."""
    episodes_per_trial: int
    """Training episodes of one trial (the paper: 200 "environment runs")."""
    eval_episodes: int
    """Seeded evaluation episodes per case (the paper: 200)."""
    description: str


BUDGETS = {
    budget.name: budget
    for budget in (
        Budget("smoke", trials=4, episodes_per_trial=20, eval_episodes=200, description="minutes on a 2-core laptop"),
        Budget("paper", trials=100, episodes_per_trial=200, eval_episodes=200, description="the seed paper's protocol"),
    )
}
