"""Learning curves: mean episode length against environment steps, over several training seeds (the unit of
replication is the training run), for one or more learners on ``sar-v0``, beside the random and sweep policies and
the seed paper's best (BASHA DQN with Ape-X, 60.60).

    python benchmarks/learning_curve.py ppo dqn --steps 2000000 --seeds 3 --jobs 2
    python benchmarks/learning_curve.py ppo --hyperparameters '{"ppo": {"learning_rate": 3e-4}}'
    python benchmarks/learning_curve.py dqn --from-journal marl-runs/<run>/optuna.journal   # the best BASHA trial
    python benchmarks/learning_curve.py a3c appo impala --budget long --steps 3000000 --seeds 3   # a budget's changes

Each run trains with its default hyperparameters (or the ones given) for ``--steps`` environment steps and is
evaluated at ``--points`` evenly spaced checkpoints on the same ``--episodes`` (200) seeded episodes as the
references, twice: as the suite evaluates it (``ppo``: sampled; ``dqn``: epsilon-greedy 0.05) and greedily (its most
likely action); the last point is the policy that ``train`` hands over. It prints the mean over seeds ± the standard
error over seeds at every checkpoint and, for the handed-over policies, the gate's test against random (one-sided
Welch of the seed means against random's episode lengths), writes the curves to a PNG (``--png``) and the raw
numbers to JSON (``--json``). Runs are spread over ``--jobs`` processes, one torch thread each.

Every learner runs, the asynchronous ones too: each run is a plain process of its own (``training_runs.run_jobs``: a
pool's daemonic workers may not start ``a3c``'s, ``appo``'s, ``impala``'s or ``dqn``'s actor processes), and each
run's result is written to ``--runs-dir`` as it ends, so a crash loses that run alone and the same command resumes
with only what is missing. ``--budget`` applies a budget's changes to the defaults (``Budget.hyperparameters``) and
its variation of ``sar-v0`` (``Budget.scenario_params``), as its cases train.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # training_runs, beside this script

from training_runs import run_jobs, run_key

warnings.simplefilter("ignore")

PAPER_BEST_LENGTH = 60.60
"""The seed paper's best mean episode length (Table 3: BASHA DQN with Ape-X, 60.60 +- 1.46)."""
EVAL_EPISODES = 200
"""The default evaluation: 200 seeded episodes, on which one checkpoint's mean episode length has a standard error of
about 0.9 (per-episode SD 12-14 steps); ``--episodes 1000`` brings it to about 0.4 for 0.3 s more per evaluation."""
EVAL_SEED = 1


def best_from_journal(path: str, case_suffix: str) -> dict:
    """Hyperparameters of the best complete trial of the study whose name ends with ``case_suffix``."""
    import optuna
    from optuna.storages.journal import JournalFileBackend

    storage = optuna.storages.JournalStorage(JournalFileBackend(path))
    for summary in optuna.get_all_study_summaries(storage):
        if summary.study_name.endswith(case_suffix):
            study = optuna.load_study(study_name=summary.study_name, storage=storage)
            return dict(study.best_trial.user_attrs["hyperparameters"])
    raise SystemExit(f"no study ending with {case_suffix!r} in {path}")


@dataclasses.dataclass(frozen=True)
class Run:
    """One training run of the curves: what it trains and how it is evaluated."""

    algorithm: str
    hyperparameters: dict
    seed: int
    steps: int
    points: int
    episodes: int
    scenario_params: dict

    @property
    def key(self) -> str:
        """The run's file name in ``--runs-dir``: its name and seed, and a digest of everything else it depends on."""
        depends_on = (self.hyperparameters, self.steps, self.points, self.episodes, self.scenario_params)
        return run_key(self.algorithm, self.seed, *depends_on)


def sar(scenario_params: dict):
    from pytest_marl import get_scenario

    return get_scenario("sar-v0", **scenario_params)


