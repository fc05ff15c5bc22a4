"""pytest_marl.testing: every conformance check catches the defect it is about, with one sentence that names it.

- each check fails on a scenario broken for it (``broken_scenarios.py``): rewards doubled on the parallel face (the
  faces disagree), a reset that ignores its seed, no truncation at L_e, a negative reward, unequal rewards under a
  team reward, a termination reported one step late, float64 observations in float32 spaces; the AssertionError is
  one sentence naming the check, the scenario id, its params, the seed and the step, the agent and the values;
- ``check_scenario`` on a broken scenario fails with one AssertionError and Hypothesis's failing example (params,
  seed); a strategy that sometimes draws invalid parameters is filtered (rejected), never a crash;
- a user's own minimal ParallelEnv with no batched face and no strategies passes ``check_scenario`` in one call, and
  ``check_conformance`` reports which checks ran (the faces check and the invariants are skipped);
- a scenario is given as a ``Scenario``, a ``ScenarioSpec`` or a registered id.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest
from hypothesis import strategies as st
from pytest_marl_scenarios.sar.strategies import params as sar_params

from pytest_marl.api import Scenario
from pytest_marl.spec import ScenarioSpec
from pytest_marl.strategies import strategies_of
from pytest_marl.testing import (
    CHECKS,
    check_conformance,
    check_episode_limit,
    check_faces_agree,
    check_parallel_api,
    check_reward_bounds,
    check_same_seed_same_episode,
    check_scenario,
    check_team_reward,
    check_termination_rule,
)

SAR_STRATEGIES = "pytest_marl_scenarios.sar.strategies:STRATEGIES"
SAR_BATCHED = "pytest_marl_scenarios.sar.torchrl_env:make_batched_env"
# A small grid where random walks verify targets within a few steps, and the UAV_LR sees the whole grid (it is paid
# 0.25 at every step until the target is verified).
SMALL = {"grid_width": 4, "grid_height": 4, "episode_length": 20, "lr_footprint": [4, 4], "hr_footprint": [2, 2]}
# The paper's 20x20 grid, where a random walk rarely finds the target: episodes run to L_e.
LONG = {"episode_length": 15}


@pytest.fixture(autouse=True)
def broken_scenarios_importable(monkeypatch):
    """``tests`` is not a package: the specs name the helper module by its own name, from this folder."""
    monkeypatch.syspath_prepend(str(Path(__file__).parent))


def broken(name: str, factory: str, *, batched: bool = True, **fields) -> ScenarioSpec:
    return ScenarioSpec(
        id=f"broken-{name}-v0",
        parallel_env=f"broken_scenarios:{factory}",
        batched_env=SAR_BATCHED if batched else None,
        strategies=SAR_STRATEGIES,
        **fields,
    )


def failure(check, spec, params, seed=0, **kwargs) -> str:
    with pytest.raises(AssertionError) as info:
        check(Scenario(spec, params), seed=seed, **kwargs)
    message = str(info.value)
    assert "\n" not in message
    shown = repr(params) if params else "{} (its defaults)"
    assert message.startswith(f"{check.__name__} failed for scenario {spec.id!r} with params {shown} and seed {seed}: ")
    return message


# ------------------------------------------------------------------------------------------- each check can fail


def test_faces_check_fails_when_the_parallel_face_doubles_rewards():
    message = failure(check_faces_agree, broken("faces", "make_doubled_rewards"), SMALL, seed=3)
    assert (
        "at step 1 of episode 0, agent 'lr_0' gets reward 0.5 on the parallel face but 0.25 on the batched" in message
    )


def test_faces_check_fails_when_the_batched_face_bounds_continuous_actions_otherwise(monkeypatch):
    pytest.importorskip("mpe2")
    from pytest_marl.vector_env import VectorParallelEnv

    spec = ScenarioSpec(
        id="spread-continuous-v0",
        parallel_env="pytest_marl_scenarios.examples:make_spread",
        params={"max_cycles": 5, "continuous_actions": True},
        team_reward=False,
        action_space="continuous",
    )
    assert check_faces_agree(Scenario(spec), seed=0) is None
    declared = VectorParallelEnv._action_entry

    def wider(self, agent, shape):
        entry = declared(self, agent, shape)
        entry.space.high = entry.space.high * 2  # [0, 2] where the env takes [0, 1]
        return entry

    monkeypatch.setattr(VectorParallelEnv, "_action_entry", wider)
    message = failure(check_faces_agree, spec, {"max_cycles": 5, "continuous_actions": True})
    assert (
        "agent 'agent_0' acts within low [0.0, 0.0, 0.0, 0.0, 0.0] and high [1.0, 1.0, 1.0, 1.0, 1.0] on the parallel "
        "face, but the batched face's action spec bounds it by low [0.0, 0.0, 0.0, 0.0, 0.0] and high [2.0, 2.0, 2.0, "
        "2.0, 2.0]" in message
    )


def test_same_seed_check_fails_when_reset_ignores_the_seed():
    # three targets on the 20x20 grid: two unseeded resets place them alike with a negligible chance
    message = failure(
        check_same_seed_same_episode, broken("seed", "make_ignores_seed", batched=False), {"n_targets": 3}
    )
    # the targets show in state() (or, when one is in a UAV's view, already in that UAV's observation flag)
    assert re.search(r"after the reset, (state\(\)|the observation of agent '\w+') differs on a fresh env", message)


def test_episode_limit_check_fails_when_the_episode_is_never_truncated():
    message = failure(check_episode_limit, broken("limit", "make_never_truncates"), LONG)
    assert "at step 15 of episode 0, the episode limit, agent 'lr_0' is neither terminated nor truncated" in message


def test_reward_bounds_check_fails_on_a_negative_reward():
    message = failure(check_reward_bounds, broken("negative", "make_negative_reward"), LONG)
    assert "episode 0's team reward -15.0 after 15 steps is outside the declared episode_reward_bounds [0.0," in message


def test_team_reward_check_fails_when_a_team_reward_differs_between_agents():
    message = failure(check_team_reward, broken("unequal", "make_unequal_rewards"), SMALL)
    assert "at step 1 of episode 0, agent 'hr_0' gets reward 0.0 but 'lr_0' gets 1." in message
    assert "team reward (team_reward=True; declare teams, or team_reward=False" in message


def test_team_reward_check_runs_without_reward_bounds_and_checks_each_declared_team():
    """The issue's competitive env: opposite rewards under the default team_reward=True failed no check, because
    the equality of a team reward was checked only beside declared reward bounds."""
    spec = ScenarioSpec(id="two-teams-v0", parallel_env="broken_scenarios:make_two_teams")
    assert strategies_of(spec) is None  # no bounds, no strategies: the check still runs
    message = failure(check_team_reward, spec, {})
    assert re.search(r"agent 'evader_0' gets reward (-?1\.0) but 'pursuer_0' gets (-?1\.0)", message), message
    teams = dataclasses.replace(spec, teams={"pursuers": ("pursuer",), "evaders": ("evader",)})
    assert check_team_reward(teams) is None  # within each team the agents agree
    assert "declares individual rewards" in check_team_reward(dataclasses.replace(spec, team_reward=False))


def test_termination_check_fails_when_termination_is_reported_one_step_late():
    message = failure(check_termination_rule, broken("late", "make_late_termination"), SMALL)
    assert "agent 'lr_0' is terminated=False but the termination rule says terminated=True" in message
    assert "at step " in message


def test_parallel_api_check_fails_on_observations_of_the_wrong_dtype():
    message = failure(check_parallel_api, broken("dtype", "make_float64_observations"), SMALL)
    assert "after the reset, the observation of agent 'lr_0' (dtype float64, shape (6,)" in message
    assert "is not in its observation space Box(0.0, 1.0, (6,), float32)" in message


def test_a_scenario_that_raises_fails_with_the_step():
    spec = ScenarioSpec(id="broken-crash-v0", parallel_env="broken_scenarios:make_crashes_at_step_3")
    message = failure(check_same_seed_same_episode, spec, {})
    assert "step 3 of episode 0 raised RuntimeError: boom" in message


def test_each_broken_scenario_passes_the_checks_it_is_not_about():
    """Each defect is caught by its own check; the checks it is not about still pass (no check fails for all)."""
    # with no batched face of its own, the one the suite builds over the same env agrees with it
    assert check_faces_agree(Scenario(broken("neg", "make_negative_reward", batched=False), SMALL)) is None
    for check in (check_parallel_api, check_same_seed_same_episode, check_termination_rule, check_episode_limit):
        assert check(Scenario(broken("doubled", "make_doubled_rewards"), SMALL)) is None
    for check in (check_parallel_api, check_same_seed_same_episode, check_reward_bounds, check_termination_rule):
        assert check(Scenario(broken("limit", "make_never_truncates"), SMALL)) is None


# -------------------------------------------------------------------------------------------- check_scenario


def test_check_scenario_fails_with_one_assertion_and_the_failing_example():
    spec = broken("late", "make_late_termination", batched=False)
    with pytest.raises(AssertionError) as info:
        check_scenario(spec, params=sar_params(max_side=5, max_length=12), max_examples=25)
    message = str(info.value)
    assert message.startswith("check_") and "for scenario 'broken-late-v0' with params {" in message
    notes = "\n".join(getattr(info.value, "__notes__", []))
    assert "conformance_example(" in notes and "params=" in notes and "seed=" in notes


class Recorder:
    def __init__(self):
        self.drawn: list = []

    def __call__(self, params):
        self.drawn.append(params)
        return params


def test_check_scenario_rejects_invalid_generated_params():
    recorder = Recorder()
    spec = ScenarioSpec(id="countdown-v0", parallel_env="broken_scenarios:make_countdown", team_reward=False)
    lengths = st.fixed_dictionaries({"length": st.integers(-3, 6)}).map(recorder)
    assert check_scenario(spec, params=lengths, max_examples=15) == [
        "check_parallel_api",
        "check_same_seed_same_episode",
        "check_faces_agree",
    ]
    assert any(p["length"] < 1 for p in recorder.drawn)  # invalid ones were drawn, and rejected
    assert any(p["length"] >= 1 for p in recorder.drawn)


def countdown_params(length: int) -> dict:
    if length < 0:
        raise ValueError(f"length must be >= 1 (got {length})")  # a strategy validating what it draws
    return {"length": length}


def test_check_scenario_rejects_a_draw_whose_generation_raises_valueerror():
    recorder = Recorder()
    spec = ScenarioSpec(id="countdown-v0", parallel_env="broken_scenarios:make_countdown", team_reward=False)
    params = st.sampled_from([-2, 0, 2]).map(recorder).map(countdown_params)  # a small space: all of it is drawn
    assert check_scenario(spec, params=params, max_examples=20) == [
        "check_parallel_api",
        "check_same_seed_same_episode",
        "check_faces_agree",
    ]
    assert any(n < 0 for n in recorder.drawn) and any(n == 0 for n in recorder.drawn)


def test_check_scenario_rejects_invalid_sar_params():
    """Grids, lengths and footprints drawn independently: an empty grid, a footprint larger than the grid, a UAV_HR
    start view covering the whole grid are refused by SARParams with a ValueError, and rejected."""
    recorder = Recorder()
    spec = ScenarioSpec(  # sar-v0 without its batched face, to keep this quick
        id="sar-parallel-v0",
        parallel_env="pytest_marl_scenarios.sar.parallel_env:make_parallel_env",
        strategies=SAR_STRATEGIES,
    )
    side, footprint = st.integers(0, 8), st.integers(1, 3)  # about one draw in three is invalid
    params = st.fixed_dictionaries(
        {
            "grid_width": side,
            "grid_height": side,
            "episode_length": st.integers(1, 15),
            "hr_footprint": st.tuples(footprint, footprint).map(list),
        }
    ).map(recorder)
    assert check_scenario(spec, params=params, max_examples=10) == list(CHECKS)
    assert any(p["grid_width"] == 0 for p in recorder.drawn)
    assert any(p["hr_footprint"][0] > p["grid_width"] for p in recorder.drawn)


def test_a_users_minimal_scenario_passes_in_one_call():
    spec = ScenarioSpec(id="countdown-v0", parallel_env="broken_scenarios:make_countdown", team_reward=False)
    ran = ["check_parallel_api", "check_same_seed_same_episode", "check_faces_agree"]  # the suite's own face
    assert check_scenario(spec, max_examples=5) == ran
    assert check_conformance(spec) == ran
    assert check_faces_agree(spec) is None
    for check in (check_episode_limit, check_reward_bounds, check_termination_rule):
        assert "declares no" in check(spec)


def test_a_users_scenario_with_a_nondeterministic_reset_fails_check_scenario():
    spec = ScenarioSpec(id="countdown-unseeded-v0", parallel_env="broken_scenarios:make_unseeded_countdown")
    with pytest.raises(AssertionError, match=r"check_same_seed_same_episode failed .* differs on a fresh env"):
        check_scenario(spec, max_examples=5)


def test_scenarios_by_id_spec_or_scenario():
    from pytest_marl_scenarios.sar import SAR_V0

    assert check_conformance("sar-v0") == list(CHECKS)
    assert check_parallel_api(SAR_V0) is None
    assert check_episode_limit(Scenario(SAR_V0, {"episode_length": 5}), seed=2) is None
    with pytest.raises(ValueError, match=r"unknown scenario id 'nope-v0'.*sar-v0"):
        check_scenario("nope-v0")
