"""SARParams: the paper's defaults, and one ValueError per invalid parameter.

Every invalid value must be rejected when the parameters are built, with a message that names the parameter and
says what range is valid (so a typo in a TOML case reads as one clear sentence). The defaults must be the seed
paper's set-up (section 4.1): a 20x20 grid, L_e = 70, one UAV_LR with a 4x2 view and one UAV_HR with a 1x1 view,
both starting at (10, 10), one target, reward weights 1.0 (verification) and 0.25 (LR cue).
"""

from __future__ import annotations

import re

import pytest
from pytest_marl_scenarios.sar.params import SARParams


def _raises(match_all: list[str], **kwargs):
    """Build SARParams(**kwargs), expect a ValueError, and check that every fragment appears in its message."""
    with pytest.raises(ValueError) as info:
        SARParams(**kwargs)
    message = str(info.value)
    for fragment in match_all:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


# ----------------------------------------------------------------------------------------------------- defaults


def test_defaults_are_the_paper():
    p = SARParams()
    assert (p.grid_width, p.grid_height) == (20, 20)
    assert p.episode_length == 70
    assert (p.n_lr, p.n_hr) == (1, 1)
    assert p.lr_footprint == (4, 2)
    assert p.hr_footprint == (1, 1)
    assert p.lr_start == ((10, 10),)
    assert p.hr_start == ((10, 10),)
    assert p.n_targets == 1
    assert p.hr_reward_weight == 1.0
    assert p.lr_reward_weight == 0.25
    assert p.agent_names == ("lr_0", "hr_0")
    assert p.n_agents == 2
    assert p.observation_size == 6


def test_agent_names_list_every_lr_then_every_hr():
    p = SARParams(n_lr=3, n_hr=2)
    assert p.agent_names == ("lr_0", "lr_1", "lr_2", "hr_0", "hr_1")
    assert p.observation_size == 15
    assert p.footprint_of(2) == p.lr_footprint and p.footprint_of(3) == p.hr_footprint


def test_start_cells_normalised_per_agent():
    p = SARParams(grid_width=8, grid_height=6, n_lr=2, n_hr=3, lr_start=[1, 2], hr_start=[(0, 0), (7, 5), (3, 3)])
    assert p.lr_start == ((1, 2), (1, 2))
    assert p.hr_start == ((0, 0), (7, 5), (3, 3))
    assert [p.start_of(a) for a in range(5)] == [(1, 2), (1, 2), (0, 0), (7, 5), (3, 3)]
    # the default start is the centre of a non-square grid
    q = SARParams(grid_width=9, grid_height=5)
    assert q.lr_start == q.hr_start == ((4, 2),)


def test_footprint_given_as_list_becomes_tuple():
    p = SARParams(lr_footprint=[3, 3])
    assert p.lr_footprint == (3, 3) and isinstance(p.lr_footprint, tuple)


def test_default_max_episode_reward():
    # one target verified at t = 1 earns 69, plus at most 0.25 on each of the 70 steps
    assert SARParams().max_episode_reward() == pytest.approx(69 + 0.25 * 70)


# ------------------------------------------------------------------------------------------------ invalid values


@pytest.mark.parametrize("name", ["grid_width", "grid_height"])
@pytest.mark.parametrize("value", [0, -3])
def test_grid_size_too_small(name, value):
    _raises([name, "1..1024", str(value)], **{name: value})


@pytest.mark.parametrize("name", ["grid_width", "grid_height"])
@pytest.mark.parametrize("value", [2.5, "20", True, None])
def test_grid_size_not_an_integer(name, value):
    _raises([name, "integer"], **{name: value})


@pytest.mark.parametrize("name", ["grid_width", "grid_height", "episode_length", "n_lr", "n_hr", "n_targets"])
def test_non_integer_message_names_the_range(name):
    message = _raises([name, "integer"], **{name: 2.5})
    assert re.search(r">= 1|1\.\.\d+", message), message


def test_episode_length_zero():
    _raises(["episode_length", ">= 1", "(got 0)"], episode_length=0)


@pytest.mark.parametrize("name", ["n_lr", "n_hr"])
def test_agent_count_zero(name):
    _raises([name, "1..64", "(got 0)"], **{name: 0})


@pytest.mark.parametrize("name", ["n_lr", "n_hr"])
def test_agent_count_too_large(name):
    _raises([name, "1..64", "(got 65)"], **{name: 65})


@pytest.mark.parametrize("name", ["lr_footprint", "hr_footprint"])
@pytest.mark.parametrize("value", [(21, 1), (1, 21), (0, 1), (1, 0), (-1, 2)])
def test_footprint_does_not_fit(name, value):
    _raises([name, "width in 1..20", "height in 1..20"], **{name: value})


