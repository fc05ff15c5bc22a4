"""The example scenarios: PettingZoo environments nobody here wrote, registered with a ``parallel_env`` factory
only, conform, and every registered learner trains and acts on them through the batched face the suite builds
(``pytest_marl.vector_env``); random and a learner run on them as suite cases.

These environments step at a few hundred env steps/s (MPE, Butterfly: Python and pygame per step), so the learners
run here with a handful of environments each and a budget of a few batches; ``pytest --marl-suite --marl-scenarios
example-mpe-spread-v0`` runs them at any budget.
"""

from __future__ import annotations

import math
import re
import warnings

import pytest

from pytest_marl import get_scenario
from pytest_marl.api import TrainingRun
from pytest_marl.core.registry import default_registry
from pytest_marl.evaluation import evaluate
from pytest_marl.testing import check_scenario

pytest.importorskip("mpe2", reason="the example scenarios need pip install 'pytest-marl[examples]'")

EXAMPLES = {
    "example-mpe-spread-v0": {"max_cycles": 10},
    "example-mpe-spread-continuous-v0": {"max_cycles": 10},
    "example-mpe-tag-v0": {"max_cycles": 10},
    "example-kaz-v0": {"max_cycles": 20},
}
"""Each example, with shorter episodes than its registered ones (the faces and the learners are the same)."""
FEW_ENVS = {
    "a2c": {"num_envs": 4, "rollout_steps": 8},
    "a3c": {"workers": 2, "envs_per_worker": 2, "rollout_steps": 8},
    "appo": {"actors": 2, "envs_per_actor": 2, "rollout_steps": 8},
    "dqn": {"num_actors": 2, "envs_per_actor": 2, "learning_starts": 16, "batch_size": 16},
    "impala": {"actors": 2, "envs_per_actor": 2, "rollout_steps": 8},
    "pg": {"num_envs": 4, "rollout_steps": 10},
    "ppo": {"num_envs": 4, "rollout_steps": 8},
    "rainbow": {"num_envs": 4, "learning_starts": 16, "batch_size": 16},
    "sac": {"num_envs": 4, "learning_starts": 16, "batch_size": 16},
}
"""Hyperparameters that make each learner step a handful of environments (its defaults step up to 512)."""
LEARNERS = sorted(n for n, spec in default_registry().algorithms.items() if spec.learns and spec.variant_of is None)


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pygame and mpe2 announce themselves
        yield


@pytest.mark.parametrize("scenario_id", sorted(EXAMPLES))
def test_an_example_scenario_is_registered_opt_in_and_conforms(scenario_id: str) -> None:
    spec = default_registry().scenarios[scenario_id]
    assert spec.batched_env is None and "example" in spec.tags  # the suite builds its batched face
    ran = check_scenario(spec, params=EXAMPLES[scenario_id], max_examples=2)
    team_reward = ["check_team_reward"] if spec.team_reward else []  # the predators share theirs, the prey has its own
    assert ran == ["check_parallel_api", "check_same_seed_same_episode", "check_faces_agree", *team_reward]


ACTING = [  # each example with every learner that acts in its kind of action (the others get no case there)
    (name, scenario_id)
    for scenario_id in sorted(EXAMPLES)
    if scenario_id != "example-mpe-spread-continuous-v0"  # tests/algorithms/test_continuous.py trains those
    for name in LEARNERS
    if default_registry().algorithms[name].acts_in(default_registry().scenarios[scenario_id])
]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "scenario_id"), ACTING)
def test_every_learner_trains_and_acts_on_an_example(name: str, scenario_id: str) -> None:
    assert set(FEW_ENVS) == set(LEARNERS), "give a new learner its few-environment hyperparameters here"
    scenario = get_scenario(scenario_id, **EXAMPLES[scenario_id])
    algorithm = default_registry().algorithms[name].load()(scenario, FEW_ENVS[name], seed=0)
    run = TrainingRun(steps=400, seed=0)
    algorithm.train(run)
    assert run.steps_done >= 400 and run.episodes_done > 0
    summary = evaluate(algorithm.policy(), scenario, 3, seed=1).summary()
    assert summary["episodes"] == 3 and all(math.isfinite(v) for v in summary.values())


@pytest.mark.slow(seconds=35)
def test_random_and_a_learner_run_as_suite_cases_on_an_example(pytester: pytest.Pytester) -> None:
    pytester.makepyprojecttoml(
        """
[tool.pytest_marl.budgets.tiny]
trials = 1
steps_per_trial = 8192
trial_eval_episodes = 4
checkpoint_eval_episodes = 2
eval_episodes = 4
checkpoints = 1
"""
    )
    args = ["--marl-suite", "--marl-budget", "tiny", "--marl-scenarios", "example-mpe-spread-v0", "-p", "no:xdist"]
    result = pytester.runpytest_subprocess(*args, "--marl-algorithms", "random,ppo", "--marl-hpo", "random")
    result.assert_outcomes(passed=2)
    output = result.stdout.str()
    assert "example-mpe-spread-v0-random" in output and "example-mpe-spread-v0-ppo-random" in output
    # without --marl-scenarios the examples stay out: only sar-v0's cases are collected
    collected = pytester.runpytest_subprocess("--marl-suite", "--collect-only", "-q", "-p", "no:xdist")
    assert "example-mpe-spread-v0" not in collected.stdout.str() and "sar-v0-random" in collected.stdout.str()


