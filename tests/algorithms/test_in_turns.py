"""The asynchronous learners' repeatable schedule: actors (a3c's workers) that take turns with the learner in one
process (``pytest_marl.learn.collect_in_turns``; ``actor_schedule`` / ``worker_schedule = "in_turns"``) collect each
batch with weights exactly ``actors - 1`` updates old, so a run repeats under a seed; the gate then judges such a case
as a repeatable learner's (``AlgorithmSpec.repeatable_with``, ``Case.repeatable``).
"""

from __future__ import annotations

import dataclasses

import pytest
import torch
from pytest_marl_algorithms.a3c import A3C
from pytest_marl_algorithms.appo import APPO
from pytest_marl_algorithms.impala import IMPALA
from tensordict.nn import TensorDictModule, TensorDictSequential

from pytest_marl import get_scenario
from pytest_marl.api import TrainingRun
from pytest_marl.core.budgets import BUDGETS
from pytest_marl.core.case import Case
from pytest_marl.core.registry import default_registry
from pytest_marl.evaluation import evaluate
from pytest_marl.evidence import gate
from pytest_marl.learn import actor_batches, collect_in_turns, groups_of, training_env
from pytest_marl.spec import AlgorithmSpec

SMALL = {"grid_width": 6, "grid_height": 6, "episode_length": 20}


def small():
    return get_scenario("sar-v0", **SMALL)


class Version(torch.nn.Module):
    """Writes the value of its one parameter (the learner's update count) into every step it acts on."""

    def __init__(self) -> None:
        super().__init__()
        self.version = torch.nn.Parameter(torch.zeros(()), requires_grad=False)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.version.expand(observation.shape[0], 1).clone()


@pytest.mark.parametrize("actors", [1, 2, 3])
def test_each_batch_is_collected_by_weights_actors_minus_one_updates_old(actors: int) -> None:
    scenario = small()
    learner = IMPALA(scenario, {"envs_per_actor": 4, "rollout_steps": 5}, seed=0)
    group = groups_of(learner.env)[0].name
    stamp = TensorDictModule(Version(), in_keys=[(group, "observation")], out_keys=["version"])
    module = TensorDictSequential(learner.policy_module, stamp)

    def make_env():
        return training_env(scenario, 4, step_count=True)

    run = TrainingRun(steps=4 * 5 * 8, seed=0)
    seen, actors_seen = [], []
    for update, batch in enumerate(
        collect_in_turns(make_env, module, run, actors=actors, frames_per_batch=20, groups=[], policy=lambda: None)
    ):
        seen.append(int(batch.get("version").unique().item()))
        actors_seen.append(int(batch.get("actor").reshape(-1)[0]))
        with torch.no_grad():
            stamp.module.version.fill_(update + 1)  # the learner's update
    assert len(seen) == 8
    assert actors_seen == [t % actors for t in range(8)]
    assert seen == [max(0, t - actors + 1) for t in range(8)]  # the learner is at version t when batch t arrives


@pytest.mark.parametrize(
    ("factory", "hyperparameters"),
    [
        (IMPALA, {"actor_schedule": "in_turns", "envs_per_actor": 16, "rollout_steps": 8}),
        (APPO, {"actor_schedule": "in_turns", "envs_per_actor": 16, "rollout_steps": 8}),
        (A3C, {"worker_schedule": "in_turns", "envs_per_worker": 16}),
    ],
    ids=["impala", "appo", "a3c"],
)
def test_in_turns_the_same_seed_gives_the_same_training(factory, hyperparameters) -> None:
    results, weights = [], []
    for seed in (3, 3, 4):
        algorithm = factory(small(), hyperparameters, seed=seed)
        run = TrainingRun(steps=3000, seed=seed)
        algorithm.train(run)
        assert run.steps_done >= 3000 and run.episodes_done > 0
        weights.append(torch.cat([p.detach().reshape(-1) for p in algorithm.policy().state_dict().values()]))
        results.append(evaluate(algorithm.policy(), small(), 50, seed=1))
    assert torch.equal(weights[0], weights[1]) and results[0] == results[1]
    assert not torch.equal(weights[0], weights[2])  # the seed matters


def test_a3c_in_turns_alternates_its_workers() -> None:
    algorithm = A3C(small(), {"worker_schedule": "in_turns", "envs_per_worker": 16}, seed=0)
    algorithm.train(TrainingRun(steps=3000, seed=0))
    first, second = algorithm.timeline
    assert len(first) - len(second) in (0, 1) and second
    assert all(a[1] <= b[0] for a, b in zip(first, second))  # worker 1's update after worker 0's, never beside it


@pytest.mark.parametrize(
    ("factory", "option"), [(IMPALA, "actor_schedule"), (APPO, "actor_schedule"), (A3C, "worker_schedule")]
)
def test_an_unknown_schedule_is_one_sentence_naming_the_valid_ones(factory, option) -> None:
    with pytest.raises(ValueError, match=rf"{option} = 'sometimes' is not one of '\w+', 'in_turns'"):
        factory(small(), {option: "sometimes"}, seed=0)
    with pytest.raises(ValueError, match="actor_schedule = 'later' is not one of 'async', 'in_turns'"):
        actor_batches("later", lambda: None, None, None)


def test_a_learner_repeats_with_its_declared_settings_alone() -> None:
    spec = AlgorithmSpec("mine", "m:f", deterministic=False, repeatable_with={"actor_schedule": "in_turns"})
    assert spec.repeats_with({"actor_schedule": "in_turns", "learning_rate": 1e-3})
    assert not spec.repeats_with({"actor_schedule": "async"})
    assert not spec.repeats_with({})
    assert not AlgorithmSpec("theirs", "m:f", deterministic=False).repeats_with({"actor_schedule": "in_turns"})
    assert AlgorithmSpec("plain", "m:f").repeats_with({})
    with pytest.raises(ValueError, match="repeatable_with must map hyperparameter names to the values"):
        AlgorithmSpec("bad", "m:f", deterministic=False, repeatable_with=["actor_schedule"])


@pytest.mark.parametrize("name", ["a3c", "appo", "dqn", "impala"])
def test_ci_runs_the_asynchronous_learners_repeatably_and_the_gate_floors_them_by_their_lead(
    name: str, monkeypatch, tmp_path
) -> None:
    registry = default_registry()
    algorithm = registry.algorithms[name]
    assert not algorithm.deterministic  # in processes of their own they do not repeat
    ci = BUDGETS["ci"]
    case = Case(
        scenario=ci.scenario(registry.scenarios["sar-v0"]),
        algorithm=algorithm,
        hpo_method=registry.hpo_methods["defaults"],
        budget=ci,
        eval_episodes=ci.eval_episodes,
        seed=0,
        thresholds=(),
    )
    assert case.repeatable
    at_long = dataclasses.replace(case, budget=BUDGETS["long"])
    assert not at_long.repeatable
    handed = {}

    def check_case(**arguments):
        handed.update(arguments)
        return gate.BaselineCheck(status="unchanged", path=tmp_path)

    monkeypatch.setattr(gate, "check_case", check_case)
    monkeypatch.setattr(gate.baselines, "case_samples", lambda case, outcome: ("trial", {}))
    outcome = type("Outcome", (), {"robustness": None, "final": {}})()
    settings = gate.gate_settings({})
    gate.judge_baseline(case, outcome, root=tmp_path, settings=settings, strict=False)
    assert handed["lead_fraction"] == settings.min_effect_lead
    gate.judge_baseline(at_long, outcome, root=tmp_path, settings=settings, strict=False)
    assert handed["lead_fraction"] is None
