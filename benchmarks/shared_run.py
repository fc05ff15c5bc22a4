"""One learner case's HPO shared by 1, 2 and 4 pytest processes through a real PostgreSQL server.

Run it from the repository root (it starts its own throw-away server from the distribution's binaries)::

    python benchmarks/shared_run.py                       # ppo, random search, 8 trials of 20,000 steps (~5 min)
    python benchmarks/shared_run.py --trials 4 --steps 5000 --processes 1,2
    python benchmarks/shared_run.py --json out.json

For each process count it starts that many ``pytest --marl-suite --marl-storage <server> --marl-run <name>`` at once
on the same case and prints the wall time (start to the last process's exit), the HPO phase's trials per minute
(first trial's start to last trial's end, from the study), and the mean time a trial trained. Beside it, measured in
the same run, the database's share: the time the suite's own storage work takes per trial (claim a slot, heartbeat,
store the record, tell) with no training, over the same server. From the two it prints what the figures predict
for 16 and 64 cores: the speed-up is the number of processes as long as the cores are there and the database's
per-trial work stays small beside a trial; this 2-core machine caps the measured gain near 2.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
from optuna.trial import TrialState

from pytest_marl.run.hpo import slots
from pytest_marl.run.hpo.storage import make_storage
from pytest_marl.testing import postgres

PYPROJECT = """
[tool.pytest_marl]
scenarios = ["sar-v0"]

[tool.pytest_marl.budgets.bench]
trials = {trials}
steps_per_trial = {steps}
trial_eval_episodes = 20
checkpoint_eval_episodes = 20
eval_episodes = 50
checkpoints = 2
retrain_seeds = 1
"""


def run_processes(url: str, project: Path, run: str, count: int, algorithm: str, hpo_method: str) -> float:
    command = [
        sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--marl-suite", "--marl-budget", "bench",
        "--marl-algorithms", algorithm, "--marl-hpo", hpo_method, "--marl-storage", url, "--marl-run", run,
        "--marl-output=runs", "--marl-replay-episodes", "0", "--marl-variations", "0", "--marl-progress", "off",
    ]  # fmt: skip
    started = time.perf_counter()
    processes = [
        subprocess.Popen(command, cwd=project, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for _ in range(count)
    ]
    outputs = [p.communicate()[0] for p in processes]
    wall = time.perf_counter() - started
    for process, output in zip(processes, outputs, strict=True):
        if process.returncode != 0:
            raise SystemExit(f"a pytest process failed ({process.returncode}):\n{output[-3000:]}")
    return wall


def storage_seconds_per_trial(url: str, trials: int) -> float:
    """The suite's own storage work for one trial over this server, without training: claim, heartbeat, the
    trial's record and tell (what ``run_study`` adds around a trial), averaged over ``trials``."""
    storage = make_storage(url, Path("."), heartbeat=1)
    study = slots.open_study(
        f"overhead-{time.time_ns()}", storage, slot_count=trials, fingerprint={"budget": "bench", "seed": 0}
    )
    record = {"summary": {"mean_episode_reward": 1.0, "mean_episode_length": 70.0}, "hyperparameters": {"x": 1}}
    started = time.perf_counter()
    while (trial := slots.claim(study)) is not None:
        with slots.heartbeat(study, trial):
            trial.suggest_float("x", 0.0, 1.0)
            trial.report(1.0, 1)
            trial.should_prune()
            for name, value in (("pytest_marl.trial", record), ("summary", record["summary"]), ("h", {"x": 1})):
                trial.set_user_attr(name, value)
            study.tell(trial, 1.0)
        slots.counts(study)  # the progress line's read of the whole study
    return (time.perf_counter() - started) / trials


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algorithm", default="ppo")
    parser.add_argument("--hpo", default="random")
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--steps", type=int, default=20_000, help="environment steps per trial")
    parser.add_argument("--processes", default="1,2,4")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args()
    counts = [int(c) for c in args.processes.split(",")]
    rows = []
    with postgres.local_server() as url, tempfile.TemporaryDirectory() as folder:
        project = Path(folder)
        (project / "pyproject.toml").write_text(PYPROJECT.format(trials=args.trials, steps=args.steps))
        overhead = storage_seconds_per_trial(url, 50)
        print(
            f"{args.algorithm} {args.hpo}: {args.trials} trials x {args.steps:,} steps on sar-v0, "
            f"{os.cpu_count()} cores, PostgreSQL at 127.0.0.1\n"
        )
        print(f"{'processes':>9}  {'wall s':>7}  {'HPO trials/min':>14}  {'s per trial':>11}  {'speed-up':>8}")
        for count in counts:
            run = f"bench-{count}-{time.time_ns()}"
            wall = run_processes(url, project, run, count, args.algorithm, args.hpo)
            study = optuna.load_study(study_name=f"{run}/sar-v0-{args.algorithm}-{args.hpo}", storage=url)
            trials = study.get_trials(states=(TrialState.COMPLETE, TrialState.PRUNED))
            assert len(trials) == args.trials, f"{len(trials)} trials, not {args.trials}"
            span = (max(t.datetime_complete for t in trials) - min(t.datetime_start for t in trials)).total_seconds()
            per_trial = statistics.mean((t.datetime_complete - t.datetime_start).total_seconds() for t in trials)
            rate = 60 * len(trials) / span
            rows.append({"processes": count, "wall_s": wall, "trials_per_min": rate, "seconds_per_trial": per_trial})
            speedup = rate / rows[0]["trials_per_min"]
            print(f"{count:>9}  {wall:>7.1f}  {rate:>14.2f}  {per_trial:>11.2f}  {speedup:>7.2f}x")
    single = rows[0]["seconds_per_trial"]
    print(
        f"\ndatabase work per trial (claim, heartbeat, record, tell; no training): {1000 * overhead:.1f} ms, "
        f"{100 * overhead / single:.2f}% of a {single:.1f} s trial"
    )
    for cores in (16, 64):
        predicted = cores * 60 / (single + overhead)
        print(
            f"predicted at {cores} cores ({cores} processes, one torch thread each): {predicted:,.0f} trials/min, "
            f"{cores / (1 + overhead / single):.1f}x one process, with {predicted * overhead / 60:.1f} s of storage "
            "round trips per second across the processes (measured client-side: an upper bound on the server's load)"
        )
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "storage_seconds_per_trial": overhead}, indent=2))


if __name__ == "__main__":
    main()
