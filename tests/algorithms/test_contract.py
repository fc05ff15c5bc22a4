"""The contract every registered learner keeps, and that each one learns: parametrised over the registry.

A learner registered through the ``pytest_marl.algorithms`` entry points (the nine of the seed paper, and any a
project adds) builds from its defaults and from its own HPO draws, names an unknown hyperparameter, trains within its
budget, stops when the pruner says so, hands back a policy that acts on a batch, and either gives the same result for
the same seed or declares that it cannot (``AlgorithmSpec.deterministic = False``, said in its docstring). On a
small grid each one beats the uniform random policy over several training seeds.
"""

from __future__ import annotations

import inspect
import statistics

import optuna
import pytest
import torch
from pytest_marl_algorithms.random_policy import RandomAlgorithm
from scipy import stats

from pytest_marl import get_scenario
from pytest_marl.api import Algorithm, Learner, TrainingRun
from pytest_marl.evaluation import evaluate
from pytest_marl.registry import default_registry

SMALL = {"grid_width": 6, "grid_height": 6, "episode_length": 20}
LEARNERS = sorted(name for name, spec in default_registry().algorithms.items() if spec.learns)


def small():
    return get_scenario("sar-v0", **SMALL)


def factory_of(name: str):
    return default_registry().algorithms[name].load()


def test_the_nine_algorithms_of_the_paper_are_registered() -> None:
    assert {"pg", "a2c", "a3c", "dqn", "rainbow", "sac", "ppo", "appo", "impala"} <= set(LEARNERS)


@pytest.mark.parametrize("name", LEARNERS)
def test_builds_from_defaults_and_from_its_draws(name: str) -> None:
    factory = factory_of(name)
    assert isinstance(factory, Learner)
    assert isinstance(factory(small(), {}, seed=0), Algorithm)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(3):
        factory(small(), factory.suggest(study.ask()), seed=0)


@pytest.mark.parametrize("name", LEARNERS)
def test_an_unknown_hyperparameter_is_named(name: str) -> None:
    with pytest.raises(ValueError, match="unknown hyperparameter\\(s\\) lr_typo"):
        factory_of(name)(small(), {"lr_typo": 1.0}, seed=0)


@pytest.mark.parametrize("name", LEARNERS)
def test_trains_within_its_budget_and_acts_on_a_batch(name: str) -> None:
    algorithm = factory_of(name)(small(), {}, seed=0)
    seen = []
    run = TrainingRun(steps=40_000, seed=0, on_checkpoint=lambda position, policy: seen.append(position) or False)
    algorithm.train(run)
    # one batch past the budget at most (an asynchronous learner's actors may have a few more in flight)
    assert 40_000 <= run.steps_done < 60_000 and run.episodes_done > 0
    assert len(seen) == 3 and seen == sorted(seen)  # the quarters of the budget
    policy = algorithm.policy()
    env = small().make_batched_env(num_envs=5)
    td = env.reset()
    policy.reset(5)
    actions = policy.act({g: td.get((g, "observation")) for g in ("lr", "hr")})
    assert set(actions) == {"lr", "hr"}
    for action in actions.values():
        assert action.shape[0] == 5 and ((action >= 0) & (action < 4)).all()


@pytest.mark.parametrize("name", LEARNERS)
def test_stops_when_pruned(name: str) -> None:
    algorithm = factory_of(name)(small(), {}, seed=0)
    run = TrainingRun(steps=100_000, seed=0, on_checkpoint=lambda position, policy: True)
    algorithm.train(run)
    assert run.pruned and run.steps_done < 50_000  # stopped at the first checkpoint, a quarter of the budget


@pytest.mark.parametrize("name", LEARNERS)
def test_same_seed_same_result_or_says_why_not(name: str) -> None:
    spec = default_registry().algorithms[name]
    factory = factory_of(name)
    if not spec.deterministic:
        assert spec.asynchronous and "not deterministic" in inspect.getmodule(factory).__doc__.lower()
        return
    results = []
    for _ in range(2):
        algorithm = factory(small(), {}, seed=3)
        algorithm.train(TrainingRun(steps=3000, seed=3))
        results.append(evaluate(algorithm.policy(), small(), 50, seed=1))
    assert results[0] == results[1]


LEARNING_STEPS = {"a2c": 120_000, "a3c": 150_000, "dqn": 100_000, "impala": 100_000, "rainbow": 130_000}
"""Training steps per seed on the small grid (80,000 unless listed): enough for each to beat random clearly."""
SMALL_GRID_HYPERPARAMETERS = {
    # The defaults are sized for 1.5M steps on sar-v0: hundreds of environments per batch. On a 6x6 grid with an
    # 80k-step budget that leaves too few updates, so the on-policy learners get small batches here (measured on 2
    # seeds each: ppo 13.1 and 10.9, a3c 13.1 and 14.8, appo 14.8 and 15.1, pg 11.3 and 15.4, against 16.37).
    "ppo": {"num_envs": 32},
    "a2c": {"num_envs": 8},
    # a3c at 80k steps spread over seeds more than it learnt (16.9, 13.4, 18.9: one run collapsed onto a
    # near-deterministic policy); a larger entropy bonus and 150k steps: 13.52, 13.47, 13.55 against 16.63
    "a3c": {"envs_per_worker": 16, "entropy_coef": 0.03},
    "appo": {"envs_per_actor": 16},
    "impala": {"envs_per_actor": 8, "rollout_steps": 20},
    "pg": {"num_envs": 8, "rollout_steps": 20, "learning_rate": 3e-3},
    # dqn's defaults (gamma 0.9, lr 1.5e-4, a target copy every 200 updates) do not beat random here within 150k
    # steps; faster-moving settings do
    "dqn": {"learning_rate": 1e-3, "target_update_freq": 25, "updates_per_batch": 8, "gamma": 0.99},
}


@pytest.mark.learning
@pytest.mark.parametrize("name", LEARNERS)
def test_beats_random_on_a_small_grid_over_seeds(name: str) -> None:
    """Three training runs (the unit of replication), each evaluated on 200 seeded episodes: every run's mean
    episode length is below the random policy's, and the pooled episodes are shorter at p < 0.01 (one-sided Welch).
    Measured (``--run-learning -n 2``, 9.5 min): 7 of the 9 pass; a3c and impala, whose runs are not repeatable,
    did not on that run (a3c's seeds 16.9, 13.4, 18.9 against random's 16.4). a3c's settings since (entropy 0.03,
    150k steps) gave 13.52, 13.47, 13.55 against 16.63 in the same computation; impala is not re-measured."""
    torch.set_num_threads(1)
    scenario = small()
    random = evaluate(RandomAlgorithm(scenario, {}, 0).policy(), scenario, 200, seed=11)
    random_lengths = list(random.lengths)
    runs = []
    for seed in (0, 1, 2):
        algorithm = factory_of(name)(scenario, SMALL_GRID_HYPERPARAMETERS.get(name, {}), seed=seed)
        algorithm.train(TrainingRun(steps=LEARNING_STEPS.get(name, 80_000), seed=seed))
        runs.append(list(evaluate(algorithm.policy(), scenario, 200, seed=11).lengths))
    means = [statistics.fmean(r) for r in runs]
    pooled = [length for r in runs for length in r]
    p = stats.ttest_ind(pooled, random_lengths, equal_var=False, alternative="less").pvalue
    assert all(m < statistics.fmean(random_lengths) for m in means) and p < 0.01, (means, p)
