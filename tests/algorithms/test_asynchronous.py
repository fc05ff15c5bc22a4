"""The asynchronous learners are asynchronous: their actors (or workers) run in other processes at the same time as
learning, measured from the timestamps they record, and dqn's Ape-X actor processes keep its replay ratio.

On 2 cores the processes compete for the CPU, so these tests assert concurrency (the overlap in time), not a
speed-up; the thresholds sit far below what was measured on a loaded machine (90-97% of the actors' steps during
updates, 34% of a3c's updates overlapping another worker's when alone, 3% beside another test's processes).
"""

from __future__ import annotations

import pytest
import torch
from pytest_marl_algorithms.a3c import A3C, update_interleaving, update_overlap
from pytest_marl_algorithms.appo import APPO
from pytest_marl_algorithms.dqn import DQN
from pytest_marl_algorithms.impala import IMPALA

from pytest_marl import get_scenario
from pytest_marl.api import TrainingRun

SMALL = {"grid_width": 6, "grid_height": 6, "episode_length": 20}


def small():
    return get_scenario("sar-v0", **SMALL)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("factory", "hyperparameters"),
    [
        (IMPALA, {"envs_per_actor": 16, "rollout_steps": 8}),
        (APPO, {"envs_per_actor": 16, "rollout_steps": 8}),
        (DQN, {"actor_processes": 2, "envs_per_actor": 16, "learning_starts": 200}),
    ],
    ids=["impala", "appo", "dqn-apex-processes"],
)
def test_actors_collect_while_the_learner_updates(factory, hyperparameters) -> None:
    torch.set_num_threads(1)
    algorithm = factory(small(), hyperparameters, seed=0)
    run = TrainingRun(steps=12_000, seed=0)
    algorithm.train(run)
    summary = algorithm.collection.summary()
    assert run.steps_done >= 12_000
    assert summary["actor_steps"] == run.steps_done
    assert summary["overlap"] > 0.25, summary


@pytest.mark.slow
def test_a3c_workers_update_at_the_same_time() -> None:
    torch.set_num_threads(1)
    algorithm = A3C(small(), {"envs_per_worker": 16}, seed=0)
    algorithm.train(TrainingRun(steps=12_000, seed=0))
    assert len(algorithm.timeline) == 2 and all(algorithm.timeline)
    # Side by side: their updates alternate (a worker that ran after the other would give about 0), and some ran at
    # the same time (a lock around the update would give exactly 0). The overlap itself depends on the load: 34%
    # alone, 3% beside another test's processes on 2 cores.
    assert update_interleaving(algorithm.timeline) > 0.2
    assert update_overlap(algorithm.timeline) > 0


def test_update_interleaving_tells_side_by_side_from_one_after_another() -> None:
    one_after_another = [[(0.0, 1.0), (1.0, 2.0), (2.0, 3.0)], [(3.0, 4.0), (4.0, 5.0), (5.0, 6.0)]]
    side_by_side = [[(0.0, 1.0), (2.0, 3.0), (4.0, 5.0)], [(1.0, 2.0), (3.0, 4.0), (5.0, 6.0)]]
    assert update_interleaving(one_after_another) == pytest.approx(1 / 5)
    assert update_interleaving(side_by_side) == 1.0
    assert update_overlap(side_by_side) == 0.0


@pytest.mark.slow
def test_dqn_actor_processes_keep_the_updates_per_collected_frame() -> None:
    """2 processes each collecting half as much per batch: the learner makes the same number of gradient steps for
    the same frames as in one process (to within one batch)."""
    torch.set_num_threads(1)
    steps = {}
    for processes in (0, 2):
        algorithm = DQN(small(), {"actor_processes": processes, "envs_per_actor": 16, "learning_starts": 0}, seed=0)
        run = TrainingRun(steps=6_000, seed=0)
        algorithm.train(run)
        adam = algorithm.optimizer.state[algorithm.parameters[0]]
        steps[processes] = (int(adam["step"]), run.steps_done)
    (in_process, frames_0), (in_processes, frames_2) = steps[0], steps[2]
    per_frame = 4 / (4 * 16 * 4)  # updates_per_batch over one full batch: num_actors x envs_per_actor x steps
    assert in_process == pytest.approx(frames_0 * per_frame, abs=1)
    assert in_processes == pytest.approx(frames_2 * per_frame, abs=4)


@pytest.mark.parametrize("processes", [-1, 3])
def test_dqn_actor_processes_must_divide_the_actors_environments(processes: int) -> None:
    with pytest.raises(ValueError, match=f"actor_processes = {processes} must be 0 or a positive divisor"):
        DQN(small(), {"actor_processes": processes, "envs_per_actor": 16}, seed=0)
