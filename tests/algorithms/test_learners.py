"""PPO (and its recurrent option), DQN with Ape-X and its variants (dqn_vdn, dqn_qmix, dqn_recurrent): interface,
heterogeneity, determinism, and that they learn."""

from __future__ import annotations

import optuna
import pytest
import torch
from pytest_marl_algorithms.dqn import DQN as ApeXDQN
from pytest_marl_algorithms.dqn_mixing import QMIX as MixingQMIX
from pytest_marl_algorithms.dqn_mixing import VDN as MixingVDN
from pytest_marl_algorithms.dqn_recurrent import RecurrentDQN as MemoryDQN
from pytest_marl_algorithms.ppo import PPO
from pytest_marl_algorithms.ppo_search import SearchPPO
from pytest_marl_algorithms.random_policy import RandomAlgorithm

from pytest_marl import get_scenario
from pytest_marl.api import Algorithm, TrainingRun
from pytest_marl.evaluation import evaluate
from pytest_marl.learn import EPSILON, ApeXActors, apex_epsilons
from pytest_marl.learn.networks import replayed_memories

SMALL = {"grid_width": 6, "grid_height": 6, "episode_length": 20}
CORRIDOR = {
    "grid_width": 4,
    "grid_height": 1,
    "episode_length": 10,
    "lr_footprint": (1, 1),
    "lr_start": (0, 0),
    "hr_start": (0, 0),
}
"""Target somewhere to the right of both agents: "always right" is optimal, a reactive greedy policy can find it."""


def DQN(scenario, hyperparameters, seed):
    """DQN with Ape-X in its one-process form (``actor_processes = 0``), which replays exactly under a seed: the
    registered default runs its actors in processes of their own (tests/algorithms/test_asynchronous.py)."""
    return ApeXDQN(scenario, {"actor_processes": 0, **hyperparameters}, seed)


DQN.suggest = ApeXDQN.suggest


def RecurrentPPO(scenario, hyperparameters, seed):  # named like the learner classes it stands beside
    """PPO with its recurrent option (a GRU actor)."""
    return PPO(scenario, {"recurrent_size": 16, **hyperparameters}, seed)


def VDN(scenario, hyperparameters, seed):
    """``dqn_vdn`` (value decomposition) with its actors in one process."""
    return MixingVDN(scenario, {"actor_processes": 0, **hyperparameters}, seed)


def QMIX(scenario, hyperparameters, seed):
    """``dqn_qmix`` (QMIX's mixing network) with its actors in one process."""
    return MixingQMIX(scenario, {"actor_processes": 0, **hyperparameters}, seed)


def RecurrentDQN(scenario, hyperparameters, seed):
    """``dqn_recurrent`` (GRU memories before the Q-heads, replayed sequences), small: 16 units, 8-step sequences."""
    return MemoryDQN(scenario, {"recurrent_size": 16, "sequence_length": 8, **hyperparameters}, seed)


def NoveltyPPO(scenario, hyperparameters, seed):
    """PPO trained on the scenario's reward plus the episodic novelty bonus."""
    return PPO(scenario, {"novelty_bonus": 0.5, **hyperparameters}, seed)


def NoveltyDQN(scenario, hyperparameters, seed):
    """DQN trained on the scenario's reward plus the episodic novelty bonus (an option, off by default)."""
    return DQN(scenario, {"novelty_bonus": 1.0, **hyperparameters}, seed)


RecurrentPPO.suggest = NoveltyPPO.suggest = PPO.suggest
VDN.suggest = QMIX.suggest = RecurrentDQN.suggest = NoveltyDQN.suggest = DQN.suggest
LEARNERS = [PPO, RecurrentPPO, NoveltyPPO, SearchPPO, DQN, VDN, QMIX, RecurrentDQN, NoveltyDQN]
GROUPS = ("lr", "hr")


def small() -> object:
    return get_scenario("sar-v0", **SMALL)


