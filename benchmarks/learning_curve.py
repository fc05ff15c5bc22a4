"""How a learner's score grows with its training budget: is a result limited by the budget or by the algorithm?

    python benchmarks/learning_curve.py ppo --episodes 200 1000 4000 [--hyperparameters '{"learning_rate": 1e-3}']
    python benchmarks/learning_curve.py dqn --from-journal marl-runs/<run>/optuna.journal   # the best BASHA trial

Trains one run per seed and reports, at each budget (in training episodes), the mean episode reward and length on
200 seeded evaluation episodes, beside the random and sweep reference policies on the same episodes.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

warnings.simplefilter("ignore")

import torch  # noqa: E402

from pytest_marl import get_scenario  # noqa: E402
from pytest_marl.api import TrainingRun  # noqa: E402
from pytest_marl.evaluation import evaluate  # noqa: E402
from pytest_marl.registry import default_registry  # noqa: E402


def best_from_journal(path: str, case_suffix: str) -> dict:
    """Hyperparameters of the best complete trial of the study whose name ends with ``case_suffix``."""
    import optuna
    from optuna.storages.journal import JournalFileBackend

    storage = optuna.storages.JournalStorage(JournalFileBackend(path))
    for summary in optuna.get_all_study_summaries(storage):
        if summary.study_name.endswith(case_suffix):
            study = optuna.load_study(study_name=summary.study_name, storage=storage)
            best = study.best_trial
            if "hyperparameters" in best.user_attrs:
                return best.user_attrs["hyperparameters"]
            params = dict(best.params)  # journals written before hyperparameters were stored: rebuild the network
            layers = params.pop("hidden_layers")
            params["hidden_sizes"] = [params.pop(f"layer_{i + 1}_size") for i in range(layers)]
            return params
    raise SystemExit(f"no study ending with {case_suffix!r} in {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("algorithm", help="a registered learning algorithm, e.g. ppo or dqn")
    parser.add_argument("--episodes", type=int, nargs="+", default=[200, 1000, 4000])
    parser.add_argument("--hyperparameters", default="{}", help="JSON object of hyperparameters")
    parser.add_argument("--from-journal", default=None, help="take the best trial of <run>/optuna.journal")
    parser.add_argument("--hpo", default="basha", help="with --from-journal: the study's HPO method")
    parser.add_argument("--seeds", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    hyperparameters = json.loads(args.hyperparameters)
    if args.from_journal:
        hyperparameters = {
            **best_from_journal(args.from_journal, f"sar-v0-{args.algorithm}-{args.hpo}"),
            **hyperparameters,
        }
    registry = default_registry()
    factory = registry.algorithms[args.algorithm].load()
    scenario = get_scenario("sar-v0")
    print(f"{args.algorithm} on sar-v0 with {hyperparameters or 'default hyperparameters'}")
    for name in ("random", "sweep"):
        reference = registry.algorithms[name].load()(scenario, {}, 0)
        summary = evaluate(reference.policy(), scenario, 200, seed=1).summary()
        print(f"  {name:>8}: reward {summary['mean_episode_reward']:6.2f} ± {summary['mean_episode_reward_se']:.2f}")
    for episodes in args.episodes:
        for seed in range(args.seeds):
            algorithm = factory(scenario, hyperparameters, seed)
            started = time.perf_counter()
            algorithm.train(TrainingRun(episodes=episodes, seed=seed))
            seconds = time.perf_counter() - started
            summary = evaluate(algorithm.policy(), scenario, 200, seed=1).summary()
            print(
                f"  {episodes:>8} episodes, seed {seed}: reward {summary['mean_episode_reward']:6.2f} ± "
                f"{summary['mean_episode_reward_se']:.2f}, length {summary['mean_episode_length']:5.2f}, "
                f"success {summary['success_rate']:.1%} ({seconds:.0f} s)"
            )


if __name__ == "__main__":
    main()
