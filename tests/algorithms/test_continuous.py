"""Continuous actions: the learners that act in a ``Box`` (a bounded Gaussian head for ppo, a2c, pg, a3c, impala and
appo; sac in its original, continuous form) keep every action within the declared bounds; continuous sac's soft
target is the one of Haarnoja et al., pinned on a hand-computed case; ppo's memory refuses a continuous group."""

from __future__ import annotations

import math
import warnings

import pytest
import torch
from tensordict import TensorDict

from pytest_marl import get_scenario
from pytest_marl.api import TrainingRun
from pytest_marl.core.groups import Group
from pytest_marl.core.registry import default_registry
from pytest_marl.evaluation import evaluate
from pytest_marl.learn import ObservationFeatures

pytest.importorskip("mpe2", reason="the continuous example needs pip install 'pytest-marl[examples]'")

SCENARIO = "example-mpe-spread-continuous-v0"
SHORT = {"max_cycles": 10}
FEW_ENVS = {
    "a2c": {"num_envs": 4, "rollout_steps": 8},
    "a3c": {"workers": 2, "envs_per_worker": 2, "rollout_steps": 8},
    "appo": {"actors": 2, "envs_per_actor": 2, "rollout_steps": 8},
    "impala": {"actors": 2, "envs_per_actor": 2, "rollout_steps": 8},
    "pg": {"num_envs": 4, "rollout_steps": 10},
    "ppo": {"num_envs": 4, "rollout_steps": 8},
    "sac": {"num_envs": 4, "learning_starts": 16, "batch_size": 16},
}
"""Each learner that acts in continuous actions, stepping a handful of environments."""
ASYNCHRONOUS = {"a3c", "appo", "impala"}


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mpe2 announces itself
        yield


def test_the_learners_that_act_in_continuous_actions_are_the_ones_registered_so() -> None:
    registry = default_registry()
    spec = registry.scenarios[SCENARIO]
    acting = {name for name, a in registry.algorithms.items() if a.learns and a.acts_in(spec) and not a.variant_of}
    assert acting == set(FEW_ENVS)
    assert not registry.algorithms["dqn"].acts_in(spec) and not registry.algorithms["rainbow"].acts_in(spec)


class Recording:
    """A policy that passes on another's actions and keeps them, to check every one the evaluator played."""

    def __init__(self, policy) -> None:
        self.policy, self.actions = policy, []

    def reset(self, num_envs: int) -> None:
        self.policy.reset(num_envs)

    def act(self, observations):
        actions = self.policy.act(observations)
        self.actions.append(actions["agent"].clone())
        return actions


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in ASYNCHRONOUS else n for n in sorted(FEW_ENVS)]
)
def test_a_learners_actions_stay_within_the_declared_bounds(name: str) -> None:
    scenario = get_scenario(SCENARIO, **SHORT)
    algorithm = default_registry().algorithms[name].load()(scenario, FEW_ENVS[name], seed=0)
    run = TrainingRun(steps=400, seed=0)
    algorithm.train(run)
    assert run.steps_done >= 400 and run.episodes_done > 0
    policy = Recording(algorithm.policy())
    summary = evaluate(policy, scenario, 8, seed=1, detail=True).summary()
    assert summary["episodes"] == 8 and all(math.isfinite(v) for v in summary.values())
    actions = torch.cat(policy.actions)
    assert actions.dtype == torch.float32 and actions.shape[1:] == (3, 5)
    assert torch.isfinite(actions).all() and actions.min() >= 0.0 and actions.max() <= 1.0
    assert actions.std() > 0.01  # a policy that acts, not a constant at a bound


def test_the_case_log_keeps_each_agents_mean_action_on_continuous_actions() -> None:
    scenario = get_scenario(SCENARIO, **SHORT)

    class Constant:
        def reset(self, num_envs: int) -> None:
            pass

        def act(self, observations):
            return {"agent": torch.tensor([0.1, 0.2, 0.3, 0.4, 0.5]).expand(*observations["agent"].shape[:2], 5)}

    result = evaluate(Constant(), scenario, 2, seed=0, detail=True)
    assert set(result.agents[0]) == {"agent_0", "agent_1", "agent_2"}
    for agent in result.agents[1].values():
        assert agent["action_mean"] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5]) and "actions" not in agent


