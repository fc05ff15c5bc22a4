"""Learner building blocks: the proportional prioritized sampler, n-step returns, budgets, the recurrent actor."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from pytest_marl.learn import ModulePolicy, ProportionalPrioritizedSampler


def buffer(alpha: float = 1.0, beta: float = 1.0) -> TensorDictReplayBuffer:
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100),
        sampler=ProportionalPrioritizedSampler(100, alpha=alpha, beta=beta),
        batch_size=20000,
        priority_key="td_error",
        generator=torch.Generator().manual_seed(0),
    )
    rb.extend(TensorDict({"x": torch.arange(4.0)}, batch_size=[4]))
    return rb


def test_new_transitions_are_sampled_uniformly() -> None:
    counts = torch.bincount(buffer().sample()["x"].long(), minlength=4).float() / 20000
    assert torch.allclose(counts, torch.full((4,), 0.25), atol=0.02)


def test_sampling_is_proportional_to_priority_and_weighted() -> None:
    rb = buffer()
    rb.update_priority(torch.arange(4), torch.tensor([1.0, 1.0, 1.0, 7.0]))
    sample = rb.sample()
    share = (sample["x"] == 3).double().mean()
    assert abs(share - 0.7) < 0.02
    weights = sample["priority_weight"]
    assert torch.allclose(weights[sample["x"] == 3], torch.tensor(1 / 7.0), atol=1e-4)
    assert torch.allclose(weights[sample["x"] == 0], torch.tensor(1.0), atol=1e-6)


def test_update_through_the_buffer_with_sampled_indices() -> None:
    # What DQN does; torchrl's update_tensordict_priority would silently skip a sampler of another class.
    rb = buffer(alpha=0.5)
    sample = rb.sample()
    rb.update_priority(sample.get("index"), torch.full(sample.shape, 16.0))
    assert rb._sampler.max_priority >= 16.0
    assert torch.allclose(rb._sampler.priorities[sample.get("index")], torch.tensor(4.0, dtype=torch.float64))


def test_n_step_returns_stop_at_episode_and_batch_ends() -> None:
    from pytest_marl.core.groups import Group
    from pytest_marl.learn import n_step_returns

    # one env, 5 steps, rewards 1, 2, 3, 4, 5 and the episode ends after step 2 (index 1)
    reward = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0]).view(1, 5, 1, 1)
    done = torch.tensor([False, True, False, False, False]).view(1, 5, 1)
    observation = torch.arange(5.0).view(1, 5, 1, 1)
    batch = TensorDict(
        {
            ("g", "observation"): observation,
            ("next", "g", "reward"): reward,
            ("next", "g", "observation"): observation + 1,
            ("next", "done"): done,
        },
        batch_size=[1, 5],
    )
    out = n_step_returns(batch, [Group("g", 1, 1, 4)], n=3, gamma=0.5)
    assert out.get(("next", "g", "reward")).flatten().tolist() == [
        1 + 0.5 * 2,
        2,
        3 + 0.5 * 4 + 0.25 * 5,
        4 + 0.5 * 5,
        5,
    ]
    assert out.get(("g", "steps_to_next_obs")).flatten().tolist() == [2, 1, 3, 2, 1]
    # the bootstrap observation is the one m steps later, and done comes along with it
    assert out.get(("next", "g", "observation")).flatten().tolist() == [2, 2, 5, 5, 5]
    assert out.get(("next", "done")).flatten().tolist() == [True, True, False, False, False]


def _rewards_batch(first: int, steps: int, actor: int = 0, done_at: int | None = None) -> TensorDict:
    """One env, ``steps`` steps with rewards first, first + 1, ...; observation = the step's index."""
    index = torch.arange(first, first + steps, dtype=torch.float32)
    done = torch.zeros(1, steps, 1, dtype=torch.bool)
    if done_at is not None:
        done[0, done_at - first] = True
    return TensorDict(
        {
            ("g", "observation"): index.view(1, steps, 1, 1),
            ("next", "g", "reward"): index.view(1, steps, 1, 1) + 1,
            ("next", "g", "observation"): index.view(1, steps, 1, 1) + 1,
            ("next", "done"): done,
            "actor": torch.full((1, steps, 1), actor),
        },
        batch_size=[1, steps],
    )


