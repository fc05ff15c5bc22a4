"""The batched face the suite builds over a scenario's PettingZoo env (``pytest_marl.vector_env``): the key layout
the learners read, seeding as ``check_faces_agree`` defines it, reuse of sub-envs without changing a result,
partial resets under a collector, one sentence for an env it cannot drive, and a Gymnasium env as one agent."""

from __future__ import annotations

import gc

import numpy as np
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
    gc.collect()  # an earlier test's face, collected mid-evaluation, would give its sub-envs back into the count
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


SPREAD_CONTINUOUS = ScenarioSpec(
    id="spread-continuous-v0",
    parallel_env="pytest_marl_scenarios.examples:make_spread",
    params={"continuous_actions": True, "max_cycles": 5},
    team_reward=False,
    action_space="continuous",
)


def test_continuous_actions_get_a_bounded_spec_and_reach_the_env_as_float_arrays() -> None:
    pytest.importorskip("mpe2")
    env = Scenario(SPREAD_CONTINUOUS).make_batched_env(num_envs=2)
    spec = env.full_action_spec["agent", "action"]
    assert tuple(spec.shape) == (2, 3, 5) and spec.dtype == torch.float32
    assert spec.space.low.eq(0).all() and spec.space.high.eq(1).all()
    from pytest_marl.core.groups import groups_of

    (group,) = groups_of(env)
    assert group.continuous and group.n_agents == 3 and group.action_size == 5
    assert group.action_low == (0.0,) * 5 and group.action_high == (1.0,) * 5
    seen = []
    original = env.envs[0].step
    env.envs[0].step = lambda actions: seen.append(actions) or original(actions)
    td = env.reset()
    td.set(("agent", "action"), torch.full((2, 3, 5), 0.25))
    env.step(td)
    (step,) = seen
    assert all(a.dtype.name == "float32" and a.shape == (5,) and (a == 0.25).all() for a in step.values())


@pytest.mark.parametrize(
    ("value", "words"),
    [
        (1.5, "entry 2 (1.5) is outside its bounds [0, 1]"),
        (-0.1, "entry 2 (-0.1) is outside its bounds [0, 1]"),
        (float("nan"), "which is not finite"),
    ],
)
def test_an_action_outside_the_bounds_is_refused_naming_the_agent_and_the_bound(value: float, words: str) -> None:
    pytest.importorskip("mpe2")
    scenario = Scenario(SPREAD_CONTINUOUS)
    env, fresh = scenario.make_batched_env(num_envs=2), scenario.make_batched_env(num_envs=2)
    env.set_seed(3), fresh.set_seed(3)
    td, reference = env.reset(), fresh.reset()
    action = torch.full((2, 3, 5), 0.5)
    action[1, 2, 2] = value
    td.set(("agent", "action"), action)
    with pytest.raises(ValueError) as info:
        env.step(td)
    message = str(info.value)
    assert message.startswith("scenario 'spread-continuous-v0': agent 'agent_2' (environment 1) was given action")
    assert words in message and "its actions must lie within [0, 1]" in message and "\n" not in message
    # nothing stepped: environment 0 (whose actions were valid) is where a fresh face is after the same reset
    td.set(("agent", "action"), torch.full((2, 3, 5), 0.5))
    reference.set(("agent", "action"), torch.full((2, 3, 5), 0.5))
    after, expected = env.step(td), fresh.step(reference)
    assert torch.equal(after["next", "agent", "observation"], expected["next", "agent", "observation"])


def test_a_declared_kind_of_action_that_the_env_does_not_have_is_one_sentence() -> None:
    pytest.importorskip("mpe2")
    import dataclasses

    spec = dataclasses.replace(SPREAD_CONTINUOUS, action_space="discrete")
    with pytest.raises(ValueError) as info:
        Scenario(spec).make_batched_env(num_envs=2)
    message = str(info.value)
    assert message == (
        "scenario 'spread-continuous-v0' declares discrete actions (ScenarioSpec.action_space), but agent 'agent_0' "
        "has action space Box(0.0, 1.0, (5,), float32): declare action_space='continuous', or register the env with "
        "discrete actions"
    )
    with pytest.raises(ValueError, match="action_space of 'x-v0' must be one of discrete, continuous"):
        ScenarioSpec(id="x-v0", parallel_env="m:f", action_space="box")


def test_an_unbounded_box_of_actions_is_refused_in_one_sentence() -> None:
    from gymnasium import spaces

    from pytest_marl.vector_env import _action_kind

    with pytest.raises(ValueError) as info:
        _action_kind("agent_0", spaces.Box(-float("inf"), 1.0, (2,)), "scenario 'x-v0'")
    assert "Box spaces with finite bounds" in str(info.value) and "agent 'agent_0'" in str(info.value)


def test_the_random_policy_and_opponent_draw_within_the_bounds() -> None:
    pytest.importorskip("mpe2")
    from gymnasium import spaces

    from pytest_marl.vector_env import random_opponent

    scenario = Scenario(SPREAD_CONTINUOUS)
    policy = random_policy(scenario)
    draws = torch.cat([policy.act({"agent": torch.zeros(64, 3, 18)})["agent"] for _ in range(20)])
    assert draws.shape == (1280, 3, 5) and draws.min() >= 0 and draws.max() <= 1
    assert 0.45 < float(draws.mean()) < 0.55 and float(draws.std()) > 0.25  # uniform: mean 1/2, sd 0.289
    box = spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([-1.0, 10.0], np.float32))
    rng = np.random.default_rng(0)
    values = np.stack([random_opponent("a", None, box, rng) for _ in range(200)])
    assert values.dtype == np.float32 and (values >= box.low).all() and (values <= box.high).all()
    assert values[:, 1].max() > 9 and values[:, 0].min() < -1.9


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


def test_the_batched_face_takes_every_action_the_strategy_draws_and_refuses_every_invalid_one() -> None:
    pytest.importorskip("mpe2")
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from pytest_marl.strategies import actions, invalid_actions

    scenario = Scenario(SPREAD_CONTINUOUS)
    env = scenario.make_batched_env(num_envs=1)
    space = scenario.make_parallel_env().action_space("agent_0")
    td = env.reset()
    fast = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

    @fast
    @given(st.lists(actions(space), min_size=3, max_size=3))
    def valid(drawn) -> None:
        nonlocal td
        td.set(("agent", "action"), torch.as_tensor(np.stack(drawn)).reshape(1, 3, 5))
        td = env.step(td).get("next")
        if bool(td["done"].all()):
            td = env.reset()

    @fast
    @given(actions(space), invalid_actions(space), st.integers(0, 2))
    def invalid(good, bad, agent) -> None:
        drawn = [good] * 3
        drawn[agent] = bad
        td.set(("agent", "action"), torch.as_tensor(np.stack(drawn)).reshape(1, 3, 5))
        with pytest.raises(ValueError, match=f"agent 'agent_{agent}' \\(environment 0\\) was given action"):
            env.step(td)

    valid()
    invalid()
    with pytest.raises(ValueError, match="is not a Box"):
        invalid_actions(__import__("gymnasium").spaces.Discrete(3))
