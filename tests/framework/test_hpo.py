"""HPO: the Table 2 search regions, TrainingRun checkpoints, deterministic studies, pruning, storages."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import optuna
import pytest
from pytest_marl_algorithms.random_policy import RandomPolicy

from pytest_marl import get_scenario, hpo
from pytest_marl.api import TrainingRun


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
    stops = [run.checkpoint(done, None) for done in range(0, 101, 10)]
    assert seen == [30, 50, 80]  # the first batch at or past 25, 50 and 75 episodes
    assert stops == [False] * 10 + [True]


class FakeLearner:
    """Learns nothing; its intermediate scores depend on its one hyperparameter, so TPE and pruning have signal."""

    @staticmethod
    def suggest(trial):
        return {"skill": trial.suggest_float("skill", 0.0, 1.0)}

    def __init__(self, scenario, hyperparameters, seed):
        self.skill = hyperparameters["skill"]
        self.episodes_trained = 0

    def train(self, run):
        for done in range(10, run.episodes + 1, 10):
            self.episodes_trained = done
            if run.checkpoint(done, self.policy()):
                return

    def policy(self):
        policy = RandomPolicy({"lr": 4, "hr": 4}, seed=int(self.skill * 1000))
        return policy


def study(method: str, tmp_path: Path, name: str = "case", trials: int = 12) -> hpo.StudyOutcome:
    return hpo.run_study(
        scenario=get_scenario("sar-v0", grid_width=8, grid_height=8, episode_length=20),
        factory=FakeLearner,
        method=method,
        study_name=name,
        storage=hpo.make_storage(None, tmp_path),
        trials=trials,
        episodes_per_trial=40,
        trial_eval_episodes=20,
        checkpoint_eval_episodes=10,
        seed=7,
    )


@pytest.mark.parametrize("method", ["random", "basha"])
def test_same_seed_same_trials(method: str, tmp_path: Path) -> None:
    first, second = study(method, tmp_path / "a"), study(method, tmp_path / "b")
    assert [(t.params, t.state, t.value) for t in first.trials] == [(t.params, t.state, t.value) for t in second.trials]
    assert first.best.number == second.best.number


def test_basha_prunes_and_random_does_not(tmp_path: Path) -> None:
    assert any(t.state == "pruned" for t in study("basha", tmp_path / "basha", trials=20).trials)
    assert all(t.state == "complete" for t in study("random", tmp_path / "random", trials=20).trials)


def test_pruned_trials_are_still_scored_and_reported(tmp_path: Path) -> None:
    outcome = study("basha", tmp_path, trials=20)
    pruned = [t for t in outcome.trials if t.state == "pruned"]
    assert pruned and all(t.summary["episodes"] == 20 for t in pruned)
    assert all(t.episodes_trained < 40 for t in pruned)
    assert outcome.best.state == "complete"


def _worker(path: str, index: int) -> None:
    study("basha", Path(path), name=f"case-{index}", trials=3)


def test_journal_storage_is_safe_for_several_processes(tmp_path: Path) -> None:
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=_worker, args=(str(tmp_path), i)) for i in range(3)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=120)
    assert [w.exitcode for w in workers] == [0, 0, 0]
    storage = hpo.make_storage(None, tmp_path)
    names = sorted(s.study_name for s in optuna.get_all_study_summaries(storage))
    assert names == ["case-0", "case-1", "case-2"]


def test_an_rdb_url_is_used_as_storage(tmp_path: Path) -> None:
    storage = hpo.make_storage(f"sqlite:///{tmp_path / 'studies.db'}", tmp_path)
    assert isinstance(storage, optuna.storages.RDBStorage)


def test_unknown_method_is_named() -> None:
    with pytest.raises(ValueError, match="unknown HPO method 'grid': known methods are random, basha"):
        hpo.make_sampler("grid", 0)