def test_n_step_returns_carry_across_batch_boundaries() -> None:
    """Every transition gets its n steps unless its episode ended: a batch's last n - 1 steps wait for the next
    batch of the same actor (the defect it pins: returns cut at every batch end gave 3, 3, 2, 1 steps)."""
    from pytest_marl.core.groups import Group
    from pytest_marl.learn import NStepReturns

    n_step = NStepReturns([Group("g", 1, 1, 4)], n=3, gamma=0.5)
    first = n_step(_rewards_batch(0, 4))  # steps 0 .. 3: 0 and 1 complete, 2 and 3 wait
    assert first.get(("g", "observation")).flatten().tolist() == [0, 1]
    second = n_step(_rewards_batch(4, 4))  # steps 4 .. 7: emits 2 .. 5
    assert second.get(("g", "observation")).flatten().tolist() == [2, 3, 4, 5]
    for out in (first, second):
        assert out.get(("g", "steps_to_next_obs")).flatten().tolist() == [3] * out.shape[1]
    # reward r_t = t + 1: step 3's return is 4 + 0.5 * 5 + 0.25 * 6, across the boundary; it bootstraps after step 5
    assert second.get(("next", "g", "reward")).flatten()[1].item() == pytest.approx(4 + 0.5 * 5 + 0.25 * 6)
    assert second.get(("next", "g", "observation")).flatten().tolist() == [5, 6, 7, 8]
    # an episode's end still stops a return: done after step 9 (in the next batch) cuts steps 8 and 9
    third = n_step(_rewards_batch(8, 4, done_at=9))
    assert third.get(("g", "steps_to_next_obs")).flatten().tolist() == [3, 3, 2, 1]


def test_n_step_returns_wait_for_batches_shorter_than_n() -> None:
    from pytest_marl.core.groups import Group
    from pytest_marl.learn import NStepReturns

    n_step = NStepReturns([Group("g", 1, 1, 4)], n=3, gamma=1.0)
    assert n_step(_rewards_batch(0, 2)) is None  # 2 steps of a 3-step return: nothing complete yet
    out = n_step(_rewards_batch(2, 2))
    assert out.get(("g", "observation")).flatten().tolist() == [0, 1]
    assert out.get(("next", "g", "reward")).flatten().tolist() == [1 + 2 + 3, 2 + 3 + 4]


def test_n_step_returns_keep_each_actors_batches_apart() -> None:
    from pytest_marl.core.groups import Group
    from pytest_marl.learn import NStepReturns

    n_step = NStepReturns([Group("g", 1, 1, 4)], n=2, gamma=1.0)
    n_step(_rewards_batch(0, 3, actor=0), actor=0)
    n_step(_rewards_batch(100, 3, actor=1), actor=1)  # another actor's environments: not step 3 of actor 0's
    out = n_step(_rewards_batch(3, 3, actor=0), actor=0)
    assert out.get(("g", "observation")).flatten().tolist() == [2, 3, 4]
    assert out.get(("next", "g", "reward")).flatten().tolist() == [3 + 4, 4 + 5, 5 + 6]


def test_annealing_is_capped_by_the_runs_length_at_every_budget() -> None:
    from pytest_marl.api import TrainingRun
    from pytest_marl.learn import annealing_frames

    assert annealing_frames(50_000, TrainingRun(steps=20_000), 70) == 10_000
    assert annealing_frames(50_000, TrainingRun(episodes=200), 70) == 7_000  # paper: 200 episodes of at most 70 steps
    assert annealing_frames(5_000, TrainingRun(episodes=200), 70) == 5_000
    assert annealing_frames(50_000, TrainingRun(episodes=200, steps=4_000), 70) == 2_000
    assert annealing_frames(50_000, TrainingRun(episodes=200), None) == 50_000  # no limit declared: nothing to cap by


def test_a_training_run_counts_steps_and_checkpoints_at_the_budget_fractions() -> None:
    from pytest_marl.api import TrainingRun

    seen = []
    run = TrainingRun(steps=1000, seed=0, on_checkpoint=lambda position, policy: seen.append(position) or False)
    stops = [run.collected(None, steps=100, episodes=1) for _ in range(10)]
    assert seen == [300, 500, 800]  # the first batch at or past 250, 500 and 750 steps
    assert stops == [False] * 9 + [True]
    assert (run.steps_done, run.episodes_done) == (1000, 10)
    # steps and episodes: whichever is reached first ends the run
    both = TrainingRun(steps=1000, episodes=3, seed=0)
    assert [both.collected(None, steps=100, episodes=1) for _ in range(3)] == [False, False, True]


