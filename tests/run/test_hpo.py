"""HPO: the Table 2 search regions, TrainingRun checkpoints, deterministic studies, pruning, storages."""

from __future__ import annotations

import dataclasses
import multiprocessing
import statistics
from pathlib import Path

import optuna
import pytest
import torch
from pytest_marl_algorithms.sweep import SweepAlgorithm

from pytest_marl import get_scenario, hpo
from pytest_marl.api import TrainingRun
from pytest_marl.core.budgets import SMOKE
from pytest_marl.run.hpo.methods import BASHA, RANDOM
from pytest_marl.run.hpo.storage import make_storage
from pytest_marl.run.hpo.study import StudyOutcome, TrialRecord, run_study, trial_objective
from pytest_marl.spec import HpoMethodSpec


def sampled(suggest, n: int = 200) -> list[dict]:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    return [suggest(study.ask()) for _ in range(n)]


def test_common_region_is_table_2() -> None:
    for values in sampled(hpo.suggest_common):
        assert 1e-7 <= values["learning_rate"] <= 1e-2
        assert 1 <= len(values["hidden_sizes"]) <= 3 and set(values["hidden_sizes"]) <= {64, 128, 256, 512}
        assert 0.9 <= values["gamma"] <= 0.9999
        assert 1 <= values["max_grad_norm"] <= 100
    assert {len(v["hidden_sizes"]) for v in sampled(hpo.suggest_common)} == {1, 2, 3}


def test_replay_and_actor_critic_regions() -> None:
    for values in sampled(hpo.suggest_replay):
        assert values["buffer_size"] in (10_000, 25_000, 50_000, 100_000)
        assert values["epsilon_timesteps"] in (5_000, 10_000, 50_000)
        assert 1 <= values["learning_starts"] <= 5000 and 1 <= values["target_update_freq"] <= 1000
    for values in sampled(lambda t: {**hpo.suggest_actor_critic(t), **hpo.suggest_clip(t)}):
        assert 0 <= values["critic_coef"] <= 1
        assert hpo.ENTROPY_COEFFICIENT_RANGE[0] <= values["entropy_coef"] <= 0.5
        assert hpo.CLIP_RANGE[0] <= values["clip_epsilon"] <= 1


def test_checkpoints_fall_on_the_budget_quarters() -> None:
    seen = []
    run = TrainingRun(episodes=100, seed=0, on_checkpoint=lambda done, policy: seen.append(done) or False)
    stops = [run.collected(None, steps=0, episodes=0 if done == 0 else 10) for done in range(0, 101, 10)]
    assert seen == [30, 50, 80]  # the first batch at or past 25, 50 and 75 episodes
    assert stops == [False] * 10 + [True]


def test_the_deprecated_checkpoint_still_counts_and_says_what_to_write_instead() -> None:
    seen = []
    run = TrainingRun(episodes=100, seed=0, on_checkpoint=lambda done, policy: seen.append(done) or False)
    with pytest.warns(DeprecationWarning, match=r"removed in pytest-marl 0\.3\.0: .*run\.collected\(policy, steps="):
        stops = [run.checkpoint(done, None) for done in range(0, 101, 10)]
    assert seen == [30, 50, 80] and stops == [False] * 10 + [True]
    # on a steps budget an episode counts as the scenario's episode limit, an upper bound on its steps
    run = TrainingRun(steps=1000, seed=0, episode_steps=100)
    with pytest.warns(DeprecationWarning):
        assert [run.checkpoint(done, None) for done in (3, 9, 10)] == [False, False, True]
    assert run.steps_done == 1000 and run.episodes_done == 10
    with pytest.warns(DeprecationWarning), pytest.raises(TypeError, match="declares no episode limit"):
        TrainingRun(steps=1000, seed=0).checkpoint(1, None)


