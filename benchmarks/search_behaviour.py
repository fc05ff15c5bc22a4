"""How trained teams search ``sar-v0``: cue-and-verify measures of learners against the random and sweep policies.

    python benchmarks/search_behaviour.py ppo dqn --steps 1500000 --seeds 3 --jobs 2
    python benchmarks/search_behaviour.py dqn --hyperparameters '{"dqn": {"relative_positions": true}}'

Each run trains one learner with its default hyperparameters (or the ones given) for ``--steps`` environment steps
(1.5M: one trial of the ``long`` budget) and plays the policy it hands over, as the suite evaluates it, on
``--episodes`` seeded episodes (``pytest_marl_scenarios.sar.behaviour.search_behaviour``): how often the UAV_LR cues
the target, how many cues the UAV_HR verifies, how many targets it finds without a cue, how many cells each agent
covers. The mean episode length says how well a team does; these say whether it divides the work as the scenario
intends (the sweep cues in about half its episodes and verifies 94% of its cues). It prints one markdown row per
learner (mean ± standard error over the training seeds, the unit of replication) and one per reference policy, and
with ``--json`` writes every run's measures. Runs are spread over ``--jobs`` processes, one torch thread each: each
run a plain process of its own, so the asynchronous learners run too, its measures written to ``--runs-dir`` as it
ends, and the same command resuming what is missing (``training_runs.run_jobs``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # training_runs, beside this script

from training_runs import run_jobs, run_key

warnings.simplefilter("ignore")

EVAL_SEED = 1
COLUMNS = (
    ("mean_episode_length", "length"),
    ("success_rate", "success"),
    ("cue_rate", "cued"),
    ("success_after_cue", "verified after a cue"),
    ("success_without_cue", "verified without one"),
    ("cue_to_verification", "steps cue to verification"),
    ("cells_lr", "cells per UAV_LR"),
    ("cells_hr", "cells per UAV_HR"),
)


def measure(policy, scenario, episodes: int) -> dict[str, float]:
    """The policy's search behaviour, its mean episode length among them, as one flat row."""
    from pytest_marl_scenarios.sar.behaviour import search_behaviour

    row = dataclasses.asdict(search_behaviour(policy, scenario, episodes, EVAL_SEED))
    row.update({f"cells_{kind}": value for kind, value in row.pop("cells").items()})
    return row


@dataclasses.dataclass(frozen=True)
class Run:
    """One training run: a learner, its changes to the defaults, its seed, its steps and its measured episodes."""

    algorithm: str
    hyperparameters: dict
    seed: int
    steps: int
    episodes: int

    @property
    def key(self) -> str:
        return run_key(self.algorithm, self.seed, self.hyperparameters, self.steps, self.episodes)


def one_run(job: Run) -> dict:
    """Train one (algorithm, seed) for ``steps`` and measure the policy it hands over: one process's work."""
    import torch

    from pytest_marl import get_scenario
    from pytest_marl.api import TrainingRun
    from pytest_marl.core.registry import default_registry

    name, hyperparameters, seed, steps, episodes = job.algorithm, job.hyperparameters, job.seed, job.steps, job.episodes
    torch.set_num_threads(1)
    scenario = get_scenario("sar-v0")
    started = time.perf_counter()
    algorithm = default_registry().algorithms[name].load()(scenario, hyperparameters, seed)
    run = TrainingRun(steps=steps, seed=seed)
    algorithm.train(run)
    rate = run.steps_done / (time.perf_counter() - started)  # training alone
    row = measure(algorithm.policy(), scenario, episodes)
    return {"algorithm": name, "seed": seed, "steps_per_second": rate, **row}


def reference(job: tuple[str, int]) -> dict:
    from pytest_marl import get_scenario
    from pytest_marl.core.registry import default_registry

    name, episodes = job
    scenario = get_scenario("sar-v0")
    return {
        "algorithm": name,
        **measure(default_registry().algorithms[name].load()(scenario, {}, 0).policy(), scenario, episodes),
    }


def cell(values: list[float]) -> str:
    values = [v for v in values if not math.isnan(v)]
    if not values:
        return "-"
    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{statistics.mean(values):.2f} ± {statistics.stdev(values) / math.sqrt(len(values)):.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("algorithms", nargs="+", help="registered learning algorithms, e.g. ppo dqn")
    parser.add_argument("--steps", type=int, default=1_500_000, help="training environment steps per run")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per algorithm")
    parser.add_argument("--first-seed", type=int, default=0, help="seeds are first-seed .. first-seed + seeds - 1")
    parser.add_argument("--jobs", type=int, default=1, help="processes (one torch thread each)")
    parser.add_argument("--episodes", type=int, default=1000, help="seeded episodes each policy is measured on")
    parser.add_argument("--hyperparameters", default="{}", help='JSON: {"ppo": {...}, "dqn": {...}}')
    parser.add_argument("--json", default=None, help="also write every run's measures here")
    parser.add_argument(
        "--runs-dir",
        default="marl-runs/search-behaviour",
        help="one JSON file per training run, written as it ends; runs already there are not trained again",
    )
    args = parser.parse_args()
    given = json.loads(args.hyperparameters)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [
        Run(name, dict(given.get(name, {})), seed, args.steps, args.episodes)
        for name in args.algorithms
        for seed in seeds
    ]
    started = time.perf_counter()
    references = [reference(("random", args.episodes)), reference(("sweep", args.episodes))]
    runs, failed = run_jobs(one_run, jobs, Path(args.runs_dir), processes=args.jobs)
    if failed:
        print(f"{len(failed)} run(s) failed: {', '.join(failed)}; the rows are of the {len(runs)} that ended")
    print(
        f"sar-v0, {args.steps:,} steps per run, {args.seeds} seeds from {args.first_seed}, {args.episodes} episodes, "
        f"{time.perf_counter() - started:.0f} s in all"
    )
    print("| policy | " + " | ".join(title for _, title in COLUMNS) + " | env steps/s per run |")
    print("| --- " * (len(COLUMNS) + 2) + "|")
    for name in args.algorithms:
        mine = [r for r in runs if r["algorithm"] == name]
        if not mine:
            continue
        label = f"`{name}` ({len(mine)} seeds)" + (f" {json.dumps(given[name])}" if given.get(name) else "")
        rates = ", ".join(f"{r['steps_per_second']:,.0f}" for r in mine)
        print(f"| {label} | " + " | ".join(cell([r[key] for r in mine]) for key, _ in COLUMNS) + f" | {rates} |")
    for row in references:
        print(f"| {row['algorithm']} | " + " | ".join(cell([row[key]]) for key, _ in COLUMNS) + " | |")
    if args.json:
        from pytest_marl.core.files import write_bytes_atomically

        payload = json.dumps({"references": references, "runs": runs}, indent=1) + "\n"
        write_bytes_atomically(args.json, payload.encode())
    if failed:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
