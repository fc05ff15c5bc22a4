"""The contract every registered learner keeps, and that each one learns: parametrised over the registry.

A learner registered through the ``pytest_marl.algorithms`` entry points (the nine of the seed paper, and any a
project adds) builds from its defaults and from its own HPO draws, names an unknown hyperparameter, trains within its
budget, stops when the pruner says so, hands back a policy that acts on a batch, and either gives the same result for
the same seed or declares that it cannot (``AlgorithmSpec.deterministic = False``, said in its docstring). That each
one beats the uniform random policy over several training seeds is what the suite's ``ci`` cases gate (CI runs
them: ``pytest --marl-suite``), so it is not repeated here.
"""

from __future__ import annotations

import inspect

import optuna
import pytest

from pytest_marl import get_scenario
from pytest_marl.api import Algorithm, Learner, TrainingRun
from pytest_marl.core.registry import default_registry
from pytest_marl.evaluation import evaluate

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
