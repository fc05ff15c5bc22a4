"""V-trace as impala and appo use it: the importance ratios are the taken actions', hand-computed targets on a small
example, and a truncation inside a batch that does not bootstrap from the next episode.

torchrl's ``VTrace`` estimator evaluates log pi of a fresh sample or of the policy's mode, not of the action taken,
so with a categorical policy every rho it computes is clipped to 1 and nothing is corrected; these tests pin
``pytest_marl.learn.vtrace`` (torchrl's ``vtrace_advantage_estimate`` with log-probabilities we compute) and the
learners' use of it.
"""

from __future__ import annotations

import math

import pytest
import torch
from pytest_marl_algorithms.appo import APPO
from pytest_marl_algorithms.impala import IMPALA
from torchrl.collectors import Collector

from pytest_marl import get_scenario
from pytest_marl.learn import expand_done_keys, vtrace, vtrace_advantages

SMALL = {"grid_width": 6, "grid_height": 6, "episode_length": 20}


def column(*values: float) -> torch.Tensor:
    """One env, ``len(values)`` steps, one agent: ``(1, T, 1, 1)``."""
    return torch.tensor(values, dtype=torch.float32).view(1, -1, 1, 1)


def flags(*values: bool) -> torch.Tensor:
    return torch.tensor(values).view(1, -1, 1, 1)


def test_stale_rhos_and_targets_equal_a_hand_computed_example() -> None:
    # pi / mu of the taken actions: 2 (clipped to 1), 0.5 and 0.8; gamma 0.9; no episode ends
    log_pi = column(math.log(0.4), math.log(0.1), math.log(0.4))
    log_mu = column(math.log(0.2), math.log(0.2), math.log(0.5))
    value, next_value = column(1.0, 2.0, 3.0), column(2.0, 3.0, 4.0)
    reward = column(1.0, 0.0, 2.0)
    none = flags(False, False, False)
    advantage, target = vtrace(log_pi, log_mu, value, next_value, reward, none, none, gamma=0.9)
    # by hand: delta_t = rho_t (r_t + 0.9 V_{t+1} - V_t) = 1.8, 0.35, 2.08;
    # v_t - V_t = delta_t + 0.9 c_t (v_{t+1} - V_{t+1}): 2.08, 0.35 + 0.9 * 0.5 * 2.08 = 1.286, 1.8 + 0.9 * 1.286
    expected_target = [1.0 + 1.8 + 0.9 * 1.286, 2.0 + 1.286, 3.0 + 2.08]
    # advantage_t = rho_t (r_t + 0.9 v_{t+1} - V_t), with v_3 = V(x_3) = 4 at the batch's end
    expected_advantage = [1.0 * (1 + 0.9 * expected_target[1] - 1), 0.5 * (0 + 0.9 * expected_target[2] - 2), 2.08]
    assert target.flatten().tolist() == pytest.approx(expected_target, abs=1e-5)
    assert advantage.flatten().tolist() == pytest.approx(expected_advantage, abs=1e-5)


def test_a_truncation_inside_a_batch_bootstraps_from_its_own_episode() -> None:
    # on-policy; the first episode is truncated after step 1, the second starts at step 2 (values 100: far off)
    zeros = column(0.0, 0.0, 0.0, 0.0)
    value, next_value = column(1.0, 2.0, 100.0, 100.0), column(2.0, 5.0, 100.0, 100.0)
    reward = column(1.0, 1.0, 7.0, 7.0)
    done, terminated = flags(False, True, False, False), flags(False, False, False, False)
    advantage, target = vtrace(zeros, zeros, value, next_value, reward, done, terminated, gamma=0.5)
    # step 1 bootstraps from its own next observation's value (5), not from the next episode's v_2
    assert target[0, 1].item() == pytest.approx(1 + 0.5 * 5)
    assert advantage[0, 1].item() == pytest.approx(1 + 0.5 * 5 - 2)
    # step 0 sees only its episode: lambda = 1 return 1 + 0.5 * (1 + 0.5 * 5)
    assert target[0, 0].item() == pytest.approx(1 + 0.5 * (1 + 0.5 * 5))
    # a termination at the same place does not bootstrap at all
    advantage, target = vtrace(zeros, zeros, value, next_value, reward, done, done, gamma=0.5)
    assert target[0, 1].item() == pytest.approx(1.0)
    assert target[0, 0].item() == pytest.approx(1 + 0.5 * 1)


def collected_batch(learner) -> object:
    """One batch collected with the learner's own policy module, in this process."""
    collector = Collector(
        learner.env,
        learner.policy_module,
        frames_per_batch=learner.env.batch_size[0] * 8,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    collector.set_seed(0)
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    expand_done_keys(batch, learner.groups)
    return batch


def taken_log_prob(learner, batch, group) -> torch.Tensor:
    """log pi(taken action) under the learner's actor as it is now, by hand: softmax of the logits it computes."""
    actor = next(a for a, g in zip(learner.actors, learner.groups) if g is group)
    logits_module = actor.module[0] if hasattr(actor, "module") else actor[0]
    logits = logits_module(batch.select(*actor.in_keys).clone(False)).get((group.name, "logits"))
    action = batch.get((group.name, "action"))
    return torch.log_softmax(logits, -1).gather(-1, action.unsqueeze(-1))


@pytest.mark.parametrize("learner_class", [IMPALA, APPO], ids=["impala", "appo"])
def test_the_learners_correct_a_stale_batch_with_the_taken_actions_ratios(learner_class) -> None:
    learner = learner_class(get_scenario("sar-v0", **SMALL), {"envs_per_actor": 16}, seed=0)
    batch = collected_batch(learner)
    # on-policy: log pi == log mu for every taken action, so every rho is 1
    on_policy = vtrace_advantages(batch.clone(), learner.losses, learner.groups, learner.config.gamma)
    for group in learner.groups:
        assert torch.allclose(on_policy[group.name], torch.ones_like(on_policy[group.name]), atol=1e-5)
        assert torch.allclose(
            taken_log_prob(learner, batch, group).squeeze(-1), batch.get((group.name, "action_log_prob")), atol=1e-5
        )
    # the learner moves on: its weights change, the batch is now a stale one
    with torch.no_grad():
        generator = torch.Generator().manual_seed(1)
        for actor in learner.actors:
            for p in actor.parameters():
                p.add_(0.3 * torch.randn(p.shape, generator=generator))
    stale = batch.clone()
    learner.advantages(stale)
    for group in learner.groups:
        log_pi = taken_log_prob(learner, batch, group)
        log_mu = batch.get((group.name, "action_log_prob")).unsqueeze(-1)
        rho = (log_pi - log_mu).exp()
        assert (rho < 0.99).float().mean() > 0.2, (
            "a stale batch has many taken actions the learner now finds less likely"
        )
        critic = next(loss.critic_network for loss, g in zip(learner.losses, learner.groups) if g is group)
        value = critic(batch.select(*critic.in_keys).clone(False)).get((group.name, "state_value"))
        next_value = critic(batch.get("next").select(*critic.in_keys).clone(False)).get((group.name, "state_value"))
        reward = batch.get(("next", group.name, "reward"))
        done = batch.get(("next", group.name, "done")).reshape(reward.shape)
        terminated = batch.get(("next", group.name, "terminated")).reshape(reward.shape)
        advantage, target = vtrace(
            log_pi, log_mu, value, next_value, reward, done, terminated, gamma=learner.config.gamma
        )
        assert torch.allclose(stale.get((group.name, "advantage")), advantage, atol=1e-5)
        assert torch.allclose(stale.get((group.name, "value_target")), target, atol=1e-5)