def test_a_discrete_only_learner_gets_no_case_on_the_continuous_example_and_the_listing_says_why(
    pytester: pytest.Pytester,
) -> None:
    pytester.makeconftest(
        """
from pytest_marl import AlgorithmSpec


def pytest_marl_register_algorithms(config):
    return [AlgorithmSpec(name="steer", factory="conftest:Steer", action_spaces=("continuous",), learns=False)]
"""
    )
    args = ["--marl-suite", "--collect-only", "-q", "-p", "no:xdist", "--marl-hpo", "defaults"]
    collected = pytester.runpytest_subprocess(*args, "--marl-scenarios", "example-mpe-spread-continuous-v0,sar-v0")
    ids = set(re.findall(r"case\[([^\]]+)\]", collected.stdout.str()))
    on_it = {i.removeprefix("example-mpe-spread-continuous-v0-") for i in ids if "continuous" in i}
    assert on_it == {f"{n}-defaults" for n in ("a2c", "a3c", "appo", "impala", "pg", "ppo", "sac")} | {
        "random",
        "steer",
    }
    assert "sar-v0-dqn-defaults" in ids and "sar-v0-steer" not in ids  # and a continuous-only one not on sar-v0
    listing = pytester.runpytest_subprocess("--marl-list", "-p", "no:xdist")
    out = listing.stdout.str()
    assert (
        "continuous actions, so no cases of dqn, dqn_qmix, dqn_recurrent, dqn_vdn, rainbow, sweep "
        "(they act in discrete action spaces only)]" in out
    )
    assert re.search(r"\n  dqn .*discrete actions only", out) and re.search(r"\n  steer .*continuous actions only", out)
    assert "discrete actions, so no cases of steer (they act in continuous action spaces only)]" in out  # sar-v0
    # naming one where it can have no case at all is a usage error, not a silent empty run
    named = pytester.runpytest_subprocess(
        *args, "--marl-scenarios", "example-mpe-spread-continuous-v0", "--marl-algorithms", "ppo,dqn"
    )
    assert named.ret == pytest.ExitCode.USAGE_ERROR
    named.stderr.fnmatch_lines(
        [
            "ERROR: --marl-algorithms dqn: it acts in discrete actions only, and every chosen scenario "
            "(example-mpe-spread-continuous-v0) has continuous actions, so it has no case; choose a scenario with "
            "discrete actions, or leave it out"
        ]
    )


POLE = '''
import torch
from pytest_marl import AlgorithmSpec

QUALITY = "{quality}"


class Pole:
    """Scripted CartPole: pushes the cart under the falling pole ("balance"), or acts at random."""

    def __init__(self, scenario, hyperparameters, seed):
        self.generator = torch.Generator().manual_seed(seed)

    def train(self, run):
        pass

    def policy(self):
        return self

    def reset(self, num_envs):
        pass

    def act(self, observations):
        if QUALITY == "balance":  # the pole's angle and angular velocity
            return {{g: (o[..., 2] + 0.5 * o[..., 3] > 0).long() for g, o in observations.items()}}
        return {{g: torch.randint(2, o.shape[:2], generator=self.generator) for g, o in observations.items()}}


def pytest_marl_register_algorithms(config):
    return [AlgorithmSpec(name="pole", factory="conftest:Pole", learns=False, description="scripted cartpole")]
'''


@pytest.mark.slow(seconds=30)
def test_cartpole_is_gated_by_its_own_measures(pytester: pytest.Pytester) -> None:
    """example-cartpole-v1 declares that longer episodes are better and gates no success rate (its "success", an
    episode that terminated, is the pole falling): a policy that gets better passes against its baseline, one that
    gets worse fails, on reward and length. With sar-v0's measures the better one failed on two of three metrics."""
    args = ["--marl-suite", "--marl-scenarios", "example-cartpole-v1", "--marl-algorithms", "pole"]
    args += ["--marl-eval-episodes", "40", "-p", "no:cacheprovider"]

    def run(quality: str, *more: str) -> pytest.RunResult:
        pytester.makeconftest(POLE.format(quality=quality))
        return pytester.runpytest_subprocess(*args, *more)

    run("random", "--marl-save-baselines").assert_outcomes(passed=1)
    better = run("balance", "--marl-strict-baselines")
    better.assert_outcomes(passed=1)
    better.stdout.fnmatch_lines(["example-cartpole-v1-pole * improved *passed"])
    run("balance", "--marl-save-baselines").assert_outcomes(passed=1)
    worse = run("random", "--marl-strict-baselines")
    worse.assert_outcomes(failed=1)
    worse.stdout.fnmatch_lines(
        ["*mean_episode_reward regressed*", "*mean_episode_length regressed*"], consecutive=False
    )
    assert "success_rate regressed" not in worse.stdout.str() and "success_rate improved" not in better.stdout.str()