def test_project_budgets_take_smoke_for_what_they_leave_out() -> None:
    import pytest

    from pytest_marl.core.budgets import SMOKE, project_budgets

    budgets = project_budgets({"quick": {"trials": 2}})
    assert budgets["quick"].trials == 2 and budgets["quick"].steps_per_trial == SMOKE.steps_per_trial
    assert {"smoke", "paper", "long", "quick"} <= set(budgets)
    with pytest.raises(ValueError, match=r"\[tool.pytest_marl.budgets.quick\]: unknown field\(s\) trails"):
        project_budgets({"quick": {"trails": 2}})
    with pytest.raises(ValueError, match="trials must be an integer >= 0"):
        project_budgets({"quick": {"trials": -1}})
    assert project_budgets({"quick": {"trials": 0}})["quick"].trials == 0  # no study: the configuration's seeds
    with pytest.raises(ValueError, match=r"with trials = 0 \(no study\) .* give retrain_seeds >= 1"):
        project_budgets({"quick": {"trials": 0, "retrain_seeds": 0}})
    with pytest.raises(ValueError, match=r"thresholds\['sar-v0-\*'\] names unknown metric\(s\) length; thresholds"):
        project_budgets({"quick": {"thresholds": {"sar-v0-*": {"length": "<= 3"}}}})
    with pytest.raises(ValueError, match="scenario_params must be a table of tables"):
        project_budgets({"quick": {"scenario_params": {"sar-v0": 5}}})
    with pytest.raises(ValueError, match="case_minutes must map algorithm names to minutes > 0"):
        project_budgets({"quick": {"case_minutes": {"ppo": 0}}})
    timed = project_budgets({"quick": {"case_minutes": {"ppo": 9.6, "sac": 14}}})["quick"]
    assert timed.line().endswith("; minutes per learner case, measured: ppo 10, sac 14")


def test_the_long_budget_is_the_learning_budget_on_the_paper_grid() -> None:
    """``long``: the paper's 20x20 sar-v0 as registered, a short study per case (trial 0 the defaults), the best
    re-trained on 5 seeds x 1,000 episodes beside random on the same episodes."""
    from pytest_marl.core.budgets import BUDGETS
    from pytest_marl.core.registry import default_registry

    long = BUDGETS["long"]
    spec = default_registry().scenarios["sar-v0"]
    assert long.scenario(spec) is spec  # the paper's grid, not a variation
    assert (long.retrain_seeds, long.eval_episodes, long.reference, long.first_trial_defaults) == (
        5,
        1000,
        "random",
        True,
    )
    assert long.trials >= 2 and long.hpo_methods == ()  # random search and BASHA both
    # each learner threshold lies beyond random's reach: a 5-seed mean of random's (each seed 1,000 episodes, with
    # the SE of random's 1,000-episode baseline) falls below it less than 1% of the time
    import json
    from pathlib import Path

    random = json.loads((Path(__file__).resolve().parents[2] / "baselines" / "sar-v0-random@long.json").read_text())
    mean, se = random["summary"]["mean_episode_length"], random["summary"]["mean_episode_length_se"]
    assert long.thresholds and all(
        float(table["mean_episode_length"].removeprefix("<=")) < mean - 2.326 * se / 5**0.5
        for table in long.thresholds.values()
    )


def test_the_ci_budget_runs_a_small_sar_v0_with_the_learners_configurations() -> None:
    """What CI gates: sar-v0 at 5x5 with 15-step episodes (the other scenarios as registered), no study, the
    ``defaults`` method, the random policy beside every seed, and a threshold for each of the nine learners."""
    from pytest_marl.core.budgets import BUDGETS
    from pytest_marl.core.registry import default_registry

    registry = default_registry()
    ci = BUDGETS["ci"]
    assert ci.scenario(registry.scenarios["sar-v0"]).params == {"grid_width": 5, "grid_height": 5, "episode_length": 15}
    assert ci.scenario(registry.scenarios["example-cartpole-v1"]) is registry.scenarios["example-cartpole-v1"]
    assert (ci.trials, ci.hpo_methods, ci.reference, ci.gate_learners) == (0, ("defaults",), "random", True)
    learners = sorted(name for name, spec in registry.algorithms.items() if spec.learns and spec.variant_of is None)
    assert sorted(ci.hyperparameters) == learners
    assert sorted(key.split("-")[2] for key in ci.thresholds if key.endswith("-defaults")) == learners