def driven_groups(policy, scenario) -> dict[str, set[str]]:
    """For each weight of the policy (its ``state_dict``), the agent types whose actions change when that weight
    alone is scrambled: the policy's public surface says which network drives which type. A stochastic policy (PPO
    samples its actions) draws from the same seed every time, so only a changed weight changes its actions."""

    def act() -> dict[str, torch.Tensor]:
        policy.reset(256)  # a policy may count the steps since reset (the elapsed-time feature)
        with torch.random.fork_rng():
            torch.manual_seed(0)
            return policy.act(observations)

    generator = torch.Generator().manual_seed(0)
    reset = scenario.make_batched_env(256).reset()
    observations = {group: torch.rand(reset[group, "observation"].shape, generator=generator) for group in GROUPS}
    policy.reset(256)
    before = act()
    weights = {name: value.clone() for name, value in policy.state_dict().items()}
    driven = {}
    for name, value in weights.items():
        if value.is_floating_point():
            policy.load_state_dict({**weights, name: 3 * torch.randn(value.shape, generator=generator)})
            after = act()
            driven[name] = {group for group in GROUPS if not torch.equal(before[group], after[group])}
    policy.load_state_dict(weights)
    return driven


@pytest.mark.parametrize("factory", LEARNERS)
def test_one_network_per_agent_type(factory) -> None:
    algorithm = factory(small(), {}, seed=0)
    assert isinstance(algorithm, Algorithm)
    driven = driven_groups(algorithm.policy(), small())
    # no weight moves both types' actions (no shared network), and each type has weights of its own
    assert all(len(groups) <= 1 for groups in driven.values()), driven
    by_group = {group: [name for name, groups in driven.items() if group in groups] for group in GROUPS}
    assert all(by_group.values()), by_group


@pytest.mark.parametrize("factory", LEARNERS)
def test_suggestions_build(factory) -> None:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(5):
        factory(small(), factory.suggest(study.ask()), seed=0)


@pytest.mark.parametrize("factory", LEARNERS)
def test_unknown_hyperparameter_is_named(factory) -> None:
    with pytest.raises(ValueError, match="unknown hyperparameter\\(s\\) lr_typo"):
        factory(small(), {"lr_typo": 1.0}, seed=0)


@pytest.mark.parametrize("factory", LEARNERS)
def test_same_seed_same_training(factory) -> None:
    results = []
    for _ in range(2):
        algorithm = factory(small(), {}, seed=3)
        run = TrainingRun(steps=3000, seed=3)
        algorithm.train(run)
        results.append(evaluate(algorithm.policy(), small(), 50, seed=1))
        assert run.steps_done >= 3000 and run.episodes_done > 0
    assert results[0] == results[1]


# ppo and dqn themselves: tests/algorithms/test_contract.py::test_stops_when_pruned (every registered learner).
# VDN and QMIX train in DQN's loop; the recurrent options collect and update in their own.
@pytest.mark.parametrize("factory", [RecurrentPPO, RecurrentDQN])
def test_training_stops_when_pruned(factory) -> None:
    algorithm = factory(small(), {}, seed=0)
    run = TrainingRun(steps=100_000, seed=0, on_checkpoint=lambda position, policy: True)
    algorithm.train(run)
    assert run.pruned and run.steps_done < 50_000  # stopped at the first checkpoint, a quarter of the budget


@pytest.mark.parametrize(
    ("factory", "params", "hyperparameters", "episodes"),
    [
        # (ppo itself: the suite's sar-v0-ppo-defaults case at ci gates it over 5 training seeds beside random)
        pytest.param(
            RecurrentPPO, SMALL, {"learning_rate": 1e-3, "num_envs": 64}, 4000, marks=pytest.mark.slow(seconds=35)
        ),
        pytest.param(SearchPPO, SMALL, {"num_envs": 64}, 1500, marks=pytest.mark.slow(seconds=15)),
        # A greedy Q-policy without memory loops on an open grid (see README, "Results"); a corridor it can solve.
        (DQN, CORRIDOR, {"learning_starts": 200, "epsilon_timesteps": 2000}, 600),
        (VDN, CORRIDOR, {"learning_starts": 200, "epsilon_timesteps": 2000}, 600),
        (QMIX, CORRIDOR, {"learning_starts": 200, "epsilon_timesteps": 2000}, 600),
        (RecurrentDQN, CORRIDOR, {"learning_starts": 200, "epsilon_timesteps": 2000}, 600),
    ],
)
def test_learns_to_beat_random(factory, params, hyperparameters, episodes) -> None:
    scenario = get_scenario("sar-v0", **params)
    algorithm = factory(scenario, hyperparameters, seed=0)
    algorithm.train(TrainingRun(episodes=episodes, seed=0))
    learned = evaluate(algorithm.policy(), scenario, 400, seed=11).summary()
    random = evaluate(RandomAlgorithm(scenario, {}, 0).policy(), scenario, 400, seed=11).summary()
    gap = learned["mean_episode_reward"] - random["mean_episode_reward"]
    se = (learned["mean_episode_reward_se"] ** 2 + random["mean_episode_reward_se"] ** 2) ** 0.5
    assert gap > 4 * se, (learned, random)


