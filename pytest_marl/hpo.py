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

import contextlib
import dataclasses
import functools
import json
import math
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import optuna
from optuna.storages.journal import JournalFileBackend
from optuna.storages.journal._file import get_lock_file

from . import options, shared, topics
from .api import Learner, Scenario
from .budgets import Budget
from .case import stable_seed
from .evaluation import evaluate
from .files import JOURNAL_NAME, jsonable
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
    """The learner-side observation transforms (not in the paper's Table 2): one-hot bins of each entry scaled by the
    scenario's observation bounds (off or 20, sar-v0's side) and the elapsed time over the scenario's episode limit
    (off or on)."""
    return {
        "observation_bins": trial.suggest_categorical("observation_bins", [0, 20]),
        "time_feature": trial.suggest_categorical("time_feature", [False, True]),
    }


# --------------------------------------------------------------------------- studies


def make_storage(
    url: str | None, run_dir: Path, heartbeat: int = options.HEARTBEAT_SECONDS
) -> optuna.storages.BaseStorage:
    """The study storage: a journal file in ``run_dir`` by default, else the RDB at ``url``, with heartbeats and
    Optuna's retry of failed trials (``pytest_marl.shared``): a trial silent for twice ``heartbeat`` seconds is taken
    for dead, failed and retried by a live process."""
    if url is None:
        run_dir.mkdir(parents=True, exist_ok=True)
        return optuna.storages.JournalStorage(_JournalFile(str(run_dir / JOURNAL_NAME)))
    with warnings.catch_warnings():  # Optuna marks its heartbeat experimental; it is what a shared run relies on
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(
            shared.storage_url(url),
            engine_kwargs={"pool_pre_ping": True},
            heartbeat_interval=heartbeat,
            grace_period=2 * heartbeat,
            heartbeat_stale_trial_callback=shared.retry,
        )


class _JournalFile(JournalFileBackend):
    """Optuna's journal file, except that a write that fails (a full disk) is rolled back and names the file.

    Optuna's reader skips a torn last line only while it is the last: a resumed run appending after it would make
    the journal unreadable, so the torn write is truncated away (truncating needs no space)."""

    def append_logs(self, logs: list[dict[str, Any]]) -> None:
        with get_lock_file(self._lock):
            size = os.path.getsize(self._file_path)
            try:
                with open(self._file_path, "ab") as file:
                    file.write(("\n".join(json.dumps(log, separators=(",", ":")) for log in logs) + "\n").encode())
                    file.flush()
                    os.fsync(file.fileno())
            except OSError as exc:
                with contextlib.suppress(OSError):
                    os.truncate(self._file_path, size)
                raise OSError(exc.errno, exc.strerror, self._file_path) from exc


