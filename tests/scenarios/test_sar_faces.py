"""The faces of sar-v0: PettingZoo and torchrl conformance, and step-by-step agreement between the faces.

- SARParallelEnv passes PettingZoo's parallel_api_test, parallel_seed_test and (through parallel_to_aec) api_test;
- SARTorchEnv passes torchrl's check_env_specs, and a partial reset ("_reset") resets only the masked environments;
- for the same seed and the same random actions, SARParallelEnv, SARBatch(num_envs=1) and SARTorchEnv(num_envs=1)
  give identical observations, rewards (to 1e-5), terminations and truncations at every step;
- pytest_marl.make_env("sar-v0") builds the PettingZoo face; an unknown id is a ValueError naming the known ones.

Each check runs on the paper's defaults and on non-default variants (several agents per type, several targets,
non-square grids, other footprints and reward weights, per-agent start cells).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pettingzoo import ParallelEnv
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec
from pytest_marl_scenarios.sar.core import SARBatch
from pytest_marl_scenarios.sar.parallel_env import SARParallelEnv
from pytest_marl_scenarios.sar.params import SARParams
from pytest_marl_scenarios.sar.torchrl_env import SARTorchEnv
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import pytest_marl

VARIANTS = {
    "paper": SARParams(),
    "teams": SARParams(n_lr=2, n_hr=3, n_targets=3, lr_start=[(0, 0), (19, 19)], hr_start=[(5, 5), (10, 10), (15, 3)]),
    "small-7x5": SARParams(
        grid_width=7, grid_height=5, lr_footprint=(3, 3), hr_footprint=(1, 2), n_targets=2, episode_length=30
    ),
    "wide-12x4": SARParams(
        grid_width=12,
        grid_height=4,
        lr_footprint=(5, 1),
        hr_footprint=(2, 2),
        n_hr=2,
        hr_start=[(0, 0), (11, 3)],
        hr_reward_weight=2.0,
        lr_reward_weight=0.5,
    ),
}
PARAMS = pytest.mark.parametrize("params", list(VARIANTS.values()), ids=list(VARIANTS))


# ---------------------------------------------------------------------------------------------- PettingZoo


@PARAMS
def test_parallel_api(params):
    parallel_api_test(SARParallelEnv(params), num_cycles=300)


@PARAMS
def test_parallel_seed(params):
    parallel_seed_test(lambda: SARParallelEnv(params))


@PARAMS
def test_aec_api(params):
    api_test(parallel_to_aec(SARParallelEnv(params)), num_cycles=300)


@PARAMS
def test_parallel_spaces_and_agents(params):
    env = SARParallelEnv(params)
    observations, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents == list(params.agent_names)
    for a, agent in enumerate(env.possible_agents):
        assert env.observation_space(agent).shape == (params.observation_size,)
        assert env.observation_space(agent).contains(observations[agent])
        assert env.action_space(agent).n == 4
        assert infos[agent]["position"] == params.start_of(a)


# ------------------------------------------------------------------------------------------------- torchrl


@PARAMS
@pytest.mark.parametrize("num_envs", [1, 3])
def test_torchrl_specs(params, num_envs):
    check_env_specs(SARTorchEnv(params, num_envs=num_envs), seed=0)


def _random_actions(env, generator):
    td = TensorDict({}, batch_size=env.batch_size)
    for group, names in env.group_map.items():
        td.set((group, "action"), torch.randint(4, (*env.batch_size, len(names)), generator=generator))
    return td


@pytest.mark.parametrize("params", [VARIANTS["paper"], VARIANTS["teams"]], ids=["paper", "teams"])
def test_partial_reset_resets_only_masked_envs(params):
    env = SARTorchEnv(params, num_envs=4)
    env.set_seed(0)
    td = env.reset()
    generator = torch.Generator().manual_seed(0)
    for _ in range(5):
        td.update(_random_actions(env, generator))
        td = env.step(td)["next"]
    core = env.core
    before = {
        "positions": core.positions().clone(),
        "targets": core.target_positions().clone(),
        "observations": core.observations().clone(),
    }
    assert core.t.tolist() == [5, 5, 5, 5]
    # torchrl's contract: the input carries the state of the envs that are not reset, "_reset" says which are
    td.set("_reset", torch.tensor([[True], [False], [True], [False]]))
    out = env.reset(td)
    assert core.t.tolist() == [0, 5, 0, 5]
    starts = torch.tensor([params.start_of(a) for a in range(params.n_agents)])
    fresh = SARBatch(params, 1)
    fresh.reset()
    for i in (0, 2):
        assert torch.equal(core.positions()[i], starts)
        xy = out["lr", "observation"][i].view(params.n_lr, params.n_agents, 3)[..., :2]
        assert torch.equal(xy, fresh.observations()[0, : params.n_lr].view(params.n_lr, params.n_agents, 3)[..., :2])
    for i in (1, 3):
        assert torch.equal(core.positions()[i], before["positions"][i])
        assert torch.equal(core.target_positions()[i], before["targets"][i])
        assert torch.equal(out["lr", "observation"][i], before["observations"][i, : params.n_lr])
        assert torch.equal(out["hr", "observation"][i], before["observations"][i, params.n_lr :])
    assert not out["done"].any()


def test_step_and_maybe_reset_restarts_finished_envs():
    params = VARIANTS["small-7x5"]
    env = SARTorchEnv(params, num_envs=8)
    env.set_seed(1)
    td = env.reset()
    generator = torch.Generator().manual_seed(1)
    finished = 0
    for _ in range(100):
        t_before = env.core.t.clone()
        td.update(_random_actions(env, generator))
        out, td = env.step_and_maybe_reset(td)
        done = out["next", "done"].squeeze(-1)
        finished += int(done.sum())
        assert torch.equal(env.core.t, torch.where(done, 0, t_before + 1))
    assert finished > 8  # several episodes ended and were restarted


# ---------------------------------------------------------------------------------- the faces agree step by step


def _pz_actions(params, rng):
    return {agent: int(rng.integers(4)) for agent in params.agent_names}


@PARAMS
def test_faces_agree_step_by_step(params):
    names = list(params.agent_names)
    n_lr = params.n_lr
    steps_checked, verified = 0, 0
    for seed in range(16):
        pz = SARParallelEnv(params)
        batch = SARBatch(params, 1)
        trl = SARTorchEnv(params, num_envs=1)
        obs, _ = pz.reset(seed=seed)
        batch.seed(seed)
        batch.reset()
        trl.set_seed(seed)
        td = trl.reset()
        assert (batch.target_slots[:, 0] // 4).tolist() == pz._targets, seed
        assert torch.equal(trl.core.target_slots, batch.target_slots), seed
        rng = np.random.default_rng(seed)
        while pz.agents:
            want = np.stack([obs[a] for a in names])
            trl_obs = torch.cat((td["lr", "observation"][0], td["hr", "observation"][0])).numpy()
            np.testing.assert_array_equal(batch.observations()[0].numpy(), want, err_msg=f"seed {seed} t {pz.t}")
            np.testing.assert_array_equal(trl_obs, want, err_msg=f"seed {seed} t {pz.t}")
            actions = _pz_actions(params, rng)
            vector = torch.tensor([actions[a] for a in names])
            obs, rewards, terminations, truncations, _ = pz.step(actions)
            reward = float(batch.step(vector.view(-1, 1))[0])
            td.set(("lr", "action"), vector[:n_lr].view(1, -1))
            td.set(("hr", "action"), vector[n_lr:].view(1, -1))
            nxt = trl.step(td)["next"]
            where = f"seed {seed} t {pz.t}"
            for agent in names:
                assert rewards[agent] == pytest.approx(reward, abs=1e-5), where
            trl_rewards = torch.cat((nxt["lr", "reward"][0, :, 0], nxt["hr", "reward"][0, :, 0]))
            assert trl_rewards.tolist() == pytest.approx([reward] * len(names), abs=1e-5), where
            term, trunc = terminations[names[0]], truncations[names[0]]
            assert all(terminations[a] == term and truncations[a] == trunc for a in names), where
            assert (bool(batch.terminated[0]), bool(batch.truncated()[0])) == (term, trunc), where
            trl_flags = (bool(nxt["terminated"]), bool(nxt["truncated"]), bool(nxt["done"]))
            assert trl_flags == (term, trunc, term or trunc), where
            td = nxt
            steps_checked += 1
            verified += rewards[names[0]] >= params.hr_reward_weight
        # the final observation, too
        want = np.stack([obs[a] for a in names])
        np.testing.assert_array_equal(batch.observations()[0].numpy(), want)
        np.testing.assert_array_equal(torch.cat((td["lr", "observation"][0], td["hr", "observation"][0])), want)
        assert pz.t == int(batch.t[0]) <= params.episode_length
    assert steps_checked > 16 * 10
    assert verified > 0 or params == VARIANTS["paper"]  # the random walks found targets in the variants


@pytest.mark.parametrize("params", [VARIANTS["small-7x5"], VARIANTS["teams"]], ids=["small-7x5", "teams"])
def test_batch_agrees_with_pettingzoo_over_many_seeds(params):
    """The cheaper pair (no torchrl overhead) over more seeds than the three-face test above."""
    seeds = range(16, 80)
    for seed in seeds:
        pz = SARParallelEnv(params)
        batch = SARBatch(params, 1)
        pz.reset(seed=seed)
        batch.seed(seed)
        batch.reset()
        rng = np.random.default_rng(seed)
        while pz.agents:
            actions = _pz_actions(params, rng)
            obs, rewards, terminations, truncations, _ = pz.step(actions)
            reward = batch.step(torch.tensor([actions[a] for a in params.agent_names]).view(-1, 1))
            assert rewards["hr_0"] == pytest.approx(float(reward[0]), abs=1e-5), seed
            assert terminations["hr_0"] == bool(batch.terminated[0]), seed
            assert truncations["hr_0"] == bool(batch.truncated()[0]), seed
            want = np.stack([obs[a] for a in params.agent_names])
            np.testing.assert_array_equal(batch.observations()[0].numpy(), want, err_msg=f"seed {seed}")


# ---------------------------------------------------------------------------------------------- make_env


def test_make_env_builds_the_pettingzoo_face():
    env = pytest_marl.make_env("sar-v0")
    assert isinstance(env, ParallelEnv) and isinstance(env, SARParallelEnv)
    assert env.params == SARParams()
    env.reset(seed=0)
    assert env.agents == ["lr_0", "hr_0"]
    wide = pytest_marl.make_env("sar-v0", grid_width=30, n_targets=2)
    assert (wide.params.grid_width, wide.params.n_targets) == (30, 2)


def test_make_env_unknown_id_names_the_known_ones():
    with pytest.raises(ValueError, match="nope-v0") as info:
        pytest_marl.make_env("nope-v0")
    assert "sar-v0" in str(info.value)


def test_make_env_unknown_parameter():
    with pytest.raises(ValueError, match="grid_size"):
        pytest_marl.make_env("sar-v0", grid_size=5)