def test_dqn_replays_the_novelty_bonus_and_not_the_coverage_it_was_counted_from() -> None:
    """With 1-step returns every stored reward is the scenario's (a multiple of 0.25 on sar-v0) plus 0.1 where the
    agent entered a cell new to its episode; the coverage memory the bonus is counted from is not replayed, because
    the Q-networks do not read it."""
    algorithm = DQN(small(), {"novelty_bonus": 0.1, "n_steps": 1, "learning_starts": 10_000}, seed=0)
    algorithm.train(TrainingRun(steps=3000, seed=0))
    stored = algorithm.buffer[: len(algorithm.buffer)]
    assert not any("coverage" in str(key) for key in stored.keys(True, True))
    for group in GROUPS:
        reward = stored.get(("next", group, "reward"))
        bonus = torch.remainder(reward, 0.25)
        assert torch.all(torch.isclose(bonus, torch.tensor(0.0), atol=1e-5) | torch.isclose(bonus, torch.tensor(0.1)))
        assert 0.05 < torch.isclose(bonus, torch.tensor(0.1)).float().mean() < 0.95


def test_dqn_stores_whole_n_step_transitions_across_its_batches() -> None:
    """With 3-step returns and 4 steps per batch, every stored transition whose episode did not end within 3 steps
    bootstraps after 3 (returns cut at each batch's end gave 3, 3, 2, 1: 2.25 on average)."""
    algorithm = DQN(get_scenario("sar-v0"), {"n_steps": 3, "steps_per_batch": 4, "learning_starts": 10**6}, seed=0)
    algorithm.train(TrainingRun(steps=256 * 4 * 6, seed=0))
    stored = algorithm.buffer[: len(algorithm.buffer)]
    steps = stored.get(("lr", "steps_to_next_obs")).flatten()
    ended = stored.get(("next", "done")).flatten()  # the n-step transition's last step ended its episode
    assert len(algorithm.buffer) == 256 * 4 * 6 - 256 * 2  # the last 2 steps of every env wait for the next batch
    assert torch.all(steps[~ended] == 3)
    assert 2.9 < steps.float().mean() <= 3


def test_dqn_learns_from_the_first_batches_shorter_than_its_n_steps() -> None:
    """Two steps per batch with 3-step returns and an early learning start: the first batch completes no transition,
    and learning waits for the buffer instead of sampling an empty one."""
    algorithm = DQN(small(), {"steps_per_batch": 2, "n_steps": 3, "learning_starts": 1, "envs_per_actor": 4}, seed=0)
    run = TrainingRun(steps=400, seed=0)
    algorithm.train(run)
    assert run.steps_done >= 400 and len(algorithm.buffer) > 0


@pytest.mark.parametrize("processes", [0, 2], ids=["one-process", "apex-actors"])
def test_epsilon_ends_annealed_at_the_paper_budget(processes: int) -> None:
    """At ``paper``'s 200 episodes (no step budget, about 14,000 to 18,000 steps of sar-v0), an epsilon draw of 50,000
    time-steps is capped at half the run's length (200 x L_e = 14,000 steps): the last transitions were collected
    with every actor's final Ape-X epsilon, not at almost random (0.64 before the cap covered episode budgets)."""
    algorithm = ApeXDQN(get_scenario("sar-v0"), {"epsilon_timesteps": 50_000, "actor_processes": processes}, seed=0)
    algorithm.train(TrainingRun(episodes=200, seed=0))
    latest = algorithm.buffer[len(algorithm.buffer) - 64 :].get(EPSILON).flatten()
    final = apex_epsilons(algorithm.actors).unique()
    assert torch.allclose(latest.unsqueeze(-1).sub(final).abs().amin(-1), torch.zeros(()), atol=1e-6)


def test_apex_epsilons_follow_the_paper_formula() -> None:
    epsilons = apex_epsilons(ApeXActors(count=4, envs_per_actor=2, epsilon=0.4, alpha=7.0))
    expected = [0.4 ** (1 + 7.0 * i / 3) for i in range(4)]
    assert epsilons.tolist() == pytest.approx([e for e in expected for _ in range(2)])


