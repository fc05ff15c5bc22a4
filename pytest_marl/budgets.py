"""Budget profiles: how much training, tuning and evaluation a case gets (``--marl-budget``).

``paper`` is the seed paper's protocol (section 4.1.3): 100 trials per algorithm and HPO method, each trained for
200 episodes and scored on 200 evaluation episodes. ``smoke`` runs every learner end to end in seconds.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Budget:
    name: str
    description: str
    trials: int
    """HPO trials per learning case (the paper: 100 per algorithm and HPO method)."""
    episodes_per_trial: int
    """Training episodes of one trial (the paper: 200 "environment runs")."""
    trial_eval_episodes: int
    """Seeded evaluation episodes that score a trial (its HPO objective and its place in the distribution)."""
    checkpoint_eval_episodes: int
    """Episodes of each intermediate evaluation reported to the pruner during a trial."""
    eval_episodes: int
    """Seeded evaluation episodes of the case's final result (the paper: 200)."""
    retrain_seeds: int
    """Fresh seeds the best trial's hyperparameters are re-trained on; their evaluations are pooled."""
    gate_learners: bool
    """Whether the scenario's default thresholds apply to learning cases; at ``smoke`` a learner only has to run
    end to end with finite metrics (thresholds a project sets for it in its config still apply)."""


BUDGETS = {
    budget.name: budget
    for budget in (
        Budget(
            "smoke",
            "every learner end to end in seconds",
            trials=4,
            episodes_per_trial=60,
            trial_eval_episodes=50,
            checkpoint_eval_episodes=20,
            eval_episodes=200,
            retrain_seeds=1,
            gate_learners=False,
        ),
        Budget(
            "paper",
            "the seed paper's protocol",
            trials=100,
            episodes_per_trial=200,
            trial_eval_episodes=200,
            checkpoint_eval_episodes=50,
            eval_episodes=200,
            retrain_seeds=3,
            gate_learners=True,
        ),
    )
}
