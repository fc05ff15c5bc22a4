"""Same seed, same numbers: train dqn (one-process actors: plain, recurrent, qmix), ppo, ppo_search and rainbow for
3,000 steps on the ci grid (seed 3) and print each one's evaluation (50 episodes). Run it on two commits and diff the
output to show that a refactor kept behaviour: ``python benchmarks/same_seed.py > after.txt``. The recurrent and
qmix cases reach ``dqn_recurrent`` and ``dqn_qmix`` through ``dqn``'s deprecated options (a DeprecationWarning each),
so that the same script runs on the commits before those variants were registered.
"""

from __future__ import annotations

import torch

from pytest_marl import get_scenario
from pytest_marl.api import TrainingRun
from pytest_marl.core.registry import default_registry
from pytest_marl.evaluation import evaluate

sc = get_scenario("sar-v0", grid_width=5, grid_height=5, episode_length=15)
ONE_PROCESS = {"actor_processes": 0, "num_actors": 2, "envs_per_actor": 8, "learning_starts": 64, "batch_size": 32}
CASES = [
    ("dqn", ONE_PROCESS),
    ("dqn", {**ONE_PROCESS, "recurrent_size": 8, "sequence_length": 4}),
    ("dqn", {**ONE_PROCESS, "value_mixing": "qmix"}),
    ("ppo", {"num_envs": 16, "rollout_steps": 16}),
    ("ppo_search", {"num_envs": 16, "rollout_steps": 16}),  # its memory's partial resets and minibatches
    ("rainbow", {"num_envs": 8, "learning_starts": 64, "batch_size": 32}),
]
for name, hp in CASES:
    torch.manual_seed(0)
    a = default_registry().algorithms[name].load()(sc, hp, seed=3)
    a.train(TrainingRun(steps=3000, seed=3))
    s = evaluate(a.policy(), sc, 50, seed=1).summary()
    print(name, sorted(hp)[-1], repr(s["mean_episode_length"]), repr(s["mean_episode_reward"]))