def test_dqn_names_an_unknown_loss_function() -> None:
    with pytest.raises(ValueError, match=r"^dqn: loss_function must be 'l2', 'smooth_l1' or 'l1' \(got 'huber'\)$"):
        DQN(small(), {"loss_function": "huber"}, seed=0)


@pytest.mark.parametrize(
    ("moved", "variant", "kind"),
    [
        ({"value_mixing": "vdn", "mixing_embed_dim": 8}, "dqn_vdn", MixingVDN),
        ({"value_mixing": "qmix", "mixing_embed_dim": 8}, "dqn_qmix", MixingQMIX),
        ({"recurrent_size": 8, "sequence_length": 4}, "dqn_recurrent", MemoryDQN),
        ({"value_mixing": "none", "sequence_length": 4}, "dqn", ApeXDQN),
    ],
)
def test_dqns_moved_options_build_the_variant_they_became_with_a_warning(moved, variant, kind) -> None:
    """Until 0.3.0, ``dqn``'s options that are variants now (``value_mixing``, ``recurrent_size``) build that
    variant, with the same weights as the variant built by its own name, and a warning naming what to write."""
    with pytest.warns(
        DeprecationWarning, match=r"^dqn: .* deprecated since 0\.1\.0 and will be removed in 0\.3\.0: "
    ) as record:
        built = ApeXDQN(small(), {"actor_processes": 0, **moved}, seed=0)
    assert len(record) == 1 and f"this run is {variant}" in str(record[0].message)
    assert type(built) is kind and built.name == variant
    taken = {key: value for key, value in moved.items() if hasattr(built.config, key)}
    assert {key: getattr(built.config, key) for key in taken} == taken
    direct = kind(small(), {"actor_processes": 0, **taken}, seed=0)
    for ours, theirs in zip(built.parameters, direct.parameters, strict=True):
        torch.testing.assert_close(ours, theirs)


def test_dqns_moved_options_name_an_unknown_mixing_and_a_combination_that_never_was() -> None:
    with pytest.raises(ValueError, match=r"^dqn: value_mixing must be 'none', 'vdn' or 'qmix' \(got 'sum'\)$"):
        DQN(small(), {"value_mixing": "sum"}, seed=0)
    with pytest.raises(ValueError, match=r"^dqn: recurrent_size and value_mixing = 'vdn' do not combine"):
        DQN(small(), {"value_mixing": "vdn", "recurrent_size": 8}, seed=0)


def test_vdn_regresses_the_sum_of_the_uavs_values_on_the_team_reward() -> None:
    """The team value that VDN's loss fits is the sum of every UAV's Q-value of its own action, and its target is
    the team's n-step return plus gamma ** steps times the sum of the UAVs' greedy next values."""
    algorithm = VDN(small(), {"learning_starts": 10**9, "n_steps": 1, "double_dqn": False}, seed=0)
    algorithm.train(TrainingRun(steps=2000, seed=0))  # fills the buffer, learns nothing
    (loss,) = algorithm.losses
    sample = algorithm.buffer.sample()
    with torch.no_grad():
        td_error = loss(sample.clone())["loss"]  # squared error, averaged over the sample
        chosen, greedy_next = [], []
        for actor, group in zip(algorithm.q_actors, algorithm.groups, strict=True):
            values = actor(sample.clone()).get((group.name, "action_value"))
            action = sample.get((group.name, "action")).unsqueeze(-1)
            chosen.append(values.gather(-1, action).sum((-2, -1)))
            greedy_next.append(actor(sample.get("next").clone()).get((group.name, "action_value")).amax(-1).sum(-1))
    reward = sample.get(("next", "reward")).squeeze(-1)
    alive = (~sample.get(("next", "terminated"))).squeeze(-1).float()
    gamma = algorithm.config.gamma
    target = reward + gamma * alive * (greedy_next[0] + greedy_next[1])  # the target net equals the online one
    assert td_error.item() == pytest.approx(((chosen[0] + chosen[1] - target) ** 2).mean().item(), rel=1e-4)


