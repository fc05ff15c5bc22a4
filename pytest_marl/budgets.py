"""Budget profiles: how much training, tuning and evaluation a case gets (``--marl-budget``).

A trial's training is stated in **environment steps** (one step of one environment, every agent acting once: a team
transition; a batch of N environments stepped T times is N * T steps) and/or in **finished episodes**; training stops
at whichever is reached first, and its checkpoints (the evaluations the HPO pruner sees) fall on the budget's
fractions of it. ``TrainingRun`` counts both from what the learner reports.

- ``smoke``: every learner end to end in seconds (CI runs it).
- ``paper``: the seed paper's protocol read literally (section 4.1.3): 100 trials per algorithm and HPO method, each
  trained for 200 episodes ("200 environment runs", about 14,000 steps) and scored on 200 evaluation episodes. It
  reproduces the paper's random-search rows; at that budget no learner separates from the random policy.
- ``long``: where learning shows: millions of steps per trial, enough trials for BASHA to prune, 5 re-training seeds
  each scored on 1,000 episodes (the training run is the unit a learner is gated and compared on: with 3 seeds x 200
  episodes a 3-step lead over random was not significant on the seed means); its first trial trains the defaults, the
  other nine draw from the paper's regions.

A project declares its own in ``pyproject.toml`` with the same fields, any field left out taken from ``smoke``::

    [tool.pytest_marl.budgets.quick]
    trials = 2
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any


@dataclasses.dataclass(frozen=True)
class Budget:
    name: str
    description: str
    trials: int
    """HPO trials per learning case (the paper: 100 per algorithm and HPO method)."""
    steps_per_trial: int | None
    """Training environment steps of one trial (team transitions, summed over the batched environments)."""
    episodes_per_trial: int | None
    """Training episodes of one trial (the paper: 200 "environment runs"); None: steps alone."""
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
    checkpoints: int = 4
    """Intermediate evaluations per training run (the pruner's rungs)."""
    first_trial_defaults: bool = False
    """Whether trial 0 trains the algorithm's default hyperparameters instead of a draw from its search region, so
    that a short study's best is never worse than the defaults by the luck of its draws."""
    case_time: str = ""
    """How long one learner case takes at this budget on a 2-core laptop, as measured (shown by ``--marl-list``)."""

    def __post_init__(self) -> None:
        for name in ("trials", "trial_eval_episodes", "checkpoint_eval_episodes", "eval_episodes", "checkpoints"):
            _positive(self.name, name, getattr(self, name))
        if isinstance(self.retrain_seeds, bool) or not isinstance(self.retrain_seeds, int) or self.retrain_seeds < 0:
            raise ValueError(
                f"budget {self.name!r}: retrain_seeds must be an integer >= 0 (got {self.retrain_seeds!r})"
            )
        if self.steps_per_trial is None and self.episodes_per_trial is None:
            raise ValueError(f"budget {self.name!r}: give steps_per_trial, episodes_per_trial or both")
        for name in ("steps_per_trial", "episodes_per_trial"):
            if getattr(self, name) is not None:
                _positive(self.name, name, getattr(self, name))

    def training(self) -> str:
        """One trial's training in words: ``2,000,000 steps``, ``200 episodes``."""
        parts = []
        if self.steps_per_trial is not None:
            parts.append(f"{self.steps_per_trial:,} steps")
        if self.episodes_per_trial is not None:
            parts.append(f"{self.episodes_per_trial:,} episodes")
        return " or ".join(parts)

    def line(self) -> str:
        """How ``--marl-list`` shows it."""
        plural = "" if self.retrain_seeds == 1 else "s"
        text = (
            f"{self.description}: {self.trials} trials x {self.training()}, "
            f"{self.retrain_seeds} re-training seed{plural}, "
            f"{self.trial_eval_episodes}/{self.eval_episodes} trial/final evaluation episodes"
        )
        text += ", trial 0 the defaults" if self.first_trial_defaults else ""
        return text + (f"; {self.case_time}" if self.case_time else "")


def _positive(budget: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"budget {budget!r}: {name} must be an integer >= 1 (got {value!r})")


SMOKE = Budget(
    "smoke",
    "every learner end to end, quickly (CI runs it)",
    trials=4,
    steps_per_trial=20_000,
    episodes_per_trial=None,
    trial_eval_episodes=50,
    checkpoint_eval_episodes=20,
    eval_episodes=200,
    retrain_seeds=1,
    gate_learners=False,
    case_time="measured here: 15-20 s per learner case with -n 2 on an idle machine (up to 86 s under load)",
)

BUDGETS = {
    budget.name: budget
    for budget in (
        SMOKE,
        Budget(
            "paper",
            "the seed paper's protocol read literally (200 training episodes per trial)",
            trials=100,
            steps_per_trial=None,
            episodes_per_trial=200,
            trial_eval_episodes=200,
            checkpoint_eval_episodes=50,
            eval_episodes=200,
            retrain_seeds=3,
            gate_learners=True,
            case_time="4-27 min per learner case with -n 2 on a loaded machine (appo and impala longest: their actor "
            "processes start afresh for each of the 100 trials)",
        ),
        Budget(
            "long",
            "where learning shows (millions of steps per trial)",
            trials=10,
            steps_per_trial=1_500_000,
            episodes_per_trial=None,
            trial_eval_episodes=200,
            checkpoint_eval_episodes=100,
            eval_episodes=1000,
            retrain_seeds=5,
            gate_learners=True,
            first_trial_defaults=True,
            case_time=(
                "measured here with 5 re-training seeds: 81 min (ppo, 51 of them HPO) for the BASHA case beside "
                "dqn's with -n 2, the machine shared with tests for part of the time; 73 min (26 HPO) for dqn's with "
                "its novelty bonus, on a slower machine of the same class"
            ),
        ),
    )
}
"""The built-in budgets."""

FIELDS = {f.name for f in dataclasses.fields(Budget)} - {"name"}


def project_budgets(settings: Mapping[str, Any], source: str = "[tool.pytest_marl.budgets]") -> dict[str, Budget]:
    """The built-ins plus a project's ``[tool.pytest_marl.budgets.<name>]`` tables (fields left out: ``smoke``'s)."""
    if not isinstance(settings, Mapping):
        raise ValueError(f"{source} must be a table of budgets, one [tool.pytest_marl.budgets.<name>] each")
    out = dict(BUDGETS)
    for name, table in settings.items():
        where = f"{source[:-1]}.{name}]"
        if not isinstance(table, Mapping):
            raise ValueError(f"{where} must be a table of budget fields ({', '.join(sorted(FIELDS))})")
        unknown = sorted(set(table) - FIELDS)
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {', '.join(unknown)}; valid: {', '.join(sorted(FIELDS))}")
        fields = {**dataclasses.asdict(SMOKE), "description": f"declared in {where}", "case_time": ""}
        try:
            out[name] = Budget(**{**fields, **dict(table), "name": name})
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None
    return out
