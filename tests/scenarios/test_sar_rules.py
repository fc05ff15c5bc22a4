"""The seed paper's rules (section 4.1), checked on the batched core (SARBatch) and on the PettingZoo face.

Targets (and sometimes agents) are placed by hand, then scripted moves are played and the observed views, moves,
rewards, terminations and truncations are compared with the rules written out explicitly here:

- a UAV_LR sees the columns x-2..x+1 and the rows y-1..y (clipped at the border), a UAV_HR only its own cell;
- actions 0..3 move up (y-1), down (y+1), left (x-1), right (x+1); a move off the grid stays in place;
- step t pays (L_e - t) for every target a UAV_HR sees for the first time, plus 0.25 for every unverified target a
  UAV_LR sees; the episode terminates when every target was seen by a UAV_HR and is truncated at t = L_e;
- targets are placed on distinct cells outside every UAV_HR's start view, reproducibly for a seed.
"""

from __future__ import annotations

import pytest
import torch
from pytest_marl_scenarios.sar.core import DOWN, LEFT, RIGHT, UP, SARBatch
from pytest_marl_scenarios.sar.parallel_env import SARParallelEnv
from pytest_marl_scenarios.sar.params import SARParams

PAPER = SARParams()


def run_batch(params, targets, script):
    """Play ``script`` (a tuple of actions per step, in agent order) on SARBatch(num_envs=1) with targets placed."""
    batch = SARBatch(params, 1)
    batch.reset()
    batch.target_slots[:, 0] = torch.tensor([4 * batch.tables.cell_of(x, y) for x, y in targets])
    out = []
    for actions in script:
        reward = batch.step(torch.tensor(actions).view(-1, 1))
        out.append((float(reward[0]), bool(batch.terminated[0]), bool(batch.truncated()[0])))
    return out


def run_pz(params, targets, script):
    """The same on SARParallelEnv, writing the target cells into the env after reset."""
    env = SARParallelEnv(params)
    env.reset(seed=0)
    env._targets = [env.tables.cell_of(x, y) for x, y in targets]
    env._pending = [True] * len(targets)
    out = []
    for actions in script:
        _, rewards, terminations, truncations, _ = env.step(dict(zip(env.possible_agents, actions)))
        first = env.possible_agents[0]
        out.append((rewards[first], terminations[first], truncations[first]))
    return out


FACES = pytest.mark.parametrize("run", [run_batch, run_pz], ids=["batch", "pettingzoo"])


def lr_sees(agent, target):
    (x, y), (tx, ty) = agent, target
    return x - 2 <= tx <= x + 1 and y - 1 <= ty <= y


def start_and_action(q, height):
    """A start cell and an action that end on q after one step (against a wall if q is on the top/bottom row)."""
    x, y = q
    if y == 0:
        return q, UP
    if y == height - 1:
        return q, DOWN
    return (x, y + 1), UP


@pytest.mark.parametrize("params", [PAPER, SARParams(grid_width=7, grid_height=4)], ids=["20x20", "7x4"])
def test_views_lr_4x2_and_hr_own_cell_everywhere(params):
    """Both agents end on q; one env per target cell; the flags and the reward must be exactly the paper's views."""
    w, h = params.grid_width, params.grid_height
    cells = [(x, y) for y in range(h) for x in range(w)]
    batch = SARBatch(params, len(cells))
    for q in cells:
        batch.reset()
        start, action = start_and_action(q, h)
        batch.slots[:] = 4 * batch.tables.cell_of(*start)
        batch.target_slots[0] = torch.tensor([4 * batch.tables.cell_of(*c) for c in cells])
        reward = batch.step(torch.full((2, len(cells)), action))
        assert (batch.positions() == torch.tensor(q)).all()
        flags = batch.observations()[:, :, 2]  # own flag of each agent
        want_lr = torch.tensor([lr_sees(q, c) for c in cells])
        want_hr = torch.tensor([c == q for c in cells])
        assert torch.equal(flags[:, 0].bool(), want_lr), q
        assert torch.equal(flags[:, 1].bool(), want_hr), q
        value = params.episode_length - 1
        assert torch.allclose(reward, 0.25 * want_lr.float() + value * want_hr.float())


@pytest.mark.parametrize("q", [(0, 0), (19, 0), (0, 19), (19, 19), (1, 10), (18, 1), (10, 10)])
def test_views_on_the_pettingzoo_face(q):
    start, action = start_and_action(q, 20)
    for target in [(x, y) for y in range(max(0, q[1] - 3), min(20, q[1] + 3)) for x in range(20)]:
        env = SARParallelEnv()
        env.reset(seed=1)
        env._cells = [env.tables.cell_of(*start)] * 2
        env._targets = [env.tables.cell_of(*target)]
        obs, rewards, _, _, infos = env.step({"lr_0": action, "hr_0": action})
        assert infos["lr_0"]["position"] == infos["hr_0"]["position"] == q
        assert obs["lr_0"][2] == float(lr_sees(q, target)), (q, target)
        assert obs["hr_0"][2] == float(target == q), (q, target)
        assert rewards["lr_0"] == 0.25 * lr_sees(q, target) + 69 * (target == q)


