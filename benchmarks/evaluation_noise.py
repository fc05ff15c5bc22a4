"""How noisy is one evaluation? The spread of a policy's mean episode length over disjoint sets of seeded episodes.

    python benchmarks/evaluation_noise.py                       # dqn after 300k steps, and random: 20 sets of 200
    python benchmarks/evaluation_noise.py --algorithm ppo --steps 500000 --episodes 1000

A learning curve scores each checkpoint on one set of seeded episodes; the standard deviation of that score over
``--sets`` disjoint sets (the k-th starting at seed k x 1000, or k x ``--episodes`` for more than 1000) is the noise
that a checkpoint-to-checkpoint or config-to-config difference has to stand out from. It prints, for the trained
learner and for the random policy, the mean over the sets, the SD of the set means and the per-episode SD divided by
sqrt(episodes), which should agree.
"""

from __future__ import annotations

import argparse
import statistics
import warnings

warnings.simplefilter("ignore")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", default="dqn", help="a registered learner, trained with its defaults")
    parser.add_argument("--steps", type=int, default=300_000, help="environment steps of training before evaluating")
    parser.add_argument("--seed", type=int, default=0, help="the training seed")
    parser.add_argument("--sets", type=int, default=20, help="disjoint sets of seeded episodes")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per set")
    args = parser.parse_args(argv)
    if args.sets < 2 or args.episodes < 2:
        parser.error(f"--sets and --episodes must be at least 2 (got {args.sets} and {args.episodes})")

    import torch

    from pytest_marl import get_scenario
    from pytest_marl.api import TrainingRun
    from pytest_marl.core.registry import default_registry
    from pytest_marl.evaluation import evaluate

    torch.set_num_threads(1)
    scenario = get_scenario("sar-v0")
    algorithms = default_registry().algorithms
    learner = algorithms[args.algorithm].load()(scenario, {}, args.seed)
    learner.train(TrainingRun(steps=args.steps, seed=args.seed))
    policies = {f"{args.algorithm} after {args.steps:,} steps": learner.policy()}
    policies["random"] = algorithms["random"].load()(scenario, {}, 0).policy()
    print(f"sar-v0, {args.sets} disjoint sets of {args.episodes} seeded episodes each")
    for name, policy in policies.items():
        means, sds, stride = [], [], max(1000, args.episodes)
        for k in range(args.sets):
            lengths = evaluate(policy, scenario, args.episodes, stride * (k + 1)).lengths
            means.append(statistics.mean(lengths))
            sds.append(statistics.stdev(lengths))
        per_episode = statistics.mean(sds)
        print(
            f"{name}: mean length {statistics.mean(means):.2f}; SD of the set means {statistics.stdev(means):.2f}; "
            f"per-episode SD {per_episode:.2f} / sqrt({args.episodes}) = {per_episode / args.episodes**0.5:.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
