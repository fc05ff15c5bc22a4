"""The batched face the suite builds over a scenario's PettingZoo env (``pytest_marl.vector_env``): the key layout
the learners read, seeding as ``check_faces_agree`` defines it, reuse of sub-envs without changing a result,
partial resets under a collector, one sentence for an env it cannot drive, and a Gymnasium env as one agent."""

from __future__ import annotations

import pytest
import torch

from pytest_marl.api import Scenario, TrainingRun
from pytest_marl.evaluation import evaluate
from pytest_marl.spec import ScenarioSpec
from pytest_marl.testing import check_conformance
from pytest_marl.vector_env import SUB_ENVS, VectorParallelEnv

SAR_PARALLEL_ONLY = ScenarioSpec(
    id="sar-parallel-only-v0",
    parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
    params={"grid_width": 6, "grid_height": 6, "episode_length": 12},
)
CARTPOLE = ScenarioSpec(
    id="example-cartpole-v1", parallel_env="pytest_marl.vector_env:gymnasium_env", params={"env_id": "CartPole-v1"}
)


def random_policy(scenario: Scenario):
    from pytest_marl_algorithms.random_policy import RandomAlgorithm

    return RandomAlgorithm(scenario, {}, 0).policy()


def test_a_parallel_env_only_scenario_gets_the_suites_key_layout_and_conforms() -> None:
    scenario = Scenario(SAR_PARALLEL_ONLY)
    env = scenario.make_batched_env(num_envs=5)
    assert isinstance(env, VectorParallelEnv) and env.group_map == {"lr": ["lr_0"], "hr": ["hr_0"]}
    td = env.reset()
    assert td.get(("lr", "observation")).shape == (5, 1, 6) and td.get("done").shape == (5, 1)
    assert env.full_action_spec["hr", "action"].shape == (5, 1) and env.full_action_spec["hr", "action"].space.n == 4
    assert check_conformance(scenario, seed=4) == [
        "check_parallel_api",
        "check_same_seed_same_episode",
        "check_faces_agree",
        "check_team_reward",
    ]


def test_set_seed_seeds_each_environment_with_seed_plus_its_index() -> None:
    scenario = Scenario(SAR_PARALLEL_ONLY)
    env = scenario.make_batched_env(num_envs=3)
    env.set_seed(10)
    batched = env.reset().get(("hr", "observation"))
    for i in range(3):
        observations, _ = scenario.make_parallel_env().reset(seed=10 + i)
        assert torch.equal(batched[i, 0], torch.as_tensor(observations["hr_0"]))


def test_evaluations_on_reused_sub_envs_replay_exactly() -> None:
    scenario = Scenario(SAR_PARALLEL_ONLY)
    policy = random_policy(scenario)
    SUB_ENVS.clear()
    first = evaluate(policy, scenario, 30, seed=2)
    assert sum(len(envs) for envs in SUB_ENVS.values()) == 30  # given back, waiting for the next evaluation
    second = evaluate(policy, scenario, 30, seed=2)
    assert sum(len(envs) for envs in SUB_ENVS.values()) == 30  # the same 30, none built anew
    assert first == second
    assert evaluate(policy, scenario, 30, seed=3) != first


def test_a_collector_trains_through_partial_resets() -> None:
    from pytest_marl_algorithms.ppo import PPO

    scenario = Scenario(SAR_PARALLEL_ONLY)
    algorithm = PPO(scenario, {"num_envs": 4, "rollout_steps": 16}, seed=0)
    run = TrainingRun(steps=640, seed=0)
    algorithm.train(run)
    assert run.steps_done == 640 and run.episodes_done >= 4 * 640 // (4 * 12) - 4  # episodes of 12 steps or fewer


def test_continuous_actions_are_refused_in_one_sentence() -> None:
    pytest.importorskip("mpe2")
    spec = ScenarioSpec(
        id="spread-continuous-v0",
        parallel_env="pytest_marl_scenarios.examples:make_spread",
        params={"continuous_actions": True},
    )
    with pytest.raises(ValueError) as info:
        Scenario(spec).make_batched_env(num_envs=2)
    message = str(info.value)
    assert "scenario 'spread-continuous-v0': agent 'agent_0' has action space Box" in message
    assert "continuous_actions=False" in message and "\n" not in message


def test_a_gymnasium_env_is_a_one_agent_scenario_that_ppo_learns() -> None:
    from pytest_marl_algorithms.ppo import PPO

    scenario = Scenario(CARTPOLE)
    assert check_conformance(scenario, seed=0) == [
        "check_parallel_api",
        "check_same_seed_same_episode",
        "check_faces_agree",
        "check_team_reward",
    ]
    before = evaluate(random_policy(scenario), scenario, 30, seed=1).summary()["mean_episode_reward"]
    algorithm = PPO(scenario, {"num_envs": 16, "observation_bins": 0, "time_feature": False}, seed=0)
    algorithm.train(TrainingRun(steps=30_000, seed=0))
    after = evaluate(algorithm.policy(), scenario, 30, seed=1).summary()["mean_episode_reward"]
    assert before < 40 and after > 3 * before, (before, after)  # measured: 22.6 -> 174 (CartPole: 500 at most)
