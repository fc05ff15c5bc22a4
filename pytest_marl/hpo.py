"""Hyperparameter optimisation with Optuna, as in the seed paper (sections 2.6, 4.1.3 and 4.2).

The methods are registered specs (``pytest_marl.spec.HpoMethodSpec``; the built-ins ``random`` and ``basha`` are in
``pytest_marl.hpo_methods``): a sampler, and a pruner fed by the evaluations a learner reports at each checkpoint of
its training.

A trial trains one set of hyperparameters for the budget's episodes and is scored by the mean episode reward on
seeded evaluation episodes (the paper's objective, equation (1)). The study lives in an Optuna storage: by default a
journal file under the run's folder (no server, safe for several processes), or any RDB URL (``--marl-storage``,
for example PostgreSQL) shared by several processes or machines.

The search regions of Table 2 are the ``suggest_*`` helpers below; algorithms compose them in their ``suggest``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna

from . import topics
from .api import Learner, Scenario
from .budgets import Budget
from .case import stable_seed
from .evaluation import evaluate
from .files import jsonable
from .metrics import HPO_OBJECTIVE
from .spec import HpoMethodSpec
from .training import train_once

LAYER_SIZES = (64, 128, 256, 512)
ENTROPY_COEFFICIENT_RANGE = (1e-5, 0.5)
"""Table 2 asks for "logarithmic [0, 0.5]"; a log scale cannot reach 0, so the region starts at 1e-5."""
CLIP_RANGE = (0.05, 1.0)
"""Table 2 asks for "linear [0, 1]"; a clip of 0 freezes the policy, so the region starts at 0.05."""


# --------------------------------------------------------------------------- Table 2 search regions


def suggest_network(trial: optuna.Trial) -> dict[str, Any]:
    """1 to 3 hidden layers, each of 64, 128, 256 or 512 units, chosen per layer."""
    layers = trial.suggest_categorical("hidden_layers", [1, 2, 3])
    return {"hidden_sizes": tuple(trial.suggest_categorical(f"layer_{i + 1}_size", LAYER_SIZES) for i in range(layers))}


def suggest_common(trial: optuna.Trial) -> dict[str, Any]:
    """Learning rate (log [1e-7, 1e-2]), network, discount [0.9, 0.9999], gradient clip [1, 100]."""
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-7, 1e-2, log=True),
        **suggest_network(trial),
        "gamma": trial.suggest_float("gamma", 0.9, 0.9999),
        "max_grad_norm": trial.suggest_float("max_grad_norm", 1.0, 100.0),
    }


def suggest_actor_critic(trial: optuna.Trial) -> dict[str, Any]:
    """Value function coefficient [0, 1] and entropy coefficient (log, see ENTROPY_COEFFICIENT_RANGE)."""
    return {
        "critic_coef": trial.suggest_float("critic_coef", 0.0, 1.0),
        "entropy_coef": trial.suggest_float("entropy_coef", *ENTROPY_COEFFICIENT_RANGE, log=True),
    }


def suggest_clip(trial: optuna.Trial) -> dict[str, Any]:
    return {"clip_epsilon": trial.suggest_float("clip_epsilon", *CLIP_RANGE)}


def suggest_replay(trial: optuna.Trial) -> dict[str, Any]:
    """Buffer size, epsilon time-steps, learning start [1, 5000], prioritized replay, target update [1, 1000]."""
    return {
        "buffer_size": trial.suggest_categorical("buffer_size", [10_000, 25_000, 50_000, 100_000]),
        "epsilon_timesteps": trial.suggest_categorical("epsilon_timesteps", [5_000, 10_000, 50_000]),
        "learning_starts": trial.suggest_int("learning_starts", 1, 5000),
        "prioritized_replay": trial.suggest_categorical("prioritized_replay", [True, False]),
        "target_update_freq": trial.suggest_int("target_update_freq", 1, 1000),
    }


def suggest_vtrace(trial: optuna.Trial) -> dict[str, Any]:
    """Table 2's "use V-trace" (true / false), for IMPALA and APPO."""
    return {"use_vtrace": trial.suggest_categorical("use_vtrace", [True, False])}


def suggest_observation(trial: optuna.Trial) -> dict[str, Any]:
    """The learner-side observation transforms (not in the paper's Table 2): one-hot bins of each entry (off or 20,
    sar-v0's side) and the elapsed-time feature (off or L_e = 70)."""
    return {
        "observation_bins": trial.suggest_categorical("observation_bins", [0, 20]),
        "time_feature": trial.suggest_categorical("time_feature", [0, 70]),
    }


# --------------------------------------------------------------------------- studies


def make_storage(url: str | None, run_dir: Path) -> optuna.storages.BaseStorage:
    """The study storage: a journal file in ``run_dir`` by default, else the RDB at ``url``."""
    if url is None:
        from optuna.storages.journal import JournalFileBackend

        run_dir.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(JournalFileBackend(str(run_dir / "optuna.journal")))
    return optuna.storages.RDBStorage(url)