@pytest.mark.parametrize("name", ["lr_footprint", "hr_footprint"])
@pytest.mark.parametrize("value", [4, "42", (4,), (4, 2, 1), (4.0, 2), (True, 1), None])
def test_footprint_not_a_pair_of_integers(name, value):
    _raises([name, "(width, height)", "width in 1..20"], **{name: value})


def test_footprint_range_follows_a_non_square_grid():
    _raises(["lr_footprint", "width in 1..6", "height in 1..3"], grid_width=6, grid_height=3, lr_footprint=(7, 1))


@pytest.mark.parametrize("name", ["lr_start", "hr_start"])
@pytest.mark.parametrize("cell", [(20, 5), (5, 20), (-1, 0), (0, -1)])
def test_single_start_cell_off_grid(name, cell):
    _raises([name, "off the 20x20 grid", "x must be in 0..19", "y in 0..19"], **{name: cell})


@pytest.mark.parametrize("name", ["lr_start", "hr_start"])
def test_per_agent_start_cell_off_grid(name):
    counts = {"n_lr": 2, "n_hr": 2}
    _raises(
        [name, "(3, 7)", "off the 5x4 grid", "x must be in 0..4", "y in 0..3"],
        grid_width=5,
        grid_height=4,
        **counts,
        **{name: [(0, 0), (3, 7)]},
    )


@pytest.mark.parametrize("name", ["lr_start", "hr_start"])
@pytest.mark.parametrize("cells", [[(0, 0)] * 3, [(1, 1)]])
def test_per_agent_start_list_of_wrong_length(name, cells):
    _raises([name, f"lists {len(cells)} start cells", "exactly 2"], n_lr=2, n_hr=2, **{name: cells})


@pytest.mark.parametrize("name", ["lr_start", "hr_start"])
@pytest.mark.parametrize("value", ["ab", 3, (1.0, 2.0), [(1, 2), "xy"]])
def test_start_not_a_cell(name, value):
    _raises([name, "(x, y) cell"], **{name: value})


def test_too_many_targets():
    # 20 x 20 = 400 cells, one of them is the UAV_HR's starting view: 399 free
    _raises(["n_targets", "1..399", "(got 400)"], n_targets=400)
    assert SARParams(n_targets=399).n_targets == 399
    # a 3x3 HR view at (1, 1) on a 4x3 grid hides 9 of 12 cells
    _raises(
        ["n_targets", "1..3", "(got 4)"], grid_width=4, grid_height=3, hr_footprint=(3, 3), hr_start=(1, 1), n_targets=4
    )


def test_zero_targets():
    _raises(["n_targets", "1..399", "(got 0)"], n_targets=0)


def test_hr_start_views_cover_the_whole_grid():
    _raises(
        ["UAV_HR start views cover all 4 cells", "hr_footprint"],
        grid_width=2,
        grid_height=2,
        lr_footprint=(1, 1),
        hr_footprint=(2, 2),
        hr_start=(1, 1),
    )


@pytest.mark.parametrize("name", ["hr_reward_weight", "lr_reward_weight"])
@pytest.mark.parametrize("value", [-0.25, -1, float("inf"), float("nan"), "1.0", None, True])
def test_bad_reward_weight(name, value):
    _raises([name, "finite number >= 0"], **{name: value})


@pytest.mark.parametrize("name", ["hr_reward_weight", "lr_reward_weight"])
def test_zero_and_int_reward_weights_are_valid(name):
    assert getattr(SARParams(**{name: 0}), name) == 0.0
    value = getattr(SARParams(**{name: 2}), name)
    assert value == 2.0 and isinstance(value, float)


def test_from_mapping_builds_params():
    p = SARParams.from_mapping({"grid_width": 12, "n_targets": 3})
    assert p == SARParams(grid_width=12, n_targets=3)


def test_from_mapping_names_unknown_keys_and_the_valid_ones():
    with pytest.raises(ValueError) as info:
        SARParams.from_mapping({"grid_width": 12, "grid_size": 5, "agents": 2})
    message = str(info.value)
    assert "agents, grid_size" in message
    for field in ("grid_width", "grid_height", "episode_length", "n_targets", "lr_reward_weight"):
        assert field in message.split("valid ones are", 1)[1]


def test_from_mapping_still_validates_values():
    with pytest.raises(ValueError, match="episode_length"):
        SARParams.from_mapping({"episode_length": 0})


def test_numpy_integers_are_accepted_as_plain_ints():
    import numpy as np

    params = SARParams(grid_width=np.int64(12), n_targets=np.int32(2))
    assert params.grid_width == 12 and type(params.grid_width) is int
    assert type(params.n_targets) is int