def one_run(job: Run) -> dict:
    """Train one (algorithm, seed) for ``steps`` and evaluate it at ``points`` checkpoints: one process's work."""
    import torch

    from pytest_marl.api import TrainingRun
    from pytest_marl.core.registry import default_registry
    from pytest_marl.evaluation import evaluate
    from pytest_marl.learn import ModulePolicy

    name, hyperparameters, seed, steps, points, episodes = (
        job.algorithm,
        job.hyperparameters,
        job.seed,
        job.steps,
        job.points,
        job.episodes,
    )
    torch.set_num_threads(1)
    scenario = sar(job.scenario_params)
    curve = []
    started = time.perf_counter()

    def greedy(policy):
        if isinstance(policy, ModulePolicy):
            return policy.greedy()
        return policy

    def checkpoint(position: int, policy) -> bool:
        evaluated = evaluate(policy, scenario, episodes, EVAL_SEED).summary()
        plain = evaluate(greedy(policy), scenario, episodes, EVAL_SEED).summary()
        curve.append(
            {
                "steps": position,
                "length": evaluated["mean_episode_length"],
                "greedy_length": plain["mean_episode_length"],
                "reward": evaluated["mean_episode_reward"],
                "seconds": time.perf_counter() - started,
            }
        )
        return False

    algorithm = default_registry().algorithms[name].load()(scenario, hyperparameters, seed)
    run = TrainingRun(steps=steps, seed=seed, on_checkpoint=checkpoint, checkpoints=points)
    algorithm.train(run)
    checkpoint(run.steps_done, algorithm.policy())
    mode = getattr(algorithm.policy(), "mode", "as evaluated")
    seconds = time.perf_counter() - started
    return {"algorithm": name, "seed": seed, "mode": mode, "curve": curve, "steps_per_second": run.steps_done / seconds}


def references(
    episodes: int = EVAL_EPISODES, scenario_params: dict | None = None
) -> tuple[dict[str, float], list[int]]:
    """The random and sweep policies' mean episode lengths on the evaluation episodes, and random's every length."""
    from pytest_marl.core.registry import default_registry
    from pytest_marl.evaluation import evaluate

    scenario = sar(scenario_params or {})
    out, random_lengths = {}, []
    for name in ("random", "sweep"):
        policy = default_registry().algorithms[name].load()(scenario, {}, 0).policy()
        result = evaluate(policy, scenario, episodes, EVAL_SEED)
        out[name] = result.summary()["mean_episode_length"]
        if name == "random":
            random_lengths = list(result.lengths)
    return out, random_lengths


def against_random(finals: list[float], random_lengths: list[int]) -> str:
    """The gate's test on the policies the runs handed over: one-sided Welch of the seed means against random's
    per-episode lengths (the training run is the unit of replication)."""
    from scipy import stats

    mean, se = mean_and_se(finals)
    gap = mean - sum(random_lengths) / len(random_lengths)
    text = f"handed over: {mean:.2f} ± {se:.2f} over {len(finals)} runs, {gap:+.2f} against random"
    if len(finals) < 2:
        return text
    p = stats.ttest_ind(finals, random_lengths, equal_var=False, alternative="less").pvalue
    return f"{text}; one-sided Welch p = {p:.2g} (seed means against random's {len(random_lengths)} episodes)"


def mean_and_se(values: list[float]) -> tuple[float, float]:
    from pytest_marl.core.stats import mean_and_se as stats

    return stats(values)


