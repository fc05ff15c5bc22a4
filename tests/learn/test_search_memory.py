"""The team's search memory (``pytest_marl.learn.search``): the belief map pinned on a hand-computed case, the same
map as the scripted sweep keeps, kept alike by the training env and by ``ModulePolicy``, and refused by name where
a scenario has no search geometry."""

from __future__ import annotations

import pytest
import torch
from pytest_marl_algorithms.sweep import SweepPolicy
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import step_mdp

from pytest_marl import get_scenario
from pytest_marl.learn import SEARCH, SEARCH_MAP, ModulePolicy, SearchMap, agent_names, groups_of, training_env

SMALL = {"grid_width": 5, "grid_height": 5, "episode_length": 12}


def cells(*xy: tuple[int, int], width: int = 5) -> set[int]:
    return {y * width + x for x, y in xy}


def triple(x: int, y: int, flag: int, side: int = 5) -> list[float]:
    return [x / (side - 1), y / (side - 1), float(flag)]


def test_the_belief_map_and_features_of_a_hand_computed_step() -> None:
    """On a 5x5 grid the screener (4x2 view: x - 2 .. x + 1, y - 1 .. y) at (2, 2) raises its flag while the verifier
    (1x1) at (0, 4) sees nothing: the screener's 8 cells are cued, the verifier's cell is cleared. The verifier's
    nearest open cue is (0, 2), two cells up: offset (0, -2) / 4, signs (0, -1), and it exists."""
    scenario = get_scenario("sar-v0", **SMALL)
    search = SearchMap(scenario.geometry(), {"lr": ["lr_0"], "hr": ["hr_0"]}, window=2, blocks=1)
    lr_obs = torch.tensor([[[*triple(2, 2, 1), *triple(0, 4, 0)]]])  # lr's own triple first, then hr's
    hr_obs = torch.tensor([[[*triple(0, 4, 0), *triple(2, 2, 1)]]])
    view = cells(*[(x, y) for x in range(0, 4) for y in range(1, 3)])
    for group, obs in (("lr", lr_obs), ("hr", hr_obs)):
        belief = search.update(search.empty((1,), group), obs, group)
        cleared, cued = belief[0, 0, 0], belief[0, 0, 1]
        assert set(cleared.nonzero().flatten().tolist()) == cells((0, 4)), group
        assert set(cued.nonzero().flatten().tolist()) == view, group
    features = search.features(belief, hr_obs)[0, 0]
    w = search.window_cells  # 25: the 5x5 square around (0, 4)
    near_open, near_cues = features[:w].view(5, 5), features[w : 2 * w].view(5, 5)  # rows dy = -2..2, columns dx
    assert near_open[2, 2] == 0, "the verifier's own cell is cleared"
    assert near_open[2, 1] == 0 and near_open[3, 2] == 0, "cells off the grid read as cleared"
    assert near_open[0, 2] == 1 and near_cues[0, 2] == 1, "(0, 2) is open and cued"
    assert near_cues[1, 2] == 0, "(0, 3) is outside the screener's view"
    regions = features[2 * w]
    assert regions == pytest.approx(24 / 25), "one region: 24 of its 25 cells are uncleared"
    cue = features[2 * w + 1 : 2 * w + 6]
    assert cue.tolist() == pytest.approx([0.0, -0.5, 0.0, -1.0, 1.0])
    nearest_open = features[2 * w + 6 :]
    assert nearest_open.abs().sum() == 1.0 / 4 + 1, "an uncleared cell one step away: (1, 4) or (0, 3)"
    assert search.size == features.numel()


def test_the_belief_map_is_the_one_the_scripted_sweep_keeps() -> None:
    """Played by the sweep on the paper's grid, every agent's map equals the sweep's own cleared and cued cells at
    every step (both decode the same observations with the same geometry)."""
    scenario = get_scenario("sar-v0")
    env = scenario.make_batched_env(num_envs=16)
    env.set_seed(3)
    search = SearchMap(scenario.geometry(), agent_names(env))
    sweep = SweepPolicy(scenario.geometry())
    sweep.reset(16)
    beliefs = {g: search.empty((16,), g) for g in ("lr", "hr")}
    td = env.reset()
    cued_steps = 0
    for _ in range(40):
        observations = {g: td[g, "observation"] for g in ("lr", "hr")}
        actions = sweep.act(observations)
        for g in beliefs:
            beliefs[g] = search.update(beliefs[g], observations[g], g)
            assert torch.equal(beliefs[g][:, 0, 0], sweep.cleared)
            assert torch.equal(beliefs[g][:, 0, 1], sweep.cued)
        cued_steps += int(sweep.cued.any(-1).sum())
        for g in actions:
            td.set((g, "action"), actions[g])
        td = env.step(td)
        if td["next", "done"].any():
            break
        td = step_mdp(td)
    assert cued_steps > 0, "the rollout must see a cue"


