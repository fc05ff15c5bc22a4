"""MAPPO's centralised critic (``pytest_marl.learn.centralised_value_critic``, ``ppo``'s ``centralised_critic``) and
``ppo_search`` where a scenario has no search geometry: each agent's value reads every agent's observation of its
group, a group of one agent is the plain critic, and ``ppo_search`` turns its memory off (and refuses it, named) on
the example scenarios."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import ValueOperator

from pytest_marl import get_scenario
from pytest_marl.core.groups import Group
from pytest_marl.learn import centralised_value_critic, value_critic


def values(critic: ValueOperator, observation: torch.Tensor) -> torch.Tensor:
    td = TensorDict({("team", "observation"): observation}, batch_size=observation.shape[:1])
    return critic(td).get(("team", "state_value"))


def test_each_agents_value_reads_its_own_observation_and_the_whole_groups_by_hand() -> None:
    torch.manual_seed(0)
    group = Group("team", 3, 2, 4)
    critic = centralised_value_critic(group, hidden_sizes=(8,))
    observation = torch.randn(5, 3, 2)
    got = values(critic, observation)
    assert got.shape == (5, 3, 1)
    network = critic.module.network
    for i in range(3):  # agent i's input is its own (x, y) and then agents 0, 1, 2's, in the group's order
        by_hand = network(torch.cat([observation[:, i], observation.reshape(5, 6)], dim=-1))
        torch.testing.assert_close(got[:, i], by_hand)
    # another agent's observation moves agent 0's value; a decentralised critic's stays put
    moved = observation.clone()
    moved[:, 2] += 1.0
    assert not torch.allclose(values(critic, moved)[:, 0], got[:, 0])
    plain = value_critic(group, hidden_sizes=(8,))
    assert torch.equal(values(plain, moved)[:, 0], values(plain, observation)[:, 0])


def test_a_group_of_one_agent_gets_the_plain_critic_and_the_same_weights() -> None:
    group = Group("team", 1, 2, 4)
    torch.manual_seed(1)
    centralised = centralised_value_critic(group, hidden_sizes=(8,))
    torch.manual_seed(1)
    plain = value_critic(group, hidden_sizes=(8,))
    observation = torch.randn(4, 1, 2)
    torch.testing.assert_close(values(centralised, observation), values(plain, observation), rtol=0, atol=0)


def test_ppo_search_keeps_no_map_without_a_search_geometry_and_refuses_one_named() -> None:
    from pytest_marl_algorithms.ppo import PPO
    from pytest_marl_algorithms.ppo_search import SearchPPO

    spread = get_scenario("example-mpe-spread-v0")
    learner = SearchPPO(spread, {"num_envs": 2}, seed=0)
    assert learner.search is None and not learner.config.centralised_critic
    (loss,) = PPO(spread, {"num_envs": 2, "centralised_critic": True}, seed=0).losses
    assert type(loss.critic_network.module).__name__ == "_Centralised"  # one group of three agents: centralised
    on_sar = SearchPPO(get_scenario("sar-v0"), {"num_envs": 2}, seed=0)
    assert on_sar.search is not None
    with pytest.raises(ValueError, match=r"does not declare .*set search_memory = False on it"):
        SearchPPO(spread, {"num_envs": 2, "search_memory": True}, seed=0)
