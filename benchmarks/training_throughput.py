"""Training throughput of the learners (``ppo``, ``dqn``) on ``sar-v0``: env steps per second, training included.

Run it from the repository root::

    python benchmarks/training_throughput.py              # full run (a couple of minutes)
    python benchmarks/training_throughput.py --quick      # shorter runs
    python benchmarks/training_throughput.py --json out.json
    python benchmarks/training_throughput.py --against 9330775  # throughput configs beside another commit
    python benchmarks/training_throughput.py --all        # every registered learner, with its ratio to ppo
    python benchmarks/training_throughput.py --all --budget long   # and each one's long case configuration beside it

One figure is ``run.steps_done / wall seconds of algorithm.train(run)``: everything inside ``train`` counts
(collection, GAE / replay, gradient steps, the collector's start and shutdown); building the algorithm does not.
Each learner is timed in two configurations, with ``torch.set_num_threads(1)`` and with 2 threads:

- ``throughput``: a large batched configuration (``THROUGHPUT`` below), trained for a few seconds;
- ``default``: hyperparameters ``{}`` at the paper's per-trial budget (``BUDGETS["paper"].episodes_per_trial``),
  one trial's wall time, and from it an estimate of the paper's full budget for one algorithm x HPO method
  (100 trials + 3 re-trainings), with and without the evaluations a trial runs (timed once each here).

Targets (best of the two thread counts): PPO >= 50,000 env steps/s, DQN >= 10,000 env steps/s, training included.
A short warm-up training (one batch of each learner) runs before the timed runs. One run per figure, so the
numbers move with whatever else uses the CPU: the load average is printed before and after, and ``cpu/wall``
(this process's CPU seconds per wall second of ``train``) falls below the thread count when it lost the CPU.
``--against REV`` times only the throughput configurations, of this checkout and of git revision REV (a temporary
worktree, imported in a subprocess), in turn, ``--repeats`` times each, and prints the medians and their ratios: the
only comparison that means anything on machines that differ by about 3x from one to the next. This checkout is timed
twice: with the observation transforms off (the network then does the work REV's did: the like-for-like ratio) and
with its defaults (one-hot bins and the time feature widen the first layer: the cost of the transforms).
``--all`` times every registered learner (the paper's nine) in its throughput configuration (``ALL_THROUGHPUT``,
its defaults where none is listed) for ``--steps`` env steps, one after the other in this process with one torch
thread, counted by ``TrainingRun`` (the asynchronous learners' steps are taken in their actor processes, whose start-up
is included), and prints each figure with its ratio to ppo's in the same run (target: every one >= 0.25x). With
``--budget B`` each learner is also timed, right after, in its case configuration at B (its defaults with B's changes,
what trial 0 and a ``defaults`` case train) on B's variation of ``sar-v0``, and the ratio case / throughput is printed
(target: >= 0.5x where learning allows).
``--quick`` times the trial at a quarter of the budget and scales its training time up (an overestimate: the
fixed start-up cost of ``train`` is counted four times).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings

warnings.simplefilter("ignore")  # before torchrl is imported: its deprecation and collector warnings

import torch  # noqa: E402
from pytest_marl_algorithms.dqn import DQN  # noqa: E402
from pytest_marl_algorithms.ppo import PPO  # noqa: E402

import pytest_marl  # noqa: E402
from pytest_marl.api import TrainingRun  # noqa: E402
from pytest_marl.core.budgets import BUDGETS  # noqa: E402
from pytest_marl.core.files import write_json_atomically  # noqa: E402
from pytest_marl.evaluation import evaluate  # noqa: E402

FACTORIES = {"ppo": PPO, "dqn": DQN}
THROUGHPUT = {
    "ppo": {"num_envs": 1024, "rollout_steps": 16, "minibatches": 1, "epochs": 2, "hidden_sizes": (64, 64)},
    "dqn": {
        "num_actors": 8,
        "envs_per_actor": 32,
        "steps_per_batch": 2,
        "updates_per_batch": 2,
        "batch_size": 256,
        "hidden_sizes": (64, 64),
        "learning_starts": 500,
        "actor_processes": 0,  # in this process: its batched env is the one counted below (and as at 94044d1)
    },
}
THROUGHPUT_EPISODES = {"ppo": 3000, "dqn": 1500}  # ~4-5 s each on one core
TARGETS = {"ppo": 50_000, "dqn": 10_000}  # env steps/s, training included
RLLIB = {"ppo": (260, 260), "dqn": (30, 60)}  # the Ray RLlib 2.60 figures on sar-v0 (not measured here)
THREADS = (1, 2)
PAPER = BUDGETS["paper"]


def timed_training(name: str, hyperparameters: dict, episodes: int, seed: int = 0) -> dict:
    """Build (untimed), then time ``train`` for ``episodes``; the algorithm comes back for evaluation."""
    scenario = pytest_marl.get_scenario("sar-v0")
    start = time.perf_counter()
    algo = FACTORIES[name](scenario, hyperparameters, seed)
    build = time.perf_counter() - start
    start, cpu = time.perf_counter(), time.process_time()
    run = TrainingRun(episodes=episodes, seed=0)
    algo.train(run)
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    frames, done = run.steps_done, run.episodes_done
    return dict(
        algo=algo, build_s=build, train_s=seconds, cpu_s=cpu, frames=frames, episodes=done, rate=frames / seconds
    )


TRANSFORMS_OFF = {"observation_bins": 0, "time_feature": False}
"""The learner-side observation transforms of issue 10 switched off: the network then does the work it did before."""
SAME_WORK = {"ppo": TRANSFORMS_OFF, "dqn": {**TRANSFORMS_OFF, "n_steps": 1, "novelty_bonus": 0.0}}
"""What issue 10 added, off (the transforms; dqn's n-step returns and novelty bonus): each learner then does the work
it did before."""


def one_throughput(name: str, threads: int, transforms: bool = True) -> float:
    """env steps/s of ``name``'s throughput configuration, counted at the env (works on older checkouts too);
    ``transforms=False`` switches what issue 10 added off (``SAME_WORK``; a checkout that has none ignores it)."""
    torch.set_num_threads(threads)
    scenario = pytest_marl.get_scenario("sar-v0")
    hyperparameters = dict(THROUGHPUT[name])
    if not transforms:
        try:
            FACTORIES[name](scenario, {**hyperparameters, **SAME_WORK[name]}, 0)
            hyperparameters.update(SAME_WORK[name])
        except (TypeError, ValueError):  # an older checkout, without the transforms
            pass
    FACTORIES[name](scenario, hyperparameters, 0).train(TrainingRun(episodes=1, seed=0))  # warm-up
    algo = FACTORIES[name](scenario, hyperparameters, 0)
    # Count the env steps at the env itself (both checkouts' learners keep their batched env as ``algo.env``), so
    # that both are measured the same way whatever their learners count.
    frames, step = [0], algo.env._step

    def counting(td):
        frames[0] += td.batch_size[0]
        return step(td)

    algo.env._step = counting
    start = time.perf_counter()
    algo.train(TrainingRun(episodes=THROUGHPUT_EPISODES[name], seed=0))
    return frames[0] / (time.perf_counter() - start)


def side_by_side(revision: str, repeats: int, threads: int) -> None:
    """The throughput configurations of this checkout and of ``revision``, timed in turn in fresh subprocesses."""
    import statistics
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tree, shim = Path(tmp) / "tree", Path(tmp) / "shim"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", "-q", str(tree), revision], check=True)
        try:
            shim.mkdir()  # the installed package names scenarios/ and algorithms/ by their installed names
            (shim / "pytest_marl_algorithms").symlink_to(tree / "algorithms")
            (shim / "pytest_marl_scenarios").symlink_to(tree / "scenarios")
            here_path = [str(root), str(root / "benchmarks")]
            runs = {  # label: (import path, observation transforms on)
                "this checkout": (here_path, True),
                "this checkout, transforms off": (here_path, False),
                revision: ([str(tree), str(shim)], False),
            }
            rates: dict[tuple[str, str], list[float]] = {}
            for _ in range(repeats):
                for name in FACTORIES:
                    for label, (path, transforms) in runs.items():
                        env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
                        call = f"one_throughput({name!r}, {threads}, {transforms})"
                        code = f"import training_throughput as t; print(t.{call})"
                        out = subprocess.run(
                            [sys.executable, "-c", code],
                            cwd=root / "benchmarks",
                            env=env,
                            capture_output=True,
                            text=True,
                            check=True,
                        )
                        rates.setdefault((name, label), []).append(float(out.stdout.split()[-1]))
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], check=False)
    print(f"throughput configurations, {threads} thread(s), median of {repeats} runs in turn (env steps/s):")
    for name in FACTORIES:
        here = statistics.median(rates[(name, "this checkout")])
        same = statistics.median(rates[(name, "this checkout, transforms off")])
        there = statistics.median(rates[(name, revision)])
        extra = ", novelty bonus" if "novelty_bonus" in SAME_WORK[name] else ""
        print(
            f"  {name}: {revision} {there:,.0f}; this checkout with issue 10's additions off (the same work) "
            f"{same:,.0f}, ratio {same / there:.2f}; with its defaults (one-hot + time transforms{extra}) {here:,.0f}, "
            f"ratio {here / there:.2f}"
        )


ALL_THROUGHPUT = {
    **THROUGHPUT,
    "dqn": {**THROUGHPUT["dqn"], "actor_processes": 2},  # its default: the Ape-X actors in processes of their own
    "a2c": {"num_envs": 512, "rollout_steps": 8, "hidden_sizes": (64, 64)},
    "pg": {"num_envs": 256, "rollout_steps": 70, "hidden_sizes": (64, 64)},
    "a3c": {"envs_per_worker": 256, "rollout_steps": 8, "hidden_sizes": (64, 64)},
    "impala": {"envs_per_actor": 512, "rollout_steps": 16, "hidden_sizes": (64, 64)},
    "appo": {"envs_per_actor": 512, "rollout_steps": 16, "epochs": 1, "minibatches": 1, "hidden_sizes": (64, 64)},
    "rainbow": {"num_envs": 256, "steps_per_batch": 4, "updates_per_batch": 2, "hidden_sizes": (64, 64)},
    "sac": {"num_envs": 256, "steps_per_batch": 4, "updates_per_batch": 1, "hidden_sizes": (64, 64)},
}
"""Throughput configurations of every learner: large batches, small networks, few updates per collected step."""
VARIANTS = {
    "dqn_1proc": ("dqn", {**THROUGHPUT["dqn"], "actor_processes": 0}),
    "ppo_search": ("ppo_search", {}),
}
"""Beside the nine: dqn with its Ape-X actors in the learner's process (``actor_processes = 0``, the form that replays
exactly; ``dqn`` itself runs them in 2 processes of their own, its default since issue 27, named ``dqn_apex``
before), and ``ppo_search`` (ppo with the team's search memory) at its defaults, its case configuration."""


def all_learners(steps: int, budget: str | None = None, only: list[str] | None = None) -> dict[str, float]:
    """env steps/s of every registered learner in its throughput configuration, one after the other; with
    ``budget``, each one's case configuration at that budget right after its throughput one; with ``only``, those
    of the nine and of ``VARIANTS`` alone (``ppo``, the reference, always first)."""
    from pytest_marl.core.registry import default_registry

    torch.set_num_threads(1)
    scenario = pytest_marl.get_scenario("sar-v0")
    case_scenario, changes = scenario, {}
    if budget is not None:
        case_scenario = pytest_marl.get_scenario("sar-v0", **BUDGETS[budget].scenario_params.get("sar-v0", {}))
        changes = BUDGETS[budget].hyperparameters
    rates = {}
    names = sorted(n for n, spec in default_registry().algorithms.items() if spec.learns and spec.variant_of is None)
    names.sort(key=lambda n: n != "ppo")  # ppo first: the reference
    runs = [(name, name, ALL_THROUGHPUT.get(name, {})) for name in names]
    runs += [(label, name, config) for label, (name, config) in VARIANTS.items()]
    if only:
        unknown = sorted(set(only) - {label for label, _, _ in runs})
        if unknown:
            raise SystemExit(
                f"--learners: unknown {', '.join(unknown)}; valid: {', '.join(label for label, _, _ in runs)}"
            )
        runs = [run for run in runs if run[0] == "ppo" or run[0] in only]

    def rate_of(learner: str, config: dict, on: object) -> float:
        algo = default_registry().algorithms[learner].load()(on, config, 0)
        run = TrainingRun(steps=steps, seed=0)
        start = time.perf_counter()
        algo.train(run)
        return run.steps_done / (time.perf_counter() - start)

    for name, learner, config in runs:
        rates[name] = rate_of(learner, config, scenario)
        line = f"  {name:<10} {rates[name]:>9,.0f} env steps/s  {rates[name] / rates['ppo']:>5.2f}x ppo"
        if budget is not None and name == learner:
            case = rate_of(learner, dict(changes.get(learner, {})), case_scenario)
            rates[f"{name}@{budget}"] = case
            line += f";  {budget} case configuration {case:>9,.0f} env steps/s  {case / rates[name]:>5.2f}x throughput"
        print(line, flush=True)
    return rates


def timed_evaluation(algo, episodes: int) -> float:
    start = time.perf_counter()
    evaluate(algo.policy(), pytest_marl.get_scenario("sar-v0"), episodes, seed=0)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="shorter runs (about 1/5), trial at 50 episodes, scaled")
    parser.add_argument("--json", metavar="PATH", help="also write the numbers as JSON to PATH")
    parser.add_argument("--against", metavar="REV", help="compare the throughput configs with git revision REV")
    parser.add_argument("--repeats", type=int, default=3, help="with --against: runs of each, in turn")
    parser.add_argument("--threads", type=int, default=1, help="with --against: torch threads")
    parser.add_argument("--all", action="store_true", help="every registered learner, with its ratio to ppo")
    parser.add_argument("--steps", type=int, default=300_000, help="with --all: env steps per learner")
    parser.add_argument("--budget", default=None, help="with --all: also each learner's case configuration at it")
    parser.add_argument(
        "--learners", default=None, help="with --all: only these, comma-separated (ppo always), e.g. ppo_search"
    )
    args = parser.parse_args()
    if args.all:
        print(f"every learner's throughput configuration, {args.steps:,} env steps each, 1 torch thread, one at a time")
        print(f"load average before: {os.getloadavg()[0]:.2f}")
        if args.budget is not None and args.budget not in BUDGETS:
            parser.error(f"--budget {args.budget!r} is not a built-in budget: valid are {', '.join(BUDGETS)}")
        all_learners(args.steps, args.budget, args.learners.split(",") if args.learners else None)
        print(f"load average after: {os.getloadavg()[0]:.2f}")
        return
    if args.against:
        side_by_side(args.against, args.repeats, args.threads)
        return
    scale = 5 if args.quick else 1
    trial_episodes = PAPER.episodes_per_trial // (4 if args.quick else 1)
    trial_factor = PAPER.episodes_per_trial / trial_episodes  # 1 in a full run
    print(
        f"Training throughput on sar-v0 -- torch {torch.__version__}, python {platform.python_version()}, "
        f"{platform.machine()}, os cpus {os.cpu_count()}, load average {os.getloadavg()[0]:.2f} (1 min)"
    )
    for name in FACTORIES:  # warm-up: one batch each, untimed
        timed_training(name, THROUGHPUT[name], episodes=1)
    results: dict = {"quick": args.quick, "runs": {}}

    columns = ("episodes", "frames", "train s", "cpu/wall", "steps/s")
    print(f"\n{'algo':<5} {'config':<11} {'threads':>7} " + " ".join(f"{c:>9}" for c in columns))
    for threads in THREADS:
        torch.set_num_threads(threads)
        for name in FACTORIES:
            tput = timed_training(name, THROUGHPUT[name], THROUGHPUT_EPISODES[name] // scale)
            default = timed_training(name, {}, trial_episodes)
            algo = default.pop("algo")
            default["eval_trial_s"] = timed_evaluation(algo, PAPER.trial_eval_episodes)
            default["eval_checkpoint_s"] = timed_evaluation(algo, PAPER.checkpoint_eval_episodes)
            tput.pop("algo")
            results["runs"][f"{name}/{threads}"] = {"throughput": tput, "default": default}
            for config, row in (("throughput", tput), ("default", default)):
                print(
                    f"{name:<5} {config:<11} {threads:>7} {row['episodes']:>9,} {row['frames']:>9,} "
                    f"{row['train_s']:>9.2f} {row['cpu_s'] / row['train_s']:>9.2f} {row['rate']:>9,.0f}"
                )

    print("\nTargets (env steps/s, training included, best of 1 and 2 threads)")
    results["targets"] = {}
    for name, target in TARGETS.items():
        best = {c: max(results["runs"][f"{name}/{t}"][c]["rate"] for t in THREADS) for c in ("throughput", "default")}
        rate = best["throughput"]
        low, high = RLLIB[name]
        rllib = f"{low}" if low == high else f"{low} to {high}"
        ratio = f"{rate / high:,.0f}x" if low == high else f"{rate / high:,.0f}x to {rate / low:,.0f}x"
        print(f"  {name} >= {target:,}/s (throughput config)  {'PASS' if rate >= target else 'MISS'} ({rate:,.0f}/s)")
        print(f"      default config: {best['default']:,.0f}/s; RLlib reference {rllib}/s -> ours is {ratio} that")
        results["targets"][name] = {"rate": rate, "target": target, "pass": rate >= target, **best}
    print(
        "  For scale (the issue's figures, not measured here): Ray RLlib 2.60, which the paper used, trained PPO on\n"
        "  this same scenario here at about 260 env steps/s, and DQN at 30 to 60."
    )

    n, k = PAPER.trials, PAPER.retrain_seeds
    checkpoints = TrainingRun(episodes=1, seed=0).checkpoints - 1  # evaluations at 1/4, 2/4, 3/4 of the budget
    source = f"one {trial_episodes}-episode trial scaled x{trial_factor:.0f}" if args.quick else "one trial"
    print(
        f"\nPaper budget per algorithm x HPO method: {n} trials x {PAPER.episodes_per_trial} episodes + {k} "
        f"re-trainings -- an ESTIMATE from {source} (default config)"
    )
    print("  (HPO draws other hyperparameters, bigger networks included, and pruning stops some trials early)")
    results["estimate"] = {}
    for name in FACTORIES:
        row = min((results["runs"][f"{name}/{t}"]["default"] for t in THREADS), key=lambda r: r["train_s"])
        train = row["build_s"] + row["train_s"] * trial_factor
        evals = row["eval_trial_s"] + checkpoints * row["eval_checkpoint_s"]
        training_only = (n + k) * train
        total = n * (train + evals) + k * (train + row["eval_trial_s"])
        print(
            f"  {name}: one trial {train:.1f} s build + train, {evals:.2f} s evaluation "
            f"({PAPER.trial_eval_episodes} + {checkpoints} x {PAPER.checkpoint_eval_episodes} episodes) -> "
            f"{training_only / 60:.1f} min training only, {total / 60:.1f} min with evaluation"
        )
        results["estimate"][name] = {"trial_train_s": train, "trial_eval_s": evals, "total_s": total}
    print(f"\nload average after: {os.getloadavg()[0]:.2f} (1 min; this run adds 1-2, more means another process ran)")

    if args.json:
        print(f"\nwrote {write_json_atomically(args.json, results)}")


if __name__ == "__main__":
    main()