def test_recurrent_dqn_next_memories_continue_the_unrolled_sequences() -> None:
    """With 1-step returns, the memory written for a transition's next observation (one GRU step from the
    transition's memory) is the memory the unroll reaches at the sequence's next step, wherever the episode goes on;
    the replay holds whole sequences."""
    algorithm = RecurrentDQN(small(), {"learning_starts": 10**9, "n_steps": 1, "batch_size": 64}, seed=0)
    run = TrainingRun(steps=2000, seed=0)
    algorithm.train(run)
    sample = algorithm.buffer.sample()
    assert sample.shape == (64 // 8, 8)
    replayed_memories(sample, algorithm.groups, memories=algorithm.memories, inputs=algorithm.memory_inputs)
    continues = ~sample.get(("next", "done")).reshape(sample.shape)[:, :-1]
    for group in algorithm.groups:
        unrolled = sample.get((group.name, "memory"))
        following = sample.get(("next", group.name, "memory"))
        assert unrolled.requires_grad and not following.requires_grad
        torch.testing.assert_close(following[:, :-1][continues], unrolled[:, 1:][continues].detach())
        assert not torch.allclose(unrolled[:, 1:], unrolled[:, :-1])  # the memory moves from step to step


def test_recurrent_dqn_keeps_the_replay_ratio() -> None:
    steps = {}
    for factory in (DQN, RecurrentDQN):
        algorithm = factory(small(), {"learning_starts": 0, "envs_per_actor": 16}, seed=0)
        run = TrainingRun(steps=4096, seed=0)
        algorithm.train(run)
        steps[factory.__name__] = (int(algorithm.optimizer.state[algorithm.parameters[0]]["step"]), run.steps_done)
    (memoryless, frames), (recurrent, recurrent_frames) = steps["DQN"], steps["RecurrentDQN"]
    assert memoryless / frames == pytest.approx(recurrent / recurrent_frames)


def test_recurrent_dqn_names_what_it_cannot_do() -> None:
    with pytest.raises(ValueError, match=r"^dqn_recurrent: actor_processes must be 0, recurrent_size and "):
        RecurrentDQN(small(), {"actor_processes": 2}, seed=0)
    with pytest.raises(ValueError, match=r"\(got 0, 0 and 8\)$"):
        RecurrentDQN(small(), {"recurrent_size": 0}, seed=0)


def test_dqn_hands_over_the_best_late_checkpoint_on_held_out_episodes() -> None:
    """Selection evaluates without disturbing training (its last checkpoint scores what the same run without
    selection ends with), keeps the best of its checkpoints, and the policy handed over is that one."""
    from pytest_marl.core.case import stable_seed

    selecting = DQN(small(), {"select_checkpoints": 4, "select_episodes": 100, "select_window": 0.75}, seed=2)
    plain = DQN(small(), {}, seed=2)
    for algorithm in (selecting, plain):
        algorithm.train(TrainingRun(steps=20_000, seed=2))
    held_out = stable_seed(2, "checkpoint selection")
    history = selecting.selection.history
    assert len(history) == 4 and history[0]["steps"] < history[-1]["steps"] == 20_480
    assert history[0]["steps"] >= 0.25 * 20_000
    final = evaluate(plain.policy(), small(), 100, seed=held_out).summary()["mean_episode_length"]
    assert history[-1]["length"] == final
    chosen = evaluate(selecting.policy(), small(), 100, seed=held_out).summary()["mean_episode_length"]
    assert chosen == min(point["length"] for point in history) == history[selecting.selection.chosen]["length"]
    assert 4 * 100 <= selecting.selection.steps <= 4 * 100 * SMALL["episode_length"]


def test_dqn_names_a_bad_checkpoint_selection() -> None:
    with pytest.raises(ValueError, match=r"^dqn: select_checkpoints must be >= 0, select_episodes >= 1 and "):
        DQN(small(), {"select_checkpoints": 2, "select_window": 0}, seed=0)


def test_recurrent_dqn_hands_over_a_policy_that_carries_its_memory_from_the_first_step() -> None:
    """The policy is built with the memories' size (not given it afterwards), so its state is there before any
    ``reset``: it acts on a single environment straight away, and its state moves."""
    policy = RecurrentDQN(small(), {"envs_per_actor": 4}, seed=0).policy()
    td = small().make_batched_env(num_envs=1).reset()
    before = {key: value.clone() for key, value in policy.state.items()}
    actions = policy.act({g: td.get((g, "observation")) for g in GROUPS})
    assert set(actions) == set(GROUPS) and set(before) == {f"{g}_recurrent_state" for g in GROUPS}
    assert any(not torch.equal(before[key], policy.state[key]) for key in before)
