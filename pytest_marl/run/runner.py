"""Runs one evaluation case: what ``MarlCase.runtest`` does, kept apart so the suite module stays light.

A reference algorithm is evaluated as it is. A learning algorithm is tuned by an HPO study (``pytest_marl.run.hpo``),
then reported in two views:

- the distribution over all trials, as the paper's Table 3 and Figures 7-8 show it: the mean over trials of each
  trial's mean episode length and reward, with the standard error over trials (keys ``trials_*``);
- the best trial's hyperparameters re-trained on fresh seeds and evaluated, pooled over those seeds: what a user who
  wants to deploy needs (the unprefixed keys, which thresholds gate by default).

Everything a case does goes into its MCAP log (``pytest_marl.logs``) as it happens: HPO trials, training
progress, every evaluation episode with per-agent detail, a few episodes step by step for Foxglove (when the
scenario has a ``replay``), and the evaluated policy's weights as an attachment.
"""

from __future__ import annotations

import dataclasses
import io
import json
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from ..api import Policy, Scenario
from ..core import metrics, options, topics
from ..core.case import Case, stable_seed
from ..core.files import jsonable
from ..core.metrics import GATED, TRIALS_PREFIX, Metric, declared
from ..core.stats import mean_and_se
from ..evaluation import EvaluationResult, evaluate
from ..logs import CaseLogWriter
from ..spec import resolve
from .hpo import slots, study
from .hpo.storage import make_storage
from .training import build, train_once

with warnings.catch_warnings():
    # torchrl 0.14 warns at import about its own deprecated weight updaters, which nothing here uses.
    warnings.simplefilter("ignore", DeprecationWarning)
    import torchrl.collectors  # noqa: F401


@dataclasses.dataclass(frozen=True, kw_only=True)
class RunContext:
    run_dir: Path
    """Where this run's files go (the Optuna journal; the logs folder by default)."""
    run_id: str
    """Shared by the controller and every xdist worker; names studies in a shared RDB storage."""
    storage_url: str | None
    """``--marl-storage``: an RDB URL, or None for the journal file in ``run_dir``."""
    threads: int
    replay_episodes: int = 3
    """Evaluation episodes recorded step by step for Foxglove (0: none)."""
    heartbeat: int = options.HEARTBEAT_SECONDS
    """``--marl-heartbeat``: seconds between a running trial's heartbeats in an RDB storage."""
    outage_seconds: float = options.OUTAGE_SECONDS
    """``--marl-storage-outage``: how long the case waits for an RDB storage that stopped answering."""
    recording: bool = False
    """``--marl-save-baselines``: a learner case re-trains its algorithm's ``Budget.baseline_seeds``."""
    first_look: Callable[[Case, dict[str, list[float]]], str] | None = None
    """Whether a case's first re-trained seeds decide its baseline comparison (``gate.first_look``, which the plugin
    hands in with its baselines folder and gate settings): ``"more"`` trains its budget's ``more_seeds_for``. None: no
    sequential test."""


@dataclasses.dataclass
class CaseOutcome:
    summary: dict[str, Any]
    """The row of the results table (metrics with standard errors, trials summary, best trial)."""
    evaluation: EvaluationResult
    """Every final evaluation episode (pooled over re-training seeds for a learner)."""
    trials: list[Any] = dataclasses.field(default_factory=list)
    """``study.TrialRecord`` of every trial (learners only)."""
    robustness: dict[str, Any] | None = None
    """The policy on generated scenario variations (``pytest_marl.run.robustness``), when the case declares them."""
    final: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    """A learner's re-trained best, one sample per re-training seed (``baselines.final_samples``): the gate's second
    family of training runs."""
    ran_retraining: bool = True
    """False when another process sharing the case (``--marl-run``) re-trained the best trial on the first seed:
    this process's log then holds the trials and the final episodes, but not the weights, replays or variations."""