def recurrent_setup(num_envs: int = 6):
    from tensordict.nn import TensorDictSequential

    from pytest_marl import get_scenario
    from pytest_marl.learn import (
        ObservationFeatures,
        groups_of,
        recurrent_categorical_actor,
        with_recurrent_state,
        with_step_count,
    )

    scenario = get_scenario("sar-v0", grid_width=6, grid_height=6, episode_length=10)
    env = with_step_count(scenario.make_batched_env(num_envs=num_envs))
    groups = groups_of(env)
    env = with_recurrent_state(env, groups, 8)
    torch.manual_seed(0)
    actors = [
        recurrent_categorical_actor(
            g, hidden_sizes=(16,), features=ObservationFeatures(g.observation_size, 6, 10), recurrent_size=8
        )
        for g in groups
    ]
    return scenario, env, groups, TensorDictSequential(*actors)


def test_a_recurrent_actor_carries_its_state_and_replays_its_batch_as_sequences() -> None:
    """The collector carries each group's state from step to step (zeros on an episode's first step), and the
    sequence mode that PPO trains in recomputes exactly the log-probabilities the actor had when it collected."""
    from torchrl.collectors import Collector

    from pytest_marl.learn import IS_INIT, recurrent_state_key

    _, env, groups, module = recurrent_setup()
    collector = Collector(env, module, frames_per_batch=6 * 25, total_frames=-1, auto_register_policy_transforms=False)
    collector.set_seed(0)
    batch = next(iter(collector))
    collector.shutdown()
    assert batch.shape == (6, 25)
    is_init = batch.get(IS_INIT).squeeze(-1)
    done = batch.get(("next", "done")).squeeze(-1)
    assert is_init[:, 0].all() and torch.equal(is_init[:, 1:], done[:, :-1]) and is_init[:, 1:].any()
    for g in groups:
        state = batch.get(recurrent_state_key(g))
        assert (state[is_init] == 0).all() and (state[~is_init].abs() > 0).all()
        carried = ~is_init[:, 1:]
        assert torch.equal(state[:, 1:][carried], batch.get(("next", recurrent_state_key(g)))[:, :-1][carried])
    replay = batch.select(*batch.keys(True, True)).exclude(*[(g.name, "action_log_prob") for g in groups])
    replay = replay[:, 3:]  # starting mid-episode, from the state stored at the first step
    dists = [actor.get_dist(replay) for actor in module]
    for g, dist in zip(groups, dists):
        expected = batch.get((g.name, "action_log_prob"))[:, 3:]
        assert torch.allclose(dist.log_prob(replay.get((g.name, "action"))), expected, atol=1e-5)


def test_a_recurrent_policy_evaluates_the_same_twice_and_its_memory_matters() -> None:
    from pytest_marl.evaluation import evaluate

    scenario, env, groups, module = recurrent_setup()
    policy = ModulePolicy(module, groups, deterministic=False, recurrent_size=8)
    first, second = (evaluate(policy, scenario, 20, seed=3).summary() for _ in range(2))
    assert first == second

    class Forgetful(ModulePolicy):
        def act(self, observations):
            self.state = {key: torch.zeros_like(value) for key, value in self.state.items()}
            return super().act(observations)

    forgetful = Forgetful(module, groups, deterministic=True, recurrent_size=8)
    remembering = ModulePolicy(module, groups, deterministic=True, recurrent_size=8)
    observations = None
    env.set_seed(0)
    td = env.reset()
    remembering.reset(6), forgetful.reset(6)
    differs = False
    for _ in range(8):
        observations = {g.name: td.get((g.name, "observation")) for g in groups}
        a, b = remembering.act(observations), forgetful.act(observations)
        differs |= any(not torch.equal(a[g.name], b[g.name]) for g in groups)
        for g in groups:
            td.set((g.name, "action"), a[g.name])
        td = env.step(td).get("next")
    assert differs