def test_the_search_memory_is_kept_alike_in_training_and_in_evaluation() -> None:
    """The training env's ``SearchMemory`` (with partial resets) and ``ModulePolicy``'s own copy, fed the same
    observations, write the same features at every step of an episode, and both start afresh at a reset."""
    scenario = get_scenario("sar-v0", **SMALL)
    probe = scenario.make_batched_env(num_envs=1)
    search = SearchMap(scenario.geometry(), agent_names(probe))
    env = training_env(scenario, 6, step_count=False, search=search)
    env.set_seed(0)
    batch = env.rollout(30, break_when_any_done=False)
    groups = groups_of(env)
    done = batch.get(("next", "done")).squeeze(-1)
    assert done[:, :-1].any(), "the rollout must cross an episode's end"
    starts = torch.cat((torch.ones(6, 1, dtype=torch.bool), done[:, :-1]), 1)
    for g in groups:
        maps = batch.get((g.name, SEARCH_MAP))
        fresh = search.update(search.empty(maps.shape[:2], g.name), batch.get((g.name, "observation")), g.name)
        assert torch.equal(maps[starts], fresh[starts]), "a new episode's map holds its first observation only"
        assert maps[~starts].sum() > fresh[~starts].sum(), "the map accumulates within an episode"

    seen: list[torch.Tensor] = []

    def act(*features: torch.Tensor) -> tuple[torch.Tensor, ...]:
        seen.append(features[1].clone())  # hr's
        return tuple(torch.zeros(f.shape[:-1], dtype=torch.int64) for f in features)

    module = TensorDictModule(
        act, in_keys=[(g.name, SEARCH) for g in groups], out_keys=[(g.name, "action") for g in groups]
    )
    policy = ModulePolicy(module, groups, search=search)
    policy.reset(1)
    horizon = int(done[0].nonzero()[0]) + 1  # env 0's first episode
    for t in range(horizon):
        policy.act({g.name: batch.get((g.name, "observation"))[0:1, t] for g in groups})
    assert torch.equal(torch.cat(seen), batch.get(("hr", SEARCH))[0, :horizon])
    policy.reset(1)
    policy.act({g.name: batch.get((g.name, "observation"))[0:1, 0] for g in groups})
    assert torch.equal(seen[-1], batch.get(("hr", SEARCH))[0, :1]), "reset clears the policy's memory"


def test_the_search_memory_refuses_a_scenario_without_a_search_geometry() -> None:
    from pytest_marl.learn import search_map_for

    scenario = get_scenario("example-mpe-spread-v0")
    with pytest.raises(ValueError, match=r"does not declare .*'sar'.*set search_memory = False"):
        search_map_for(scenario, group_agents={"agent": ["agent_0"]}, window=4, blocks=4)


def test_the_features_of_a_few_rows_are_the_whole_batch_s_to_the_last_bit() -> None:
    """``features_of_rows`` (what a partial reset computes) equals ``features`` over the whole batch, bit for bit, for
    any number of rows: the regions' matrix product rounds by how many rows it has, so it is taken whole."""
    scenario = get_scenario("sar-v0")
    search = SearchMap(scenario.geometry(), {"lr": ["lr_0"], "hr": ["hr_0"]})
    generator = torch.Generator().manual_seed(5)
    belief = torch.rand((64, 1, 2, search.cells), generator=generator) < 0.4
    observation = torch.rand((64, 1, 6), generator=generator)
    whole = search.features(belief, observation)
    for count in (1, 2, 3, 5, 8, 13, 64):
        rows = torch.randperm(64, generator=generator)[:count]
        assert torch.equal(search.features_of_rows(belief, observation, rows), whole[rows]), count


def test_a_partial_reset_writes_the_memory_that_the_whole_batch_would(monkeypatch: pytest.MonkeyPatch) -> None:
    """A rollout across episode ends keeps the same belief maps and features, at every step, whether a partial reset
    computes the environments that reset alone (``SearchMemory._write_rows``) or the whole batch as before."""
    from pytest_marl.learn.search import SearchMemory

    scenario = get_scenario("sar-v0", **SMALL)
    search = SearchMap(scenario.geometry(), agent_names(scenario.make_batched_env(num_envs=1)))

    def rollout() -> object:
        env = training_env(scenario, 16, step_count=True, search=search)
        env.set_seed(4)
        torch.manual_seed(4)  # the rollout's random actions
        return env.rollout(40, break_when_any_done=False)

    fast = rollout()
    calls: list[int] = []

    def whole_batch(self, td, group, observation, reset) -> None:  # the computation before _write_rows
        calls.append(int(reset.sum()))
        fresh = self.search.update(self.search.empty(observation.shape[:-2], group), observation, group)
        self._write(td, group, fresh)

    monkeypatch.setattr(SearchMemory, "_write_rows", whole_batch)
    slow = rollout()
    assert calls and min(calls) < 8, "the rollout must reset a few environments at a time"
    for key in [(g, k) for g in ("lr", "hr") for k in (SEARCH, SEARCH_MAP)]:
        for where in (key, ("next", *key)):
            assert torch.equal(fast.get(where), slow.get(where)), where
