"""Do the tuned learners of a run beat the random policy? Read from a finished run's case logs.

    python -m pytest --marl-suite -m marl --marl-budget long --marl-algorithms ppo,dqn,random --marl-hpo basha -n 2
    python benchmarks/learners_vs_random.py marl-runs/<run>

For every learning case: the best trial's hyperparameters re-trained on the budget's fresh seeds, each seed's mean
episode length on the case's evaluation episodes (the training run is the unit of replication), and two one-sided
tests of "shorter than the random policy's episodes": the gate's own test (Welch's t-test, ``scipy.stats.ttest_ind(
equal_var=False)``) on the pooled episodes, and a Welch test on the per-seed means against the random policy's
per-episode lengths (valid for 3 or more seeds, and far more conservative).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from scipy import stats

from pytest_marl.core import topics
from pytest_marl.core.stats import mean_and_se
from pytest_marl.logs import read_run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a run folder, or its logs/ folder")
    args = parser.parse_args(argv)
    logs = read_run(Path(args.run))
    randoms = [log for log in logs.values() if log.info().get("algorithm") == "random"]
    if not randoms:
        print(f"{args.run} has no random-policy case to compare with: add random to --marl-algorithms")
        return 1
    random = [episode["length"] for episode in randoms[0].topic(topics.EPISODE)]
    mean, se = mean_and_se(random)
    print(f"random policy: mean episode length {mean:.2f} ± {se:.2f} ({len(random)} episodes)")
    for case, log in sorted(logs.items()):
        if not log.info().get("learns"):
            continue
        episodes = log.topic(topics.EPISODE)
        by_seed: dict[int, list[float]] = {}
        for episode in episodes:
            by_seed.setdefault(episode["retrain"], []).append(episode["length"])
        seed_means = [sum(v) / len(v) for _, v in sorted(by_seed.items())]
        pooled = [episode["length"] for episode in episodes]
        pooled_p = stats.ttest_ind(pooled, random, equal_var=False, alternative="less").pvalue
        seeds_p = (
            stats.ttest_ind(seed_means, random, equal_var=False, alternative="less").pvalue
            if len(seed_means) >= 2
            else float("nan")
        )
        summary = log.topic(topics.SUMMARY)[-1]
        trials = log.topic(topics.TRIAL)
        seconds = sum(trial.get("seconds", 0.0) for trial in trials)
        m, s = mean_and_se(pooled)
        print(
            f"{case}: re-trained best (trial #{summary.get('best_trial')}) length {m:.2f} ± {s:.2f}, "
            f"{mean - m:+.2f} vs random; per seed {', '.join(f'{v:.2f}' for v in seed_means)}; "
            f"one-sided Welch p = {pooled_p:.2g} (pooled episodes), {seeds_p:.2g} (seed means); "
            f"{len(trials)} trials, {sum(t['state'] == 'pruned' for t in trials)} pruned, {seconds / 60:.1f} min of HPO"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
