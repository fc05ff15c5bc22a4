"""Every learner that acts in continuous actions at the ``examples`` budget on ``example-mpe-spread-continuous-v0``:
5 training runs each beside the random policy on the same episodes, p and wall time. Writes the table of
docs/scenarios.md ("Continuous actions").

Run it from the repository root (measured here: 7 to 15 minutes per learner on one core; one suite run per
learner, kept in docs/example-continuous-runs.json as it ends, so the same command resumes)::

    python benchmarks/continuous_example.py                          # every learner that acts there
    python benchmarks/continuous_example.py --learners ppo,sac
    python benchmarks/continuous_example.py --logs marl-runs/my-run/logs  # read the case logs of a run instead
    python benchmarks/continuous_example.py --table-only             # re-render from the JSON

Each learner runs as ``python -m pytest --marl-suite -m marl --marl-budget examples --marl-scenarios
example-mpe-spread-continuous-v0 --marl-algorithms <learner> -n 1``; its case log's summary gives the 5 runs' means,
random's on the same episodes, the one-sided Welch p over training runs (the learning gate's) and the case's wall
time.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pytest_marl.core import topics  # noqa: E402
from pytest_marl.core.files import write_between_markers, write_bytes_atomically  # noqa: E402
from pytest_marl.core.registry import default_registry  # noqa: E402
from pytest_marl.core.stats import mean_and_se  # noqa: E402
from pytest_marl.logs import read_run  # noqa: E402

SCENARIO = "example-mpe-spread-continuous-v0"
RUNS = ROOT / "docs" / "example-continuous-runs.json"
PAGE = ROOT / "docs" / "scenarios.md"
BEGIN, END = "<!-- continuous-example-table: begin -->", "<!-- continuous-example-table: end -->"


def learners() -> list[str]:
    """The registered learners (not variants) that act in the example's continuous actions."""
    registry = default_registry()
    spec = registry.scenarios[SCENARIO]
    return sorted(n for n, a in registry.algorithms.items() if a.learns and not a.variant_of and a.acts_in(spec))


def rows_of(logs: Path) -> dict[str, dict]:
    """Each learner case's row from the case logs of one run."""
    rows = {}
    for _, log in read_run(logs).items():
        summaries = log.topic(topics.SUMMARY)
        if not summaries or not summaries[-1].get("runs"):
            continue
        summary = summaries[-1]
        rows[summary["algorithm"]] = {
            "verdict": summary["verdict"],
            "runs": summary["runs"]["values"],
            "random": summary["runs"]["reference"],
            "p": summary.get("reference_p_mean_episode_reward"),
            "seconds": summary.get("seconds"),
            "hyperparameters": summary.get("best_hyperparameters", {}),
        }
    return rows


def run_learner(name: str) -> dict[str, dict]:
    with tempfile.TemporaryDirectory(prefix="marl-continuous-") as out:
        command = [sys.executable, "-m", "pytest", "--marl-suite", "-m", "marl", "--marl-budget", "examples"]
        command += ["--marl-scenarios", SCENARIO, "--marl-algorithms", name, f"--marl-output={out}"]
        command += [f"--marl-baselines={Path(out) / 'baselines'}", "-p", "no:cacheprovider", "-q", "-p", "no:xdist"]
        print("$", " ".join(command[1:]), flush=True)
        subprocess.run(command, cwd=ROOT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        return {k: v for run in Path(out).iterdir() if run.name != "baselines" for k, v in rows_of(run).items()}


def table(rows: dict[str, dict]) -> list[str]:
    lines = [
        "| learner | 5 runs: mean reward ± SE | each run | random, same episodes | p (better) | verdict | wall s |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, row in sorted(rows.items(), key=lambda kv: -sum(kv[1]["runs"]) / len(kv[1]["runs"])):
        mean, se = mean_and_se(row["runs"])
        random, random_se = mean_and_se(row["random"])
        each = ", ".join(f"{v:.1f}" for v in row["runs"])
        cells = [name, f"{mean:.2f} ± {se:.2f}", each, f"{random:.2f} ± {random_se:.2f}", f"{row['p']:.2g}"]
        lines.append("| " + " | ".join([*cells, row["verdict"], f"{row['seconds']:.0f}"]) + " |")
    return lines


def write_table(rows: dict) -> None:
    write_between_markers(PAGE, BEGIN, END, table(rows))
    print(f"wrote the table of {len(rows)} learner(s) into {PAGE}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--learners", help="comma-separated learners (default: every one that acts there)")
    parser.add_argument("--logs", nargs="+", type=Path, help="read these runs' case logs instead of running")
    parser.add_argument("--table-only", action="store_true", help=f"re-render the table from {RUNS.name}")
    args = parser.parse_args(argv)
    rows = json.loads(RUNS.read_text()) if RUNS.exists() else {}
    chosen = args.learners.split(",") if args.learners else learners()
    unknown = sorted(set(chosen) - set(learners()))
    if unknown:
        acting = ", ".join(learners())
        parser.error(f"{', '.join(unknown)} does not act in {SCENARIO}'s continuous actions; those that do: {acting}")

    def keep(found: dict[str, dict]) -> None:
        rows.update(found)
        write_bytes_atomically(RUNS, (json.dumps(rows, indent=1, sort_keys=True) + "\n").encode())

    if args.logs:
        for logs in args.logs:
            keep(rows_of(logs))
    elif not args.table_only:
        for name in chosen:
            if name not in rows:  # resumes: a learner already measured is kept
                keep(run_learner(name))
    for line in table(rows):
        print(line)
    write_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
