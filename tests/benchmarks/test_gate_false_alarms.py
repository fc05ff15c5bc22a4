"""The sabotage benchmark's pieces (``benchmarks/gate_false_alarms.py ci``): each planted bug is the bug it says it
is, and the rates are computed as the suite decides a ``ci`` case. The figures it prints are only as good as these."""

from __future__ import annotations

import dataclasses
import importlib
import random
import sys
from pathlib import Path

import pytest
import torch

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


@pytest.fixture(scope="module")
def bench():
    sys.path.insert(0, str(BENCHMARKS))  # as when the script runs: actor processes resolve its env factory by name
    try:
        yield importlib.import_module("gate_false_alarms")
    finally:
        sys.path.remove(str(BENCHMARKS))


def ci_scenario():
    from pytest_marl.core.budgets import BUDGETS
    from pytest_marl.core.registry import default_registry
    from pytest_marl.run.training import Scenario

    return Scenario(BUDGETS["ci"].scenario(default_registry().scenarios["sar-v0"]))


def rollout_rewards(scenario, steps: int = 30) -> list[torch.Tensor]:
    from pytest_marl.learn import training_env

    env = training_env(scenario, 8, step_count=True)
    env.set_seed(0)
    torch.manual_seed(0)
    rollout = env.rollout(steps, break_when_any_done=False)
    return [rollout["next", *key] for key in env.reward_keys]


def test_the_reward_bug_negates_every_reward(bench) -> None:
    """Pinned because the first version used torchrl's ``RewardScaling(scale=-1)``, which clamps its scale at 1e-6:
    the rewards became ~0, not their negation."""
    scenario = ci_scenario()
    flipped = type(scenario)(
        dataclasses.replace(scenario.spec, batched_env="gate_false_alarms:flipped_batched_env"), scenario.params
    )
    clean, broken = rollout_rewards(scenario), rollout_rewards(flipped)
    assert sum(float(r.sum()) for r in clean) > 10  # the random rollout found targets, so there is a sign to flip
    for a, b in zip(clean, broken, strict=True):
        torch.testing.assert_close(b, -a)


def test_the_lr_bug_divides_the_learning_rate_and_the_detached_one_hands_out_an_untrained_copy(bench) -> None:
    from pytest_marl.core.registry import default_registry

    scenario = ci_scenario()
    ppo = default_registry().algorithms["ppo"].load()
    # two factories side by side: each run carries its own bug (nothing is set on a class, so neither leaks)
    slow, cut = bench.broken(ppo, "lr"), bench.broken(ppo, "detached")
    slowed = slow(scenario, {"learning_rate": 3e-3}, 0)
    detached = cut(scenario, {}, 0)
    clean = bench.broken(ppo, None)(scenario, {"learning_rate": 3e-3}, 0)
    assert slowed.inner.config.learning_rate == pytest.approx(3e-5)
    assert clean.inner.config.learning_rate == pytest.approx(3e-3) and clean.untrained is None
    assert detached.untrained is not None and detached.untrained is not detached.inner
    detached.train(None)  # never touches the run: the untrained copy's actions are the same either way
    assert slow.suggest is not None and slow.learner is ppo


def test_a_small_grid_factory_is_what_run_case_loads_and_plants_its_bug_on_its_own_run(bench) -> None:
    from pytest_marl.core.registry import default_registry

    spec = default_registry().algorithms["ppo"]
    planted = bench.small_grid(spec.load(), "ppo", "lr")
    configured = bench.PlantedSpec(**bench.dataclass_fields(spec), planted=planted)
    assert configured.load() is planted and configured.name == "ppo"
    run = configured.load()(ci_scenario(), {"learning_rate": 1e-3}, 0)
    assert run.inner.config.learning_rate == pytest.approx(1e-3 * bench.LR_FACTOR)
    assert run.inner.config.num_envs == bench.SMALL_GRID_HYPERPARAMETERS["ppo"]["num_envs"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["sabotage", "2", "--kinds", "lr,typo"], "--kinds: 'lr,typo'; give lr, actions or both"),
        (["ci", "2", "--learners", "ppo,nope"], "--learners: unknown nope; known: a2c"),
        (["learners", "2", "--cases", "ppo-grid"], "--cases: unknown ppo-grid; known: a2c-random"),
        (["frobnicate"], "invalid choice: 'frobnicate'"),
    ],
)
def test_each_experiment_is_a_subcommand_and_bad_input_is_one_sentence(bench, argv, capsys, message) -> None:
    with pytest.raises(SystemExit) as exit_:
        bench.main(argv)
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def synthetic(rng: random.Random, mean: float, sd: float, n: int) -> list[dict]:
    def run(length: float) -> dict:
        reference = rng.gauss(12.5, 0.3)
        return {
            "lengths": length,
            "rewards": 15 - length,
            "successes": 0.9,
            "reference": {"lengths": reference, "rewards": 15 - reference, "successes": 0.6},
            "seconds": 1.0,
        }

    return [run(rng.gauss(mean, sd)) for _ in range(n)]


def test_the_rates_are_the_suites_verdicts_on_drawn_cases(bench) -> None:
    """A clean learner well under random, and three bugs: one as bad as random (caught), one as good as clean (not
    caught, and not a false alarm either), one between. The rates follow, and so does the suggested threshold."""
    rng = random.Random(1)
    clean = synthetic(rng, 9.0, 0.5, 12)
    runs = {
        "ppo": {
            "clean": clean,
            "lr": synthetic(rng, 12.6, 0.3, 6),
            "detached": synthetic(rng, 9.0, 0.5, 6),
            "reward": synthetic(rng, 10.6, 0.4, 6),
        }
    }
    (row,) = bench.ci_rates(runs, draws=300)
    assert row["false_alarms"] <= 0.05
    assert row["lr"]["caught"] == 1.0
    assert row["detached"]["caught"] <= 0.05
    assert 0.3 < row["reward"]["caught"] <= 1.0
    assert row["learns"] > 0.9 and row["p_all"] < 1e-6
    value, _ = row["suggested"]
    assert 9.0 < value < 12.5