@pytest.mark.parametrize(
    "footprint, cols, rows", [((3, 5), (-1, 1), (-2, 2)), ((2, 2), (-1, 0), (-1, 0)), ((1, 3), (0, 0), (-1, 1))]
)
def test_other_footprints_follow_the_docstring_rule(footprint, cols, rows):
    params = SARParams(grid_width=9, grid_height=9, lr_footprint=footprint, lr_start=(4, 5), hr_start=(0, 0))
    cells = [(x, y) for y in range(9) for x in range(9)]
    batch = SARBatch(params, len(cells))
    batch.reset()
    batch.target_slots[0] = torch.tensor([4 * batch.tables.cell_of(*c) for c in cells])
    batch.step(torch.tensor([[UP], [UP]]).expand(2, len(cells)))  # LR to (4, 4), HR stays at (0, 0)
    want = [4 + cols[0] <= x <= 4 + cols[1] and 4 + rows[0] <= y <= 4 + rows[1] for x, y in cells]
    assert batch.observations()[:, 0, 2].bool().tolist() == want


@pytest.mark.parametrize("params", [PAPER, SARParams(grid_width=5, grid_height=3)], ids=["20x20", "5x3"])
def test_moves_and_walls(params):
    w, h = params.grid_width, params.grid_height
    cells = [(x, y) for y in range(h) for x in range(w)]
    batch = SARBatch(params, len(cells))
    for action, (dx, dy) in {UP: (0, -1), DOWN: (0, 1), LEFT: (-1, 0), RIGHT: (1, 0)}.items():
        batch.reset()
        batch.slots[:] = torch.tensor([4 * batch.tables.cell_of(*c) for c in cells])
        batch.step(torch.full((2, len(cells)), action))
        want = [(x + dx, y + dy) if 0 <= x + dx < w and 0 <= y + dy < h else (x, y) for x, y in cells]
        assert batch.positions()[:, 0].tolist() == [list(c) for c in want]
        assert batch.positions()[:, 1].tolist() == [list(c) for c in want]


def test_moves_on_the_pettingzoo_face():
    env = SARParallelEnv()
    env.reset(seed=0)
    env._targets = [env.tables.cell_of(19, 19)]
    path = [(UP, (10, 9)), (LEFT, (9, 9)), (DOWN, (9, 10)), (RIGHT, (10, 10))] + [(UP, None)] * 10
    path += [(UP, (10, 0)), (LEFT, (9, 0))]
    for action, want in path:
        _, _, _, _, infos = env.step({"lr_0": action, "hr_0": action})
        if want is not None:
            assert infos["hr_0"]["position"] == infos["lr_0"]["position"] == want


# HR starts at (10, 0) and waits against the top wall (UP), then steps DOWN onto the target (10, 1) at step T.
# An LR starting at (10, 2) and alternating UP/DOWN stands on rows 1 and 2 and so sees row 1 at every step;
# an LR starting at (0, 19) and pressing DOWN never sees it.
def verify_script(T, lr_cues, length=70):
    lr_moves = [UP if t % 2 else DOWN for t in range(1, length + 1)] if lr_cues else [DOWN] * length
    return [(lr_moves[t - 1], DOWN if t == T else UP) for t in range(1, length + 1)]


@FACES
@pytest.mark.parametrize("T", [1, 2, 35, 69, 70])
@pytest.mark.parametrize("lr_cues", [True, False])
def test_verification_reward_termination(run, T, lr_cues):
    params = SARParams(hr_start=(10, 0), lr_start=(10, 2) if lr_cues else (0, 19))
    out = run(params, [(10, 1)], verify_script(T, lr_cues)[:T])
    cue = 0.25 if lr_cues else 0.0
    for t, (reward, terminated, truncated) in enumerate(out, start=1):
        want = (70 - t) + cue if t == T else cue
        assert reward == pytest.approx(want, abs=1e-5), t
        assert terminated == (t == T), t
        assert truncated is False, t


@FACES
@pytest.mark.parametrize("length", [70, 7])
def test_truncation_at_episode_length_with_lr_cue_only(run, length):
    params = SARParams(hr_start=(10, 0), lr_start=(10, 2), episode_length=length)
    out = run(params, [(10, 1)], verify_script(T=None, lr_cues=True, length=length))
    assert [r for r, _, _ in out] == pytest.approx([0.25] * length)
    assert [trunc for _, _, trunc in out] == [False] * (length - 1) + [True]
    assert not any(term for _, term, _ in out)