def test_the_coverage_memory_is_kept_alike_in_training_and_in_evaluation() -> None:
    """The training env's ``CoverageMemory`` (through a collector, with partial resets) and ``ModulePolicy``'s own
    copy of it, fed the same observations, hold the same cells at every step; both clear at an episode's start."""
    from tensordict.nn import TensorDictModule

    from pytest_marl import get_scenario
    from pytest_marl.learn import COVERAGE, coverage_cells, groups_of, training_env

    scenario = get_scenario("sar-v0", grid_width=6, grid_height=6, episode_length=10)
    env = training_env(scenario, 6, step_count=False, coverage_bins=6)
    env.set_seed(0)
    batch = env.rollout(25, break_when_any_done=False)
    groups = groups_of(env)
    done = batch.get(("next", "done")).squeeze(-1)
    assert done[:, :-1].any(), "the rollout must cross an episode's end"
    for g in groups:
        cov = batch.get((g.name, COVERAGE))
        first_cells = coverage_cells(batch.get((g.name, "observation")), 6)
        starts = torch.cat((torch.ones(6, 1, dtype=torch.bool), done[:, :-1]), 1)
        assert torch.equal(cov[starts], first_cells[starts]), "a new episode's memory is its first position only"
        assert cov[~starts].sum() > first_cells[~starts].sum(), "the memory accumulates within an episode"

    seen: list[torch.Tensor] = []

    def act(*coverage: torch.Tensor) -> tuple[torch.Tensor, ...]:
        seen.append(coverage[0].clone())
        return tuple(torch.zeros(c.shape[:-1], dtype=torch.int64) for c in coverage)

    module = TensorDictModule(
        act, in_keys=[(g.name, COVERAGE) for g in groups], out_keys=[(g.name, "action") for g in groups]
    )
    policy = ModulePolicy(module, groups, coverage_bins=6)
    policy.reset(1)
    horizon = int(done[0].nonzero()[0]) + 1  # env 0's first episode
    for t in range(horizon):
        policy.act({g.name: batch.get((g.name, "observation"))[0:1, t] for g in groups})
    expected = batch.get((groups[0].name, COVERAGE))[0, :horizon]
    assert torch.equal(torch.cat(seen), expected)
    policy.reset(1)
    policy.act({g.name: batch.get((g.name, "observation"))[0:1, 0] for g in groups})
    assert torch.equal(seen[-1], expected[:1]), "reset clears the policy's memory"


def test_episodic_novelty_is_one_exactly_where_an_agent_enters_a_cell_new_to_its_episode() -> None:
    """``episodic_novelty`` on a collected rollout (with resets) agrees with a plain count: an agent's step is novel
    when the cell it moves to is not among those it occupied earlier in the same episode, its start cell included."""
    from pytest_marl import get_scenario
    from pytest_marl.learn import episodic_novelty, groups_of, training_env

    scenario = get_scenario("sar-v0", grid_width=5, grid_height=5, episode_length=8)
    env = training_env(scenario, 4, step_count=False, coverage_bins=5)
    env.set_seed(1)
    batch = env.rollout(20, break_when_any_done=False)
    groups = groups_of(env)
    novelty = episodic_novelty(batch, groups, 5)
    done = batch.get(("next", "done")).squeeze(-1)
    assert done[:, :-1].any(), "the rollout must cross an episode's end"
    counted = 0
    for g in groups:
        assert novelty[g.name].shape == batch.get(("next", g.name, "reward")).shape
        xy = (batch.get((g.name, "observation"))[..., :2] * 4).round().long()  # own (x, y) first
        next_xy = (batch.get(("next", g.name, "observation"))[..., :2] * 4).round().long()
        for env_index in range(4):
            for agent in range(g.n_agents):
                visited: set[tuple[int, int]] = set()
                for t in range(20):
                    if t == 0 or done[env_index, t - 1]:
                        visited = {tuple(xy[env_index, t, agent].tolist())}
                    cell = tuple(next_xy[env_index, t, agent].tolist())
                    expected = float(cell not in visited)
                    assert novelty[g.name][env_index, t, agent, 0].item() == expected, (g.name, env_index, t)
                    counted += int(expected)
                    visited.add(cell)
    assert 0 < counted < 2 * 4 * 20, "a random walk both enters new cells and revisits old ones"