class SkilledPolicy:
    """Each agent, each step, takes the sweep's action with probability ``skill`` and otherwise moves up (action 0,
    so an unskilled team ends pressed against the top wall): on the study's scenario the mean episode reward rises
    steadily with skill, about 1 at skill 0 to 10 at skill 1, clearly so even on the 10 episodes of a checkpoint."""

    def __init__(self, scenario, skill: float) -> None:
        self.skill = skill
        self.sweep = SweepAlgorithm(scenario, {}, 0).policy()
        self.generator = torch.Generator()

    def reset(self, num_envs: int) -> None:
        self.sweep.reset(num_envs)
        self.generator.manual_seed(0)

    def act(self, observations):
        sweep = self.sweep.act(observations)
        return {
            group: torch.where(torch.rand(action.shape, generator=self.generator) < self.skill, action, 0)
            for group, action in sweep.items()
        }


class FakeLearner:
    """Learns nothing, but its one hyperparameter sets how good its policy is, so TPE and pruning have real signal."""

    @staticmethod
    def suggest(trial):
        return {"skill": trial.suggest_float("skill", 0.0, 1.0)}

    def __init__(self, scenario, hyperparameters, seed):
        self.scenario = scenario
        self.skill = hyperparameters.get("skill", 1.0)  # the default: a skilled policy
        self.episodes_trained = 0

    def train(self, run):
        for done in range(10, run.episodes + 1, 10):
            self.episodes_trained = done
            if run.collected(self.policy(), steps=0, episodes=10):  # it plays no steps: its skill is given
                return

    def policy(self):
        return SkilledPolicy(self.scenario, self.skill)


METHODS = {"random": RANDOM, "basha": BASHA}


def study(method: str, tmp_path: Path, name: str = "case", trials: int = 12, **budget: object) -> StudyOutcome:
    budget = dataclasses.replace(
        SMOKE,
        trials=trials,
        steps_per_trial=None,
        episodes_per_trial=40,
        trial_eval_episodes=20,
        checkpoint_eval_episodes=10,
        **budget,
    )
    scenario = get_scenario("sar-v0", grid_width=8, grid_height=8, episode_length=20)
    objective = trial_objective(
        scenario=scenario, factory=FakeLearner, name="fake", method=METHODS[method], budget=budget, seed=7
    )
    return run_study(
        study_name=name,
        storage=make_storage(None, tmp_path),
        method=METHODS[method],
        budget=budget,
        seed=7,
        objective=objective,
    )


def skill(trial: TrialRecord) -> float:
    return trial.params["skill"]


@pytest.mark.parametrize("method", ["random", "basha"])
def test_same_seed_same_trials(method: str, tmp_path: Path) -> None:
    first, second = study(method, tmp_path / "a"), study(method, tmp_path / "b")
    assert [(t.params, t.state, t.value) for t in first.trials] == [(t.params, t.state, t.value) for t in second.trials]
    assert first.best.number == second.best.number


def test_a_budget_can_start_its_study_from_the_defaults(tmp_path: Path) -> None:
    first, *drawn = study("basha", tmp_path / "defaults", trials=5, first_trial_defaults=True).trials
    assert (first.number, first.params, first.hyperparameters) == (0, {}, {})
    assert [sorted(t.params) for t in drawn] == [["skill"]] * 4
    assert first.value == max(t.value for t in [*drawn, first])  # the defaults here are the most skilled policy
    assert "skill" in study("basha", tmp_path / "drawn", trials=2).trials[0].params


def test_the_best_trial_is_a_skilled_one_and_tpe_looks_where_skill_is(tmp_path: Path) -> None:
    outcomes = {method: study(method, tmp_path / method, trials=20) for method in ("random", "basha")}
    for outcome in outcomes.values():
        skills = [skill(t) for t in outcome.trials]
        assert skill(outcome.best) > statistics.median(skills), (skill(outcome.best), skills)
    # same seed, same first trials; after them TPE (basha's sampler) draws more skill than random search does
    later = {method: [skill(t) for t in outcome.trials[10:]] for method, outcome in outcomes.items()}
    assert statistics.mean(later["basha"]) > statistics.mean(later["random"]) + 0.1, later