class SlotSeededSampler(optuna.samplers.BaseSampler):
    """A method's sampler built afresh for each trial, seeded from the case seed and the trial's slot.

    With one sampler per process, every process sharing a study would draw the same sequence (the same seed), and
    its draws would depend on how many trials that process happened to run. Seeded per slot, random search gives
    slot k the same hyperparameters however many processes share the study and in whatever order they finish; a
    model-based sampler (TPE) still depends on which trials had finished (and, with its constant liar, which were
    running) when slot k started, so it is repeatable in one process only."""

    def __init__(self, make: Callable[[int], optuna.samplers.BaseSampler], seed: int) -> None:
        self._make, self._seed = make, seed
        self._samplers: dict[int, optuna.samplers.BaseSampler] = {}

    def _for(self, trial: optuna.trial.FrozenTrial) -> optuna.samplers.BaseSampler:
        slot = shared.slot_of(trial)
        if slot not in self._samplers:
            self._samplers[slot] = self._make(stable_seed(self._seed, "slot", slot))
        return self._samplers[slot]

    def before_trial(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
        self._for(trial).before_trial(study, trial)

    def infer_relative_search_space(self, study: optuna.Study, trial: optuna.trial.FrozenTrial) -> dict[str, Any]:
        return self._for(trial).infer_relative_search_space(study, trial)

    def sample_relative(
        self, study: optuna.Study, trial: optuna.trial.FrozenTrial, search_space: dict[str, Any]
    ) -> dict[str, Any]:
        return self._for(trial).sample_relative(study, trial, search_space)

    def sample_independent(
        self, study: optuna.Study, trial: optuna.trial.FrozenTrial, param_name: str, param_distribution: Any
    ) -> Any:
        return self._for(trial).sample_independent(study, trial, param_name, param_distribution)

    def after_trial(self, study: optuna.Study, trial: optuna.trial.FrozenTrial, state: Any, values: Any) -> None:
        self._samplers.pop(shared.slot_of(trial), self._for(trial)).after_trial(study, trial, state, values)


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

    The study's ``budget.trials`` slots are shared by every process that runs this case on ``storage``
    (``pytest_marl.shared``): this one runs slots until none is left, waits for slots running elsewhere (retrying
    any whose process died), and returns every slot's trial, its own and the others'.

    ``progress`` gets a line per trial for the terminal; ``record`` gets every checkpoint score
    (``topics.PROGRESS``) and every finished trial (``topics.TRIAL``) as they happen, so an interrupted case log
    still holds the trials done so far (the other processes' trials are recorded at the end)."""

    if not isinstance(factory, Learner):
        raise TypeError(
            f"algorithm {name!r}: {factory!r} has no suggest(trial) method, so it cannot be tuned; a learner's factory "
            "is a pytest_marl.api.Learner"
        )
    suggest = factory.suggest
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = shared.open_study(
        study_name,
        storage,
        budget.trials,
        fingerprint(budget, seed),
        sampler=SlotSeededSampler(
            functools.partial(method.make_sampler, trials=budget.trials), stable_seed(seed, "sampler")
        ),
        pruner=method.make_pruner(),
    )
    mine: set[int] = set()
    started, finished_before = time.monotonic(), shared.counts(study)["finished"]

    def objective(trial: optuna.Trial) -> tuple[float | None, TrialRecord]:
        slot = shared.trial_slot(trial)
        # slot 0 of a budget with first_trial_defaults trains the defaults (with the budget's changes to them), and
        # so does every slot of a method that does not search: no draw, so no params in the study
        defaults = dict(budget.hyperparameters.get(name, {}))
        drawn = method.searches and not (budget.first_trial_defaults and slot == 0)
        hyperparameters = {**defaults, **suggest(trial)} if drawn else defaults
        trial_seed = stable_seed(seed, "trial", slot)
        reports: dict[int, float] = {}

        def report(position: int, score: dict[str, float]) -> bool:
            reports[position] = score[HPO_OBJECTIVE]
            trial.report(reports[position], step=position)
            pruned = trial.should_prune()
            if record is not None:
                record(topics.PROGRESS, {"phase": "hpo", "trial": slot, "at": position, "pruned": pruned, **score})
            return pruned

        trained = train_once(
            factory,
            name,
            scenario,
            hyperparameters,
            trial_seed,
            **budget.run_limits(),
            # the same episodes for every trial: comparable reports
            checkpoint_seed=stable_seed(seed, "checkpoint"),
            report=report,
        )
        summary = evaluate(
            trained.policy, scenario, budget.trial_eval_episodes, stable_seed(seed, "trial-eval")
        ).summary()
        trial_record = TrialRecord(
            number=slot,
            params=dict(trial.params),
            hyperparameters=dict(hyperparameters),
            state="pruned" if trained.run.pruned else "complete",
            episodes_trained=trained.run.episodes_done,
            steps_trained=trained.run.steps_done,
            steps_per_second=trained.steps_per_second,
            value=summary[HPO_OBJECTIVE],
            summary=summary,
            intermediate=reports,
            seconds=trained.seconds,
        )
        return (None if trained.run.pruned else trial_record.value), trial_record

    waiting_line = ""
    while True:
        shared.fail_dead(study)
        trial = shared.claim(study)
        if trial is None:
            now = shared.counts(study)
            if now["running"] == 0 and now["waiting"] == 0:
                break
            line = f"{now['finished']}/{budget.trials} trials done, {now['running']} running elsewhere: waiting"
            if progress is not None and line != waiting_line:
                progress(line)
            waiting_line = line
            time.sleep(shared.POLL_SECONDS)
            continue
        try:
            with shared.heartbeat(study, trial):
                value, trial_record = objective(trial)
                message = jsonable(dataclasses.asdict(trial_record))
                trial.set_user_attr(RECORD_ATTR, message)
                # shown by optuna-dashboard beside each trial
                trial.set_user_attr("summary", message["summary"])
                trial.set_user_attr("hyperparameters", message["hyperparameters"])
                if value is None:
                    study.tell(trial, state=optuna.trial.TrialState.PRUNED)
                else:
                    study.tell(trial, value)
        except BaseException as exc:
            shared.fail(study, trial, exc)
            raise
        mine.add(trial_record.number)
        if record is not None:
            record(topics.TRIAL, message)
        if progress is not None:
            _progress_line(progress, study, budget, trial_record, started, finished_before)
    if shared.counts(study)["lost"]:
        raise shared.SlotFailed(shared.lost_error(study))
    records = trial_records(study)
    if record is not None:
        for other in records:
            if other.number not in mine:  # run by another process (or an earlier run of this name)
                record(topics.TRIAL, jsonable(dataclasses.asdict(other)))
    complete = [r for r in records if r.state == "complete"] or records
    best = max(complete, key=lambda r: (r.value if math.isfinite(r.value) else -math.inf, -r.number))
    return StudyOutcome(records, best)


def no_study(name: str, budget: Budget) -> StudyOutcome:
    """A budget without trials (``trials = 0``): no study, no trial; the "best" is the algorithm's defaults with the
    budget's changes to them, which the case trains on its re-training seeds."""
    configuration = TrialRecord(
        number=0,
        params={},
        hyperparameters=dict(budget.hyperparameters.get(name, {})),
        state="complete",
        episodes_trained=0,
        steps_trained=0,
        steps_per_second=math.nan,
        value=math.nan,
        summary={},
        intermediate={},
        seconds=0.0,
    )
    return StudyOutcome([], configuration)


RECORD_ATTR = "pytest_marl.trial"
"""User attribute of a finished trial: its ``TrialRecord`` as JSON, so any process can rebuild every trial."""


def fingerprint(budget: Budget, seed: int) -> dict[str, Any]:
    """What a shared study must agree on to be resumed or joined: the budget's name and trial count, the seed."""
    return {"budget": budget.name, "seed": seed}


def trial_records(study: optuna.Study) -> list[TrialRecord]:
    """Every finished slot's trial, in slot order, as the process that ran it recorded it."""
    out = {}
    for trial in study.get_trials(deepcopy=False, states=shared.FINISHED):
        message = dict(trial.user_attrs[RECORD_ATTR])
        message["hyperparameters"] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in message["hyperparameters"].items()
        }
        message["intermediate"] = {int(k): v for k, v in message["intermediate"].items()}
        out[message["number"]] = TrialRecord(**message)
    return [out[slot] for slot in sorted(out)]


def _progress_line(
    progress: Progress, study: optuna.Study, budget: Budget, last: TrialRecord, started: float, before: int
) -> None:
    """Trials done across every process sharing the study, the best so far (among complete trials: a pruned one's
    score is an early rung's), and the time left at the rate seen since this process started."""
    now = shared.counts(study)
    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    best = max((t.value for t in complete if t.value is not None), default=math.nan)
    done = now["finished"]
    rate = (done - before) / max(time.monotonic() - started, 1e-9)
    left = (budget.trials - done) / rate if rate > 0 else math.nan
    elsewhere = f", {now['running']} running" if now["running"] else ""
    progress(
        f"trial {done}/{budget.trials} ({last.state}) reward {last.value:.2f}, best {best:.2f}, "
        f"{last.steps_per_second:,.0f} steps/s{elsewhere}, ~{left:.0f} s left"
    )