def test_novelty_bonus_adds_to_the_training_reward_and_drops_a_memory_nobody_reads() -> None:
    """``with_novelty_bonus`` adds ``bonus * episodic_novelty`` to each group's reward, counted on the learner's own
    coverage grid (``coverage_memory`` cells a side, or ``NOVELTY_BINS``); it drops the coverage memory when the
    learner's input does not read it (``coverage_memory`` 0) and keeps it when it does; a bonus of 0 hands the batch
    back untouched."""
    from pytest_marl import get_scenario
    from pytest_marl.learn import (
        COVERAGE,
        NOVELTY_BINS,
        episodic_novelty,
        groups_of,
        training_env,
        with_novelty_bonus,
    )

    scenario = get_scenario("sar-v0", grid_width=5, grid_height=5, episode_length=8)
    for coverage_memory in (5, 0):
        bins = coverage_memory or NOVELTY_BINS
        env = training_env(scenario, 4, step_count=False, coverage_bins=bins)
        env.set_seed(2)
        batch = env.rollout(12, break_when_any_done=False)
        groups = groups_of(env)
        assert with_novelty_bonus(batch, groups, bonus=0.0, coverage_memory=coverage_memory) is batch
        novelty = episodic_novelty(batch, groups, bins)
        assert 0 < sum(float(n.sum()) for n in novelty.values())
        trained = with_novelty_bonus(batch.clone(), groups, bonus=0.5, coverage_memory=coverage_memory)
        for g in groups:
            expected = batch.get(("next", g.name, "reward")) + 0.5 * novelty[g.name]
            assert torch.equal(trained.get(("next", g.name, "reward")), expected)
            keys = trained.keys(True)
            assert ((g.name, COVERAGE) in keys) == bool(coverage_memory)
            assert (("next", g.name, COVERAGE) in keys) == bool(coverage_memory)