@FACES
def test_several_targets_each_pay_once(run):
    # LR waits on (2, 0) against the top wall: it sees (2, 0) (columns 0..3, row 0), which pays 0.25 only until verified
    params = SARParams(n_targets=3, hr_start=(0, 0), lr_start=(2, 0))
    hr = [RIGHT, RIGHT, LEFT, RIGHT, RIGHT, RIGHT, RIGHT] + [UP] * 63  # on (2, 0) at t = 2 and 4, (5, 0) at t = 7
    out = run(params, [(2, 0), (5, 0), (15, 15)], [(UP, a) for a in hr])
    rewards = [r for r, _, _ in out]
    assert rewards[:7] == [0.25, 68.25, 0, 0, 0, 0, 63]
    assert sum(rewards) == 0.25 + 68.25 + 63
    assert not any(term for _, term, _ in out)
    assert [trunc for _, _, trunc in out] == [False] * 69 + [True]
    # the last target verified at t = 8 ends the episode
    out = run(params, [(2, 0), (5, 0), (6, 0)], [(UP, a) for a in [*hr[:7], RIGHT]])
    assert [r for r, _, _ in out] == [0.25, 68.25, 0, 0, 0, 0, 63, 62]
    assert [term for _, term, _ in out] == [False] * 7 + [True]


@FACES
def test_two_uavs_seeing_one_target_pay_once(run):
    params = SARParams(n_lr=2, n_hr=2, n_targets=2, hr_start=(0, 0), lr_start=(2, 6))
    # both HR walk right along row 0 and reach (3, 0) together at t = 3; both LR walk up from (2, 6) and see (2, 4)
    out = run(params, [(3, 0), (2, 4)], [(UP, UP, RIGHT, RIGHT)] * 3)
    # t = 1: LR on (2, 5) see rows 4..5 -> 0.25; t = 2: (2, 4) rows 3..4 -> 0.25; t = 3: (2, 3) rows 2..3 -> 0
    assert [r for r, _, _ in out] == pytest.approx([0.25, 0.25, 67])
    assert not any(term for _, term, _ in out)


@pytest.mark.parametrize(
    "params",
    [
        PAPER,
        SARParams(n_hr=2, hr_footprint=(3, 3), hr_start=[(0, 0), (10, 10)]),
        SARParams(grid_width=4, grid_height=3, n_targets=5),
    ],
    ids=["paper", "2hr-3x3", "4x3-5targets"],
)
def test_targets_never_start_in_a_hr_view_and_are_distinct(params):
    batch = SARBatch(params, 20_000 // params.n_targets)
    batch.seed(7)
    batch.reset()
    excluded = {tuple(c) for c in params.hr_start_view_cells()}
    seen = {tuple(c) for env in batch.target_positions().tolist() for c in env}
    free = {(x, y) for x in range(params.grid_width) for y in range(params.grid_height)} - excluded
    assert seen == free  # every free cell is drawn, no excluded one
    for env in batch.target_positions().tolist():
        assert len({tuple(c) for c in env}) == params.n_targets
    env = SARParallelEnv(params)
    for seed in range(300):
        env.reset(seed=seed)
        assert {env.tables.xy_of(c) for c in env._targets}.isdisjoint(excluded)


@pytest.mark.parametrize(
    "params",
    [
        PAPER,
        SARParams(n_targets=3, n_lr=2, lr_start=(0, 0)),
        SARParams(grid_width=6, grid_height=5, episode_length=12, n_targets=4),
    ],
    ids=["paper", "3targets-2lr", "6x5-L12-4targets"],
)
def test_episode_reward_within_bound(params):
    n = 512
    batch = SARBatch(params, n)
    batch.seed(3)
    batch.reset()
    generator = torch.Generator().manual_seed(3)
    total = torch.zeros(n)
    for _ in range(params.episode_length):
        alive = ~batch.done()
        reward = batch.step(torch.randint(4, (params.n_agents, n), generator=generator))
        total += torch.where(alive, reward, 0.0)
    assert batch.done().all()
    assert total.max() <= params.max_episode_reward() + 1e-4
    assert total.max() > 0  # some episodes earn something


def test_same_seed_same_targets():
    params = SARParams(n_targets=3)
    a, b, c = SARBatch(params, 64), SARBatch(params, 64), SARBatch(params, 64)
    a.seed(11), b.seed(11), c.seed(12)
    for batch in (a, b, c):
        batch.reset()
    assert torch.equal(a.target_slots, b.target_slots)
    assert not torch.equal(a.target_slots, c.target_slots)
    env1, env2, placements = SARParallelEnv(params), SARParallelEnv(params), set()
    for seed in range(20):
        env1.reset(seed=seed), env2.reset(seed=seed)
        assert env1._targets == env2._targets and (env1.state() == env2.state()).all()
        placements.add(tuple(env1._targets))
    assert len(placements) > 15  # different seeds place different targets
