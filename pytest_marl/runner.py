"""Runs one evaluation case: what ``MarlCase.runtest`` does, kept apart so the suite module stays light.

A reference algorithm is evaluated as it is. A learning algorithm is tuned by an HPO study (``pytest_marl.hpo``),
then reported in two views:

- the distribution over all trials, as the paper's Table 3 and Figures 7-8 show it: the mean over trials of each
  trial's mean episode length and reward, with the standard error over trials (keys ``trials_*``);
- the best trial's hyperparameters re-trained on fresh seeds and evaluated, pooled over those seeds: what a user who
  wants to deploy needs (the unprefixed keys, which thresholds gate by default).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from .api import Algorithm, Scenario, TrainingRun
from .evaluation import EvaluationResult, evaluate, mean_and_se
from .suite import Case, stable_seed

with warnings.catch_warnings():
    # torchrl 0.14 warns at import about its own deprecated weight updaters, which nothing here uses.
    warnings.simplefilter("ignore", DeprecationWarning)
    import torchrl.collectors  # noqa: F401


@dataclasses.dataclass(frozen=True)
class RunContext:
    run_dir: Path
    """Where this run's files go (the Optuna journal; logs in later versions)."""
    run_id: str
    """Shared by the controller and every xdist worker; names studies in a shared RDB storage."""
    storage_url: str | None
    """``--marl-storage``: an RDB URL, or None for the journal file in ``run_dir``."""
    threads: int


def build(factory: Any, case: Case, scenario: Scenario, hyperparameters: dict, seed: int) -> Algorithm:
    algorithm = factory(scenario, hyperparameters, seed)
    if not isinstance(algorithm, Algorithm):
        raise TypeError(
            f"algorithm {case.algorithm.name!r}: {case.algorithm.factory} returned {type(algorithm).__name__}, "
            "which lacks the train(run) and policy() methods of pytest_marl.api.Algorithm"
        )
    return algorithm


def run_case(case: Case, context: RunContext, progress: Callable[[str], None]) -> dict[str, Any]:
    """The case's result: its summary metrics and, for learners, the HPO trials and the best hyperparameters."""
    torch.set_num_threads(context.threads)
    torch.manual_seed(case.seed)
    scenario = Scenario(case.scenario)
    factory = case.algorithm.load()
    eval_seed = stable_seed(case.seed, "evaluation")
    if not case.algorithm.learns:
        algorithm = build(factory, case, scenario, {}, case.seed)
        return evaluate(algorithm.policy(), scenario, case.eval_episodes, eval_seed).summary()

    from . import hpo

    budget = case.budget
    outcome = hpo.run_study(
        scenario=scenario,
        factory=factory,
        method=case.hpo or "random",
        study_name=f"{context.run_id}/{case.id}",
        storage=hpo.make_storage(context.storage_url, context.run_dir),
        trials=budget.trials,
        episodes_per_trial=budget.episodes_per_trial,
        trial_eval_episodes=budget.trial_eval_episodes,
        checkpoint_eval_episodes=budget.checkpoint_eval_episodes,
        seed=case.seed,
        progress=progress,
    )
    pooled = EvaluationResult([], [], [])
    for index in range(budget.retrain_seeds):
        seed = stable_seed(case.seed, "retrain", index)
        algorithm = build(factory, case, scenario, outcome.best.hyperparameters, seed)
        algorithm.train(TrainingRun(episodes=budget.episodes_per_trial, seed=seed))
        result = evaluate(algorithm.policy(), scenario, case.eval_episodes, stable_seed(eval_seed, index))
        pooled = EvaluationResult(
            pooled.lengths + result.lengths, pooled.rewards + result.rewards, pooled.successes + result.successes
        )
        progress(f"re-trained best trial {outcome.best.number} on seed {index + 1}/{budget.retrain_seeds}")
    return {
        **pooled.summary(),
        **trials_summary(outcome.trials),
        "best_trial": outcome.best.number,
        "best_hyperparameters": jsonable(outcome.best.hyperparameters),
        "trial_records": [jsonable(dataclasses.asdict(t)) for t in outcome.trials],
    }


def trials_summary(trials: list[Any]) -> dict[str, float]:
    """Mean ± SE over trials of each trial's mean episode length, reward and success rate."""
    out: dict[str, float] = {"trials": len(trials), "trials_pruned": sum(t.state == "pruned" for t in trials)}
    for metric in ("mean_episode_length", "mean_episode_reward", "success_rate"):
        mean, se = mean_and_se([t.summary[metric] for t in trials])
        out[f"trials_{metric}"], out[f"trials_{metric}_se"] = mean, se
    return out


def jsonable(value: Any) -> Any:
    """Plain JSON types: tuples to lists, keys to strings, non-finite floats to None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if value is None or isinstance(value, (str, int, bool)):
        return value
    return str(value)