def test_relative_positions_are_each_teammates_offset_and_its_sign() -> None:
    """``ObservationFeatures(relative=True)`` appends, after the other features, every other agent's (dx, dy) from
    the observing agent and their signs; an observation not laid out in (x, y, flag) triples gets one sentence."""
    import pytest

    from pytest_marl.learn import ObservationFeatures

    features = ObservationFeatures(9, bins=0, relative=True)
    observation = torch.tensor([[0.5, 0.5, 0.0, 0.75, 0.25, 1.0, 0.5, 0.5, 0.0]])  # own, then two teammates
    out = features(observation)
    assert features.out_features == out.shape[-1] == 9 + 4 * 2
    assert torch.equal(out[0, :9], observation[0])
    assert torch.equal(out[0, 9:], torch.tensor([0.25, -0.25, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="not a multiple of 3: set relative_positions = False"):
        ObservationFeatures(8, relative=True)


def test_learning_rate_annealing_follows_the_budget_left() -> None:
    from pytest_marl.api import TrainingRun
    from pytest_marl.learn import anneal_learning_rate

    optimizer = torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=1.0)
    run = TrainingRun(steps=1000, episodes=10)
    rates = []
    for steps, episodes in ((0, 0), (250, 1), (500, 8), (1000, 10)):
        run.steps_done, run.episodes_done = steps, episodes
        anneal_learning_rate(optimizer, 3e-4, run)
        rates.append(optimizer.param_groups[0]["lr"])
    # the fraction left of whichever budget is further along (episodes at 8 of 10)
    assert rates == [3e-4, 3e-4 * 0.75, pytest.approx(3e-4 * 0.2), 0.0]


def test_observation_features_read_the_scenarios_bounds_and_episode_limit() -> None:
    """On example-mpe-spread-v0 (unbounded observations, 25-step episodes) the one-hot bins switch themselves off, so
    no entry is clamped (44% of its entries lie outside [0, 1], and were clamped when the bins assumed sar-v0's
    [0, 1]); the elapsed time is over its own max_cycles; sar-v0 keeps its bins over [0, 1] and L_e = 70."""
    pytest.importorskip("mpe2")
    from pytest_marl import get_scenario
    from pytest_marl.core.groups import groups_of
    from pytest_marl.learn import observation_features, observation_layout

    scenario = get_scenario("example-mpe-spread-v0")
    env = scenario.make_batched_env(num_envs=8)
    layout = observation_layout(scenario, env)
    assert layout.episode_limit == 25
    observations = [env.reset()]
    for _ in range(10):
        observations.append(env.rand_step(observations[-1].clone())["next"])
    for group in groups_of(env):
        features = observation_features(layout, group, bins=20, time_feature=True)
        assert features.time_horizon == 25
        x = torch.cat([o.get((group.name, "observation")) for o in observations])
        assert (x.abs() > 1).any(), "the test needs entries outside [0, 1]"
        assert features.bins == 0 or bool(
            ((x - features.low) / features.scale).clamp(0, 1).eq((x - features.low) / features.scale).all()
        )
    sar = get_scenario("sar-v0")
    sar_env = sar.make_batched_env(num_envs=2)
    sar_layout = observation_layout(sar, sar_env)
    assert sar_layout.episode_limit == 70
    for group in groups_of(sar_env):
        features = observation_features(sar_layout, group, bins=20, time_feature=True)
        assert (features.bins, features.time_horizon) == (20, 70)
        assert torch.equal(features.low, torch.zeros(group.observation_size))


def test_binned_features_scale_each_entry_by_its_bounds() -> None:
    from pytest_marl.learn import ObservationFeatures

    features = ObservationFeatures(2, bins=5, low=torch.tensor([-1.0, 0.0]), high=torch.tensor([3.0, 1.0]))
    one_hot = features(torch.tensor([[3.0, 0.0], [-1.0, 0.5], [1.0, 1.0]])).view(3, 2, 5)
    assert one_hot.argmax(-1).tolist() == [[4, 0], [0, 2], [2, 4]]


def test_the_coverage_features_refuse_a_scenario_that_does_not_declare_sar_v0s_layout() -> None:
    """example-mpe-spread-v0's 18 observation entries divide by 3, but they are not (x, y, flag) triples: the
    coverage memory and the novelty bonus, which read them so, stop with the options to set instead of learning from
    a misread grid; sar-v0 declares its layout (tag ``positions``)."""
    pytest.importorskip("mpe2")
    from pytest_marl_algorithms.ppo import PPO

    from pytest_marl import get_scenario
    from pytest_marl.learn import POSITIONS_TAG, training_env

    spread = get_scenario("example-mpe-spread-v0")
    for options in ({"novelty_bonus": 0.5}, {"coverage_memory": 5}):
        with pytest.raises(ValueError, match=r"does not declare .*set coverage_memory = 0 and novelty_bonus = 0"):
            PPO(spread, {"num_envs": 2, **options}, seed=0)
    assert POSITIONS_TAG in get_scenario("sar-v0").spec.tags
    training_env(get_scenario("sar-v0"), 2, step_count=False, coverage_bins=5).close()


def test_team_mixing_names_groups_whose_action_counts_differ() -> None:
    """VDN and QMIX add or mix one Q-value per agent over one joint action layout: groups with different action
    counts are one sentence naming the learner, the mixing and each group's count."""
    from pytest_marl.learn import Group, team_q_loss

    groups = [Group("lr", 1, 3, 4), Group("hr", 1, 3, 5)]
    with pytest.raises(
        ValueError, match=r"^dqn_qmix: qmix mixing needs every group to have as many actions \(got lr 4, hr 5\)$"
    ):
        team_q_loss([], groups, "qmix", embed_dim=8, loss_function="l2", gamma=0.9, what="dqn_qmix")


def test_an_update_reads_only_its_keys_of_a_batch_and_computes_the_same_losses() -> None:
    """``update_keys``: a batch narrowed to them (what ppo's minibatches index) gives each loss the same terms as the
    whole batch, and leaves out what only the value estimator or the collector wrote (next step, belief maps)."""
    from pytest_marl_algorithms.ppo_search import SearchPPO

    from pytest_marl import get_scenario
    from pytest_marl.api import TrainingRun
    from pytest_marl.learn import SEARCH_MAP, collect, estimate_advantages, update_keys

    learner = SearchPPO(get_scenario("sar-v0", grid_width=5, grid_height=5, episode_length=6), {"num_envs": 4}, seed=1)
    batches = collect(
        learner.env,
        learner.policy_module,
        TrainingRun(steps=48, seed=1),
        frames_per_batch=48,
        groups=learner.groups,
        policy=learner.policy,
    )
    batch = next(iter(batches))
    estimate_advantages(batch, learner.losses)  # over (environment, time), as ppo does
    batch = batch.reshape(-1)
    keys = update_keys(learner.losses)
    assert not [k for k in keys if isinstance(k, tuple) and (k[0] == "next" or k[-1] == SEARCH_MAP)], keys
    assert ("lr", "advantage") in keys and ("hr", "value_target") in keys
    narrowed = batch.select(*keys)
    for loss in learner.losses:
        whole, narrow = loss(batch), loss(narrowed)
        for term in ("loss_objective", "loss_critic", "loss_entropy"):
            assert torch.equal(whole[term], narrow[term]), term