def run_case(
    case: Case, context: RunContext, *, progress: Callable[[str], None], log: CaseLogWriter | None = None
) -> CaseOutcome:
    """Run the case, writing what it does into ``log``; see the module docstring."""
    torch.set_num_threads(context.threads)
    torch.manual_seed(case.seed)
    scenario = Scenario(case.scenario)
    factory = case.algorithm.load()
    eval_seed = stable_seed(case.seed, "evaluation")

    def record(topic: str, message: dict[str, Any]) -> None:
        if log is not None:
            log.write(topic, message)
            if topic == topics.TRIAL or message.get("last"):
                log.flush()  # a killed worker keeps every finished trial and evaluation

    if not case.algorithm.learns:
        policy = build(
            factory, name=case.algorithm.name, scenario=scenario, hyperparameters={}, seed=case.seed
        ).policy()
        result = evaluate(policy, scenario, case.eval_episodes, eval_seed, detail=True)
        _record_episodes(record, result, retrain=0, offset=0)
        _record_policy(log, case, scenario, policy, eval_seed, context.replay_episodes)
        return CaseOutcome(result.summary(), result, robustness=_robustness(case, policy, record))

    budget = case.budget
    storage = make_storage(
        context.storage_url,
        context.run_dir,
        heartbeat=context.heartbeat,
        outage_seconds=context.outage_seconds,
        progress=progress,
    )
    study_name = f"{context.run_id}/{case.id}"
    if budget.trials == 0:
        # no study: the case's configuration is the algorithm's defaults with the budget's changes, trained on the
        # re-training seeds alone (the ci budget: a trial of that configuration would be one more seed, evaluated
        # on other episodes, and cost as much)
        outcome = study.no_study(case.algorithm.name, budget)
    else:
        objective = study.trial_objective(
            scenario=scenario,
            factory=factory,
            name=case.algorithm.name,
            method=case.hpo_method,
            budget=budget,
            seed=case.seed,
            record=record,
        )
        outcome = study.run_study(
            study_name=study_name,
            storage=storage,
            method=case.hpo_method,
            budget=budget,
            seed=case.seed,
            objective=objective,
            progress=progress,
            record=record,
        )

    seeds_wanted = budget.seeds(case.algorithm.name, context.recording)
    more_seeds = budget.more_seeds(case.algorithm.name, context.recording) if context.first_look else 0
    planned = [seeds_wanted]  # the seeds this case trains: its first ones, and the sequential test's more

    def retrain(index: int) -> dict[str, Any]:
        """Re-train the best trial on fresh seed ``index`` and evaluate it: each seed in one of the processes sharing
        the case. Seed 0's process also saves the policy, records its replays and evaluates the variations."""
        if index >= planned[0]:  # a budget without re-training: one empty slot, so the case still ends
            return {"evaluation": dataclasses.asdict(EvaluationResult([], [], [])), "robustness": None}

        def report(position: int, score: dict[str, float]) -> bool:
            record(topics.PROGRESS, {"phase": "retrain", "retrain": index, "at": position, **score})
            return False

        trained = train_once(
            factory,
            name=case.algorithm.name,
            scenario=scenario,
            hyperparameters=outcome.best.hyperparameters,
            seed=stable_seed(case.seed, "retrain", index),
            **budget.run_limits(),
            checkpoint_seed=stable_seed(case.seed, "checkpoint"),
            report=report,
        )
        result = evaluate(trained.policy, scenario, case.eval_episodes, stable_seed(eval_seed, index), detail=True)
        _record_episodes(record, result, retrain=index, offset=index * case.eval_episodes)
        what = f"best trial {outcome.best.number}" if outcome.trials else "the configuration"
        progress(f"trained {what} on seed {index + 1}/{planned[0]} ({trained.steps_per_second:,.0f} steps/s)")
        robustness = None
        if index == 0:
            _record_policy(log, case, scenario, trained.policy, stable_seed(eval_seed, 0), context.replay_episodes)
            robustness = _robustness(case, trained.policy, record)
        # through JSON here too, so the process that ran a seed reports exactly what the others read back
        return json.loads(json.dumps(jsonable({"evaluation": dataclasses.asdict(result), "robustness": robustness})))

    fingerprint = {
        **study.fingerprint(budget, case.seed),
        "eval_episodes": case.eval_episodes,
        "best_trial": outcome.best.number,
    }
    seeds = slots.each_slot(
        f"{study_name}:final",
        storage,
        slot_count=max(1, seeds_wanted),
        fingerprint=fingerprint,
        work=retrain,
        progress=progress,
    )
    if more_seeds:  # only where the plugin handed in its first look
        assert context.first_look is not None
        first = _seed_means(seeds, metrics.reported(case.scenario))
        decision = context.first_look(case, first) if first["rewards"] else "pass"
        if decision == "more":
            planned[0] = seeds_wanted + more_seeds
            progress(
                f"the first {seeds_wanted} seeds are undecided against the baseline (sequential test): "
                f"{more_seeds} more"
            )
            seeds = seeds + slots.each_slot(
                f"{study_name}:final-more",
                storage,
                slot_count=more_seeds,
                fingerprint={**fingerprint, "after_seeds": seeds_wanted},
                work=lambda slot: retrain(seeds_wanted + slot),
                progress=progress,
            )
    pooled = EvaluationResult([], [], [])
    reported = metrics.reported(case.scenario)
    final = _seed_means(seeds, reported)
    for index, (result, mine) in enumerate(seeds):
        evaluation = EvaluationResult(**result["evaluation"])
        if not mine:  # this process's log gets the episodes of the seeds others ran, so every log can be gated
            _record_episodes(record, evaluation, retrain=index, offset=pooled.episodes)
        pooled = pooled + evaluation
    robustness, ran_retraining = seeds[0][0]["robustness"], seeds[0][1]
    summary = {
        **pooled.summary(),
        **trials_summary(outcome.trials, reported),
        "best_trial": outcome.best.number,
        "best_hyperparameters": jsonable(outcome.best.hyperparameters),
    }
    final = final if final["rewards"] else {}
    if case.reference is not None and final:
        summary.update(_beside_reference(case, scenario, final, eval_seed, progress))
    return CaseOutcome(summary, pooled, outcome.trials, robustness, final=final, ran_retraining=ran_retraining)