def plot(
    runs: list[dict],
    refs: dict[str, float],
    path: Path,
    episodes: int = EVAL_EPISODES,
    scenario_params: dict | None = None,
) -> None:
    """The curves of ``runs`` beside the references; the paper's best only on the paper's grid (no
    ``scenario_params``)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(8, 5))
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    colors = {"ppo": "tab:blue", "dqn": "tab:orange", "ppo_search": "tab:green"}  # the others: the cycle's
    for name in sorted({r["algorithm"] for r in runs}):
        mine = [r for r in runs if r["algorithm"] == name]
        color = colors.get(name)
        for key, style, label in (("length", "-", mine[0]["mode"]), ("greedy_length", ":", "greedy")):
            steps = [point["steps"] for point in mine[0]["curve"]]
            stats = [mean_and_se([r["curve"][i][key] for r in mine]) for i in range(len(steps))]
            means = [m for m, _ in stats]
            axes.plot(steps, means, style, color=color, label=f"{name} ({label}), {len(mine)} seeds")
            if key == "length":
                low = [m - s for m, s in stats]
                high = [m + s for m, s in stats]
                axes.fill_between(steps, low, high, color=color, alpha=0.2)
                for r in mine:
                    axes.plot(steps, [p[key] for p in r["curve"]], "-", color=color, alpha=0.25, linewidth=0.8)
    for name, style in (("random", "--"), ("sweep", "-.")):
        axes.axhline(refs[name], linestyle=style, color="gray", label=f"{name} policy ({refs[name]:.2f})")
    if not scenario_params:
        axes.axhline(PAPER_BEST_LENGTH, linestyle=":", color="black", label=f"paper's best ({PAPER_BEST_LENGTH})")
    axes.set_xlabel("environment steps of training")
    axes.set_ylabel(f"mean episode length on {episodes} seeded episodes (lower is better)")
    where = ", ".join(f"{k}={v}" for k, v in (scenario_params or {}).items())
    axes.set_title(f"sar-v0{f' ({where})' if where else ''}: learning curves (mean ± SE over training seeds)")
    axes.legend(fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("algorithms", nargs="+", help="registered learning algorithms, e.g. ppo dqn")
    parser.add_argument("--steps", type=int, default=2_000_000, help="training environment steps per run")
    parser.add_argument("--points", type=int, default=8, help="evaluations per run")
    parser.add_argument("--seeds", type=int, default=3, help="training seeds per algorithm (3 or more)")
    parser.add_argument("--first-seed", type=int, default=0, help="seeds are first-seed .. first-seed + seeds - 1")
    parser.add_argument("--jobs", type=int, default=1, help="processes (one torch thread each)")
    parser.add_argument(
        "--episodes",
        type=int,
        default=EVAL_EPISODES,
        help="seeded evaluation episodes per checkpoint (200: SE about 0.9 of a mean length; 1000: about 0.4)",
    )
    parser.add_argument("--hyperparameters", default="{}", help='JSON: {"ppo": {...}, "dqn": {...}}')
    parser.add_argument("--from-journal", default=None, help="take each algorithm's best BASHA trial from a journal")
    parser.add_argument("--png", default="docs/learning-curves/learning_curve.png")
    parser.add_argument("--json", default=None, help="also write every run's curve here")
    parser.add_argument(
        "--budget",
        default=None,
        help="train with this budget's changes to the defaults and on its variation of sar-v0 (e.g. long, ci)",
    )
    parser.add_argument(
        "--scenario-params",
        default="{}",
        help='JSON: sar-v0 parameters over the budget\'s, e.g. {"grid_width": 40, "grid_height": 40}',
    )
    parser.add_argument(
        "--runs-dir",
        default="marl-runs/learning-curves",
        help="one JSON file per training run, written as it ends; runs already there are not trained again",
    )
    args = parser.parse_args()
    given = json.loads(args.hyperparameters)
    scenario_params, changes = {}, {}
    if args.budget:
        from pytest_marl.core.budgets import BUDGETS

        if args.budget not in BUDGETS:
            raise SystemExit(f"--budget {args.budget!r} is not a built-in budget: valid are {', '.join(BUDGETS)}")
        scenario_params = dict(BUDGETS[args.budget].scenario_params.get("sar-v0", {}))
        changes = BUDGETS[args.budget].hyperparameters
    scenario_params.update(json.loads(args.scenario_params))
    jobs = []
    for name in args.algorithms:
        hyperparameters = {**changes.get(name, {}), **given.get(name, {})}
        if args.from_journal:
            hyperparameters = {**best_from_journal(args.from_journal, f"sar-v0-{name}-basha"), **hyperparameters}
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        jobs += [
            Run(name, hyperparameters, seed, args.steps, args.points, args.episodes, scenario_params) for seed in seeds
        ]
    started = time.perf_counter()
    refs, random_lengths = references(args.episodes, scenario_params)
    runs, failed = run_jobs(one_run, jobs, Path(args.runs_dir), processes=args.jobs)
    seconds = time.perf_counter() - started
    if failed:
        print(f"{len(failed)} run(s) failed: {', '.join(failed)}; the table is of the {len(runs)} that ended")
    where = f" at {scenario_params}" if scenario_params else ""
    print(
        f"sar-v0{where}, {args.steps:,} steps per run, {args.seeds} seeds from {args.first_seed}, "
        f"{seconds:.0f} s in all"
    )
    print(f"references on the same {args.episodes} episodes: " + ", ".join(f"{k} {v:.2f}" for k, v in refs.items()))
    for name in args.algorithms:
        mine = [r for r in runs if r["algorithm"] == name]
        if not mine:
            print(f"{name}: no run ended")
            continue
        rates = ", ".join(f"{r['steps_per_second']:,.0f}" for r in mine)
        print(f"{name} (evaluated {mine[0]['mode']}; {rates} steps/s)")
        for i, point in enumerate(mine[0]["curve"]):
            length = mean_and_se([r["curve"][i]["length"] for r in mine])
            greedy = mean_and_se([r["curve"][i]["greedy_length"] for r in mine])
            seeds = " ".join(f"{r['curve'][i]['length']:.2f}" for r in mine)
            print(
                f"  {point['steps']:>10,} steps: length {length[0]:.2f} ± {length[1]:.2f} (seeds {seeds}); "
                f"greedy {greedy[0]:.2f} ± {greedy[1]:.2f}"
            )
        print("  " + against_random([r["curve"][-1]["length"] for r in mine], random_lengths))
    plot(runs, refs, Path(args.png), args.episodes, scenario_params)
    print(f"wrote {args.png}")
    if args.json:
        from pytest_marl.core.files import write_bytes_atomically

        record = {
            "references": refs,
            "episodes": args.episodes,
            "scenario_params": scenario_params,
            "random_lengths": random_lengths,
            "runs": runs,
        }
        write_bytes_atomically(args.json, (json.dumps(record, indent=1) + "\n").encode())
    if failed:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