@dataclasses.dataclass
class TrialRecord:
    """One HPO trial as the suite reports it: its hyperparameters, fate and evaluation."""

    number: int
    params: dict[str, Any]
    """Optuna's view of the sampled values (``hidden_layers``, ``layer_1_size``, ...)."""
    hyperparameters: dict[str, Any]
    """What the algorithm was built with (``hidden_sizes=(64, 128)``, ...): re-train the best with these."""
    state: str
    """"complete" or "pruned" (a pruned trial is still evaluated: the paper's distributions include every trial)."""
    episodes_trained: int
    steps_trained: int
    """Environment steps of training (team transitions summed over the batched environments)."""
    steps_per_second: float
    """Training throughput of the trial, its checkpoint evaluations included."""
    value: float
    """The objective: mean episode reward on the trial's evaluation episodes."""
    summary: dict[str, float]
    intermediate: dict[int, float]
    seconds: float


@dataclasses.dataclass
class StudyOutcome:
    trials: list[TrialRecord]
    best: TrialRecord


Progress = Callable[[str], None]
Record = Callable[[str, dict[str, Any]], None]
"""``record(topic, message)``: where the study's structured events go (the case log)."""


def run_study(
    *,
    scenario: Scenario,
    factory: Any,
    name: str,
    method: HpoMethodSpec,
    study_name: str,
    storage: optuna.storages.BaseStorage,
    budget: Budget,
    seed: int,
    progress: Progress | None = None,
    record: Record | None = None,
) -> StudyOutcome:
    """Tune ``factory`` on ``scenario`` with ``method``; the same seed gives the same trials on CPU.

    ``progress`` gets a line per trial for the terminal; ``record`` gets every checkpoint score
    (``topics.PROGRESS``) and every finished trial (``topics.TRIAL``) as they happen, so an interrupted case log
    still holds the trials done so far."""

    if not isinstance(factory, Learner):
        raise TypeError(
            f"algorithm {name!r}: {factory!r} has no suggest(trial) method, so it cannot be tuned; a learner's factory "
            "is a pytest_marl.api.Learner"
        )
    suggest = factory.suggest
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=study_name,
        storage=storage,
        sampler=method.make_sampler(stable_seed(seed, "sampler")),
        pruner=method.make_pruner(),
        direction="maximize",
        load_if_exists=True,
    )
    records: list[TrialRecord] = []
    started = time.monotonic()

    def objective(trial: optuna.Trial) -> float:
        # trial 0 of a budget with first_trial_defaults trains the defaults: no draw, so no params in the study
        hyperparameters = {} if budget.first_trial_defaults and trial.number == 0 else suggest(trial)
        trial_seed = stable_seed(seed, "trial", trial.number)
        reports: dict[int, float] = {}

        def report(position: int, score: dict[str, float]) -> bool:
            reports[position] = score[HPO_OBJECTIVE]
            trial.report(reports[position], step=position)
            pruned = trial.should_prune()
            if record is not None:
                record(
                    topics.PROGRESS, {"phase": "hpo", "trial": trial.number, "at": position, "pruned": pruned, **score}
                )
            return pruned

        trained = train_once(
            factory,
            name,
            scenario,
            hyperparameters,
            trial_seed,
            steps=budget.steps_per_trial,
            episodes=budget.episodes_per_trial,
            checkpoints=budget.checkpoints,
            checkpoint_episodes=budget.checkpoint_eval_episodes,
            # the same episodes for every trial: comparable reports
            checkpoint_seed=stable_seed(seed, "checkpoint"),
            report=report,
        )
        summary = evaluate(
            trained.policy, scenario, budget.trial_eval_episodes, stable_seed(seed, "trial-eval")
        ).summary()
        value = summary[HPO_OBJECTIVE]
        trial_record = TrialRecord(
            number=trial.number,
            params=dict(trial.params),
            hyperparameters=dict(hyperparameters),
            state="pruned" if trained.run.pruned else "complete",
            episodes_trained=trained.run.episodes_done,
            steps_trained=trained.run.steps_done,
            steps_per_second=trained.steps_per_second,
            value=value,
            summary=summary,
            intermediate=reports,
            seconds=trained.seconds,
        )
        records.append(trial_record)
        if record is not None:
            record(topics.TRIAL, jsonable(dataclasses.asdict(trial_record)))
        trial.set_user_attr("summary", summary)
        trial.set_user_attr(
            "hyperparameters", {k: list(v) if isinstance(v, tuple) else v for k, v in hyperparameters.items()}
        )
        if progress is not None:
            done = len(records)
            # the best as the case will choose it: among complete trials (a pruned one's score is an early rung's)
            best = max((r.value for r in records if r.state == "complete"), default=math.nan)
            left = (time.monotonic() - started) / done * (budget.trials - done)
            progress(
                f"trial {done}/{budget.trials} ({trial_record.state}) reward {value:.2f}, best {best:.2f}, "
                f"{trial_record.steps_per_second:,.0f} steps/s, ~{left:.0f} s left"
            )
        if trained.run.pruned:
            raise optuna.TrialPruned()
        return value

    trials = budget.trials
    study.optimize(objective, n_trials=trials, catch=())
    complete = [r for r in records if r.state == "complete"] or records
    best = max(complete, key=lambda r: (r.value if math.isfinite(r.value) else -math.inf, -r.number))
    return StudyOutcome(records, best)
