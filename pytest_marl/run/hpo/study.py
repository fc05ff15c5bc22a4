"""Hyperparameter optimisation with Optuna, as in the seed paper (sections 2.6, 4.1.3 and 4.2).

The methods are registered specs (``pytest_marl.spec.HpoMethodSpec``; the built-ins ``random`` and ``basha`` are in
``pytest_marl.run.hpo.methods``): a sampler, and a pruner fed by the evaluations a learner reports at each checkpoint of
its training.

A trial trains one set of hyperparameters for the budget's episodes and is scored by the mean episode reward on
seeded evaluation episodes (the paper's objective, equation (1)). The study lives in an Optuna storage: by default a
journal file under the run's folder (no server, safe for several processes), or any RDB URL (``--marl-storage``,
for example PostgreSQL) shared by several processes or machines.

The search regions of Table 2 are in ``regions`` (public as ``pytest_marl.hpo``); the study's storage in ``storage``,
and the slots its processes share in ``slots``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from typing import Any

import optuna

from ...api import Learner, Scenario
from ...core import topics
from ...core.budgets import Budget
from ...core.case import stable_seed
from ...core.files import jsonable
from ...core.metrics import HPO_OBJECTIVE
from ...evaluation import evaluate
from ...spec import HpoMethodSpec
from ..training import train_once
from . import slots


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
        slot = slots.slot_of(trial)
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
        self._samplers.pop(slots.slot_of(trial), self._for(trial)).after_trial(study, trial, state, values)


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


def trial_objective(
    *,
    scenario: Scenario,
    factory: Any,
    name: str,
    method: HpoMethodSpec,
    budget: Budget,
    seed: int,
    record: Record | None = None,
) -> Callable[[optuna.Trial], TrialRecord]:
    """The objective of one case's study: train the trial's hyperparameters on its slot's seed for the budget, scored
    on seeded evaluation episodes; a ``TypeError`` when ``factory`` is no ``Learner`` (it cannot be tuned)."""
    if not isinstance(factory, Learner):
        raise TypeError(
            f"algorithm {name!r}: {factory!r} has no suggest(trial) method, so it cannot be tuned; a learner's factory "
            "is a pytest_marl.api.Learner"
        )
    return functools.partial(
        train_trial,
        scenario=scenario,
        factory=factory,
        name=name,
        method=method,
        budget=budget,
        seed=seed,
        record=record,
    )


def train_trial(
    trial: optuna.Trial,
    *,
    scenario: Scenario,
    factory: Learner,
    name: str,
    method: HpoMethodSpec,
    budget: Budget,
    seed: int,
    record: Record | None,
) -> TrialRecord:
    """One HPO trial: its hyperparameters (the defaults with the budget's changes, plus the method's draw), trained on
    the slot's seed with a report at each checkpoint (which the method's pruner may stop), then evaluated."""
    slot = slots.trial_slot(trial)
    # slot 0 of a budget with first_trial_defaults trains the defaults (with the budget's changes to them), and so
    # does every slot of a method that does not search: no draw, so no params in the study
    defaults = dict(budget.hyperparameters.get(name, {}))
    drawn = method.searches and not (budget.first_trial_defaults and slot == 0)
    hyperparameters = {**defaults, **factory.suggest(trial)} if drawn else defaults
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
        name=name,
        scenario=scenario,
        hyperparameters=hyperparameters,
        seed=stable_seed(seed, "trial", slot),
        **budget.run_limits(),
        # the same episodes for every trial: comparable reports
        checkpoint_seed=stable_seed(seed, "checkpoint"),
        report=report,
    )
    summary = evaluate(trained.policy, scenario, budget.trial_eval_episodes, stable_seed(seed, "trial-eval")).summary()
    return TrialRecord(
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


def run_study(
    *,
    study_name: str,
    storage: optuna.storages.BaseStorage,
    method: HpoMethodSpec,
    budget: Budget,
    seed: int,
    objective: Callable[[optuna.Trial], TrialRecord],
    progress: Progress | None = None,
    record: Record | None = None,
) -> StudyOutcome:
    """Open the case's study (its ``budget.trials`` slots, its sampler seeded per slot, the method's pruner) and run
    ``objective`` (``trial_objective``) on slots until none is left; the same seed gives the same trials on CPU.

    The slots are shared by every process that runs this case on ``storage`` (``slots.run_slots``): this one waits
    for slots running elsewhere and returns every slot's trial, its own and the others'. ``progress`` gets a line per
    trial for the terminal; ``record`` gets every finished trial (``topics.TRIAL``) as it happens, so an interrupted
    case log still holds the trials done so far (the other processes' trials are recorded at the end)."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = slots.open_study(
        study_name,
        storage,
        slot_count=budget.trials,
        fingerprint=fingerprint(budget, seed),
        sampler=SlotSeededSampler(
            functools.partial(method.make_sampler, trials=budget.trials), stable_seed(seed, "sampler")
        ),
        pruner=method.make_pruner(),
    )
    started, finished_before = time.monotonic(), slots.counts(study)["finished"]

    def run(trial: optuna.Trial) -> tuple[TrialRecord, dict[str, Any]]:
        trial_record = objective(trial)
        message = jsonable(dataclasses.asdict(trial_record))
        trial.set_user_attr(RECORD_ATTR, message)
        # shown by optuna-dashboard beside each trial
        trial.set_user_attr("summary", message["summary"])
        trial.set_user_attr("hyperparameters", message["hyperparameters"])
        if trial_record.state == "pruned":
            study.tell(trial, state=optuna.trial.TrialState.PRUNED)
        else:
            study.tell(trial, trial_record.value)
        return trial_record, message

    def done(ran: tuple[TrialRecord, dict[str, Any]]) -> None:
        trial_record, message = ran
        if record is not None:
            record(topics.TRIAL, message)
        if progress is not None:
            _progress_line(progress, study, budget, trial_record, started, finished_before)

    def waiting_line(now: dict[str, int]) -> str:
        return f"{now['finished']}/{budget.trials} trials done, {now['running']} running elsewhere: waiting"

    mine = slots.run_slots(study, run, waiting_line=waiting_line, done=done, progress=progress)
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
    for trial in study.get_trials(deepcopy=False, states=slots.FINISHED):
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
    now = slots.counts(study)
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