def test_basha_prunes_the_unskilled_and_random_does_not(tmp_path: Path) -> None:
    trials = study("basha", tmp_path / "basha", trials=20).trials
    pruned = [skill(t) for t in trials if t.state == "pruned"]
    complete = [skill(t) for t in trials if t.state == "complete"]
    assert pruned and complete
    assert statistics.median(pruned) < statistics.median(complete), (pruned, complete)
    assert all(t.state == "complete" for t in study("random", tmp_path / "random", trials=20).trials)


def test_pruned_trials_are_still_scored_and_reported(tmp_path: Path) -> None:
    outcome = study("basha", tmp_path, trials=20)
    pruned = [t for t in outcome.trials if t.state == "pruned"]
    assert pruned and all(t.summary["episodes"] == 20 for t in pruned)
    assert all(t.episodes_trained < 40 for t in pruned)
    assert outcome.best.state == "complete"


def _worker(path: str, index: int) -> None:
    study("basha", Path(path), name=f"case-{index}", trials=3)


@pytest.mark.slow
def test_journal_storage_is_safe_for_several_processes(tmp_path: Path) -> None:
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=_worker, args=(str(tmp_path), i)) for i in range(3)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=120)
    assert [w.exitcode for w in workers] == [0, 0, 0]
    storage = make_storage(None, tmp_path)
    names = sorted(s.study_name for s in optuna.get_all_study_summaries(storage))
    assert names == ["case-0", "case-1", "case-2"]


@pytest.mark.parametrize(("trials", "startup"), [(4, 2), (10, 3), (100, 10)])
def test_bashas_tpe_models_the_later_trials_at_every_shipped_budget(trials: int, startup: int) -> None:
    """Optuna's default of 10 random start-up trials made BASHA random search plus pruning at smoke (4 trials) and
    long (10): the start-up is sized to the study, and the study's sampler is built with the budget's count."""
    sampler = BASHA.make_sampler(0, trials=trials)
    assert isinstance(sampler, optuna.samplers.TPESampler)
    assert sampler._n_startup_trials == startup
    # a trial past the start-up is drawn by TPE's model, not at random: on x -> (x - 0.9)^2 it draws near the best
    study = optuna.create_study(sampler=BASHA.make_sampler(1, trials=trials))
    study.optimize(lambda t: (t.suggest_float("x", 0, 1) - 0.9) ** 2, n_trials=startup + 12)
    modelled = [t.params["x"] for t in study.trials[startup:]]
    assert sum(abs(x - 0.9) < 0.25 for x in modelled) >= 8


def test_an_rdb_url_is_used_as_storage(tmp_path: Path) -> None:
    storage = make_storage(f"sqlite:///{tmp_path / 'studies.db'}", tmp_path)
    assert isinstance(storage, optuna.storages.RDBStorage)


def test_an_hpo_method_spec_builds_its_sampler_and_pruner() -> None:
    # (An unknown --marl-hpo name is a usage error listing the registered ones: tests/plugin/test_suite.py.)
    assert isinstance(BASHA.make_sampler(0), optuna.samplers.TPESampler)
    assert isinstance(BASHA.make_pruner(), optuna.pruners.SuccessiveHalvingPruner)
    assert isinstance(RANDOM.make_pruner(), optuna.pruners.NopPruner)
    with pytest.raises(ValueError, match="HPO method name 'Grid' is not valid"):
        HpoMethodSpec(name="Grid", sampler="a:b")


def test_a_learner_without_suggest_cannot_be_tuned(tmp_path: Path) -> None:
    class NoSuggest:
        def __init__(self, scenario, hyperparameters, seed):
            pass

    with pytest.raises(TypeError, match=r"algorithm 'nosuggest': .* has no suggest\(trial\) method"):
        trial_objective(
            scenario=get_scenario("sar-v0"), factory=NoSuggest, name="nosuggest", method=RANDOM, budget=SMOKE, seed=0
        )