def test_ci_runs_are_written_as_each_ends_and_a_rerun_resumes_after_the_last(bench, tmp_path, monkeypatch):
    """A crash in the third run keeps the two before it; the same call then trains only the third."""
    import types

    import pytest_marl.run.training

    trained: list[int] = []

    def fake_train_once(factory, name, scenario, hyperparameters, seed, **limits):
        if len(trained) == 2 and not getattr(fake_train_once, "healed", False):
            raise RuntimeError("planted crash in the third run")
        trained.append(seed)
        return types.SimpleNamespace(policy=None)

    def fake_evaluate(policy, scenario, episodes, seed):
        summary = {"mean_episode_reward": 1.0, "mean_episode_length": 10.0, "success_rate": 0.5}
        return types.SimpleNamespace(summary=lambda: summary)

    monkeypatch.setattr(pytest_marl.run.training, "train_once", fake_train_once)
    monkeypatch.setattr(bench, "evaluate", fake_evaluate)
    path = tmp_path / "runs.json"
    with pytest.raises(RuntimeError, match="planted crash"):
        bench.ci_runs(["ppo"], clean=3, sabotaged=0, json_path=str(path))
    import json

    assert len(json.loads(path.read_text())["runs"]["ppo"]["clean"]) == 2
    fake_train_once.healed = True
    out = bench.ci_runs(["ppo"], clean=3, sabotaged=0, json_path=str(path))
    assert len(out["ppo"]["clean"]) == 3
    assert len(trained) == 3 and len(set(trained)) == 3  # the third seed once, the first two not again


def test_the_power_table_decides_as_ci_runs_each_learner(bench, tmp_path, monkeypatch) -> None:
    """Synthetic runs with a known breakage: clean lengths 10 +- 0.1 beside random's 12 (a lead of 2 steps), and the
    40% breakage 0.8 steps longer (40% of the lead). As ``ci`` runs ``sac`` and ``a3c`` (its workers in turns; both
    repeat under a seed: 30 baseline seeds, 5 re-trained and 10 more when undecided, the floor a fifth of the lead,
    0.4) the breakage is caught nearly always, and a clean run stops at its first 5 seeds nearly always; with
    ``a3c``'s workers in processes of their own (a budget without its ``worker_schedule``: 5 against 5, the 1-step
    floor) never, since 0.8 steps is under the floor and under its threshold (11.8). Clean against clean stays under
    1% false alarms."""
    import dataclasses

    monkeypatch.chdir(tmp_path)  # no stored baselines join the synthetic runs
    rng = random.Random(1)

    def run(length: float) -> dict:
        reference = {"rewards": 8.0, "lengths": 12.0, "successes": 0.3}
        return {"rewards": 20.0 - length, "lengths": length, "successes": 0.5, "reference": reference, "seconds": 1.0}

    def clean() -> dict:
        length = 10.0 + rng.gauss(0.0, 0.1)
        shifts = dict(zip(bench.NOISE_RATES, (0.4, 0.8, 1.6), strict=True))
        return {**run(length), "noisy": {f"{rate:g}": run(length + shift) for rate, shift in shifts.items()}}

    runs = {name: {"clean": [clean() for _ in range(45)]} for name in ("sac", "a3c")}
    rows = {row["learner"]: row for row in bench.ci_power(runs, draws=100)}
    sac, a3c = rows["sac"]["designs"][bench.CI_NOW], rows["a3c"]["designs"][bench.CI_NOW]
    assert (sac["baseline_seeds"], sac["ci_seeds"]) == (30, "5+10")
    assert (a3c["baseline_seeds"], a3c["ci_seeds"]) == (30, "5+10")
    assert sac["mean_ci_seeds"] <= 7.5 and a3c["mean_ci_seeds"] <= 7.5  # a quarter of clean runs look twice
    assert rows["sac"]["breakages"]["40% of actions random"]["lead_lost"] == pytest.approx(0.4, abs=0.05)
    assert sac["40% of actions random"] >= 0.95 and a3c["40% of actions random"] >= 0.9
    assert sac["false_alarms"] <= 0.03 and a3c["false_alarms"] <= 0.03

    ci = bench.BUDGETS["ci"]
    in_processes = {k: v for k, v in ci.hyperparameters["a3c"].items() if k != "worker_schedule"}
    monkeypatch.setitem(
        bench.BUDGETS,
        "ci",
        dataclasses.replace(
            ci,
            hyperparameters={**ci.hyperparameters, "a3c": in_processes},
            baseline_seeds={k: v for k, v in ci.baseline_seeds.items() if k != "a3c"},
            more_seeds_for={k: v for k, v in ci.more_seeds_for.items() if k != "a3c"},
        ),
    )
    hogwild = bench.ci_power({"a3c": runs["a3c"]}, draws=100)[0]["designs"][bench.CI_NOW]
    assert (hogwild["baseline_seeds"], hogwild["ci_seeds"]) == (5, "5")
    assert hogwild["40% of actions random"] == 0.0
    assert hogwild["false_alarms"] <= 0.03