def test_continuous_sacs_target_uses_the_sampled_next_actions_log_probability() -> None:
    """One transition by hand: bounds [0, 2] (so the squashing's scale is 1), twin Q-networks set to Q_i(s, a) =
    c_i + k_i a, alpha 0.5, gamma 0.9. Haarnoja et al.'s target is y = r + gamma (min_i Q'_i(s', a') - alpha log
    pi(a'|s')) with a' drawn from the policy at s' and log pi(a'|s') its density, the Normal's at u = atanh(a' - 1)
    less log(1 - tanh(u)^2); the Q loss is sum_i (Q_i(s, a) - y)^2."""
    from pytest_marl_algorithms.sac import SACConfig, continuous_sac

    torch.manual_seed(0)
    group = Group("agent", 1, 2, 0, (0.0,), (2.0,))
    actor, loss = continuous_sac(group, SACConfig(hidden_sizes=(4,), alpha_init=0.5), ObservationFeatures(2))
    loss.make_value_estimator(gamma=0.9)
    c, k = torch.tensor([1.0, 0.5]), torch.tensor([1.0, 2.0])
    with torch.no_grad():
        for params in (loss.qvalue_network_params, loss.target_qvalue_network_params):
            first = params["module", "network", "0", "weight"]
            first.zero_()
            first[:, 0, 2] = 1.0  # hidden unit 0 = relu(action): the inputs are the 2 observation entries, the action
            params["module", "network", "0", "bias"].zero_()
            last = params["module", "network", "2", "weight"]
            last.zero_()
            last[:, 0, 0] = k
            params["module", "network", "2", "bias"].copy_(c.unsqueeze(-1))
    observation, following, action, reward = [[[0.3, -0.2]]], [[[0.1, 0.4]]], 1.2, 2.0
    false = torch.tensor([[[False]]])
    batch = TensorDict(
        {
            ("agent", "observation"): torch.tensor(observation),
            ("agent", "action"): torch.tensor([[[action]]]),
            ("next", "agent", "observation"): torch.tensor(following),
            ("next", "agent", "reward"): torch.tensor([[[reward]]]),
            ("next", "agent", "done"): false,
            ("next", "agent", "terminated"): false,
        },
        batch_size=[1],
    )
    torch.manual_seed(5)
    loss_qvalue = float(loss(batch.clone())["loss_qvalue"])

    torch.manual_seed(5)  # the same draw of a' that the loss made
    with torch.no_grad():
        at_next = TensorDict({("agent", "observation"): torch.tensor(following)}, batch_size=[1])
        next_action = actor.get_dist(at_next).rsample()
        parameters = actor.module[0](at_next)
        mu, sigma = parameters["agent", "loc"], parameters["agent", "scale"]
    squashed = next_action - 1.0  # tanh(u), as the bounds [0, 2] have the scale 1
    u = torch.atanh(squashed)
    log_pi = float(-0.5 * ((u - mu) / sigma) ** 2 - sigma.log() - 0.5 * math.log(2 * math.pi) - (1 - squashed**2).log())
    a_next = float(next_action)
    assert 0.0 < a_next < 2.0
    soft_value = min(1.0 + 1.0 * a_next, 0.5 + 2.0 * a_next) - 0.5 * log_pi
    target = reward + 0.9 * soft_value
    q = [1.0 + 1.0 * action, 0.5 + 2.0 * action]
    assert loss_qvalue == pytest.approx(sum((qi - target) ** 2 for qi in q), rel=1e-5)
    # and not a target without the entropy term, nor one with the log-probability of the policy's mean action
    without = reward + 0.9 * min(1.0 + a_next, 0.5 + 2.0 * a_next)
    assert loss_qvalue != pytest.approx(sum((qi - without) ** 2 for qi in q), rel=1e-3)
    at_mean = float(-sigma.log() - 0.5 * math.log(2 * math.pi) - (1 - torch.tanh(mu) ** 2).log())
    with_mean = reward + 0.9 * (min(1.0 + a_next, 0.5 + 2.0 * a_next) - 0.5 * at_mean)
    assert loss_qvalue != pytest.approx(sum((qi - with_mean) ** 2 for qi in q), rel=1e-3)


def test_continuous_sac_learns_its_temperature_towards_minus_the_actions_entries() -> None:
    from pytest_marl_algorithms.sac import SACConfig, continuous_sac

    group = Group("agent", 3, 18, 0, (0.0,) * 5, (1.0,) * 5)
    _, loss = continuous_sac(group, SACConfig(), ObservationFeatures(18))
    assert loss.target_entropy == -5.0 and loss.log_alpha.requires_grad
    _, tuned = continuous_sac(group, SACConfig(continuous_target_entropy=-2.5), ObservationFeatures(18))
    assert tuned.target_entropy == -2.5


def test_ppos_memory_on_continuous_actions_is_one_sentence() -> None:
    from pytest_marl_algorithms.ppo import PPO

    with pytest.raises(ValueError) as info:
        PPO(get_scenario(SCENARIO, **SHORT), {"recurrent_size": 8, "num_envs": 2}, seed=0)
    assert str(info.value) == (
        "ppo: recurrent_size=8 gives a categorical actor memory, but group 'agent' of "
        "'example-mpe-spread-continuous-v0' acts in continuous actions; use recurrent_size=0 there"
    )