def _seed_means(seeds: Sequence[tuple[dict[str, Any], bool]], reported: Sequence[Metric]) -> dict[str, list[float]]:
    """Each re-trained seed's means (``each_slot``'s results), one list per reported metric's sample key."""
    out: dict[str, list[float]] = {metric.sample_key: [] for metric in reported}
    for result, _ in seeds:
        evaluation = EvaluationResult(**result["evaluation"])
        if evaluation.episodes:
            summary = evaluation.summary()
            for metric in reported:
                out[metric.sample_key].append(summary[metric.name])
    return out


def _beside_reference(
    case: Case, scenario: Scenario, final: dict[str, list[float]], eval_seed: int, progress: Callable[[str], None]
) -> dict[str, Any]:
    """The budget's reference policy (``random``) on the episodes of each re-training seed: per gated metric its
    mean (``reference_<metric>``; per seed: ``reference_seeds_<metric>``) and the one-sided Welch p-value, over
    training runs (one mean per seed on each side), that the learner is better (``reference_p_<metric>``)."""
    from ..core.stats import worse_p_value

    assert case.reference is not None
    policy = build(
        case.reference.load(), name=case.reference.name, scenario=scenario, hyperparameters={}, seed=case.seed
    ).policy()
    reported = metrics.reported(case.scenario)
    seeds = len(final[GATED[0].sample_key])
    means: dict[str, list[float]] = {metric.name: [] for metric in reported}
    for index in range(seeds):
        summary = evaluate(policy, scenario, case.eval_episodes, stable_seed(eval_seed, index)).summary()
        for metric in reported:
            means[metric.name].append(summary[metric.name])
    out: dict[str, Any] = {"reference": case.reference.name}
    # which way is better: the scenario's declaration where it gates the metric, else the metric's usual way
    higher = {metric.name: metric.higher_is_better for metric in (*reported, *declared(case.scenario))}
    for metric in reported:
        out[f"reference_{metric.name}"] = sum(means[metric.name]) / seeds
        out[f"reference_seeds_{metric.name}"] = means[metric.name]
        # "the reference is worse than the learner": small when the learner is better
        out[f"reference_p_{metric.name}"] = worse_p_value(
            final[metric.sample_key], means[metric.name], higher_is_better=higher[metric.name]
        )
    lead = metrics.lead(case.scenario)
    out["reference_metric"] = lead.name
    progress(
        f"beside {case.reference.name} on the same episodes: {lead.name} {sum(final[lead.sample_key]) / seeds:.2f} vs "
        f"{out['reference_' + lead.name]:.2f} over {seeds} training runs (p = {out['reference_p_' + lead.name]:.2g})"
    )
    return out


def _robustness(case: Case, policy: Policy | None, record: Callable[[str, dict[str, Any]], None]) -> Any:
    if case.robustness is None or policy is None:
        return None
    from .robustness import evaluate_variations

    return evaluate_variations(
        case.scenario, policy, plan=case.robustness, seed=case.seed, case_id=case.id, record=record
    )


def _record_episodes(
    record: Callable[[str, dict[str, Any]], None], result: EvaluationResult, retrain: int, offset: int
) -> None:
    for i in range(result.episodes):
        record(
            topics.EPISODE,
            {
                "episode": offset + i,
                "retrain": retrain,
                "length": result.lengths[i],
                "reward": result.rewards[i],
                "found": result.successes[i],
                **({"teams": {team: returns[i] for team, returns in result.teams.items()}} if result.teams else {}),
                "agents": result.agents[i] if result.agents else {},
                "last": i == result.episodes - 1,
            },
        )


def _record_policy(
    log: CaseLogWriter | None, case: Case, scenario: Scenario, policy: Policy, seed: int, replay_episodes: int
) -> None:
    """The policy's weights as an attachment, and a few of its episodes step by step (when the scenario can)."""
    if log is None:
        return
    state_dict = getattr(policy, "state_dict", None)
    if callable(state_dict):
        buffer = io.BytesIO()
        torch.save(state_dict(), buffer)
        log.attach(topics.WEIGHTS_ATTACHMENT, buffer.getvalue(), media_type="application/x-pytorch")
    if replay_episodes > 0 and case.scenario.replay is not None:
        replay = resolve(case.scenario.replay, what=f"replay of scenario {case.scenario.id!r}")
        replay(scenario, policy, replay_episodes, seed, log.write, time.time_ns())


def trials_summary(trials: list[Any], reported: Sequence[Metric] = GATED) -> dict[str, float]:
    """Mean ± SE over trials of each trial's mean of every reported metric (episode length, reward, success rate
    and each team's return)."""
    out: dict[str, float] = {"trials": len(trials), "trials_pruned": sum(t.state == "pruned" for t in trials)}
    if not trials:  # a budget without a study (trials = 0): nothing to summarise over
        return out
    for metric in reported:
        mean, se = mean_and_se([t.summary[metric.name] for t in trials])
        out[TRIALS_PREFIX + metric.name], out[TRIALS_PREFIX + metric.se_key] = mean, se
    return out
